"""afsmc-hil: an Adaptive Fuzzy Sliding Mode Controller for differential-drive robots, over CAN."""

from afsmc_hil.compiled import check_builds as _check_builds

__version__ = "0.1.0"

# A compiled module older than its source would run code that is no longer the source's.
_check_builds()
