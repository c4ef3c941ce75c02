"""The subcommands of `afsmc-bringup`, one module each, on one shared host end of the bus.

`host` holds the bus options every subcommand shares and the host end of the bus (parameter
service, commands, heartbeats, timeouts that name the driver); `cycle` runs the SYNC, ENCODER,
TORQUE cycle of anything that moves a wheel, always ending in zero torque and DISABLE;
`identification` is the pure least-squares fit of `identify`.
"""
