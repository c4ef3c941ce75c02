"""The control daemon: the loop, its phases, deadlines and supervision."""
