"""The emulator harness: the daemon against `sim_device` in one process (the demo,
sweeps and tests). The only part of afsmc_hil besides `config.emulation`'s parameter
classes that the emulator's side touches; `afsmc-hil run` never imports it.
"""
