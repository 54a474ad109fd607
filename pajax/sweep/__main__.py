"""``python -m pajax.sweep``: the sweep command line (:func:`pajax.sweep.cli.main`)."""

import sys

from pajax.sweep.cli import main

sys.exit(main())
