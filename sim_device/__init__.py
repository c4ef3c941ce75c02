"""sim_device: an emulator of the two motor drivers and of the robot they move."""
