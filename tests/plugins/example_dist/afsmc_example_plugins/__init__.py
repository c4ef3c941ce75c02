"""An example afsmc-hil plugin: the `proportional` controller and the `square` reference."""
