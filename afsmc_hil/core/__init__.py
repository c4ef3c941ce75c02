"""The pure control core: robot model, odometry, references, controllers, metrics.

Pure computation, no I/O: values in, values out; no clock, no bus, no files, no globals.
"""
