"""Configuration: the daemon's tables, scenario documents, and the schema machinery
that gives every key its type, unit, default and range; all checked before a bus is opened.
"""
