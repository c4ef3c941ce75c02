"""firmware_protocol: the wire protocol between the daemon, the motor drivers and the emulator."""
