"""The report's command line: sweep JSONL records -> the paper's tables (markdown).

    python -m experiments.report results/table1/table1.jsonl [--out results/table1/table1.md]
        [--score total_reward | discounted_return | loss | discounted_loss] [--paired VARIANT BASE]

The tables and their options: :mod:`pajax.experiment.report`.
"""

import sys

from pajax.experiment.report import main

if __name__ == "__main__":
    sys.exit(main())
