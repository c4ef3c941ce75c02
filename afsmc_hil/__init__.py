"""afsmc-hil: an Adaptive Fuzzy Sliding Mode Controller for differential-drive robots, over CAN."""

__version__ = "0.1.0"
