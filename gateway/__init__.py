"""One simulated vehicle on the network: the FMU stepped by fmpy, the simulator side of MAVLink HIL."""
