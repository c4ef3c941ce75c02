"""Scenario files shipped with afsmc-hil, loaded with importlib.resources."""
