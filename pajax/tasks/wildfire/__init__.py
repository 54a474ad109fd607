"""Wildfire containment (the paper's second task): the package of its modules."""

from pajax.tasks.wildfire.task import *  # noqa: F401,F403
from pajax.tasks.wildfire.task import (  # noqa: F401 (not in __all__, importable all the same)
    HEADER_BYTES,
    NUM_ZONES,
    ROLLOUT_POLICIES,
    WILDFIRE_FEATURES,
    __all__,
)
