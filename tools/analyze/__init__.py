"""The parts of `afsmc-analyze`: reading a run log, its figures, and one module per command."""
