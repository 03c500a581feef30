"""One simulated vehicle on the network: the FMU stepped by fmpy, the simulator side of MAVLink HIL.

Modules
-------
config        what a gateway process runs (vehicles, loop settings), TOML loader and dumper
plant         the quadrotor FMU in SI names over fmpy's FMI 2.0 API
sensors       IMU, magnetometer, barometer and GPS models from the plant's truth
disturbances  wind and scheduled force/torque events, as plant inputs
vehicle       one vehicle without sockets: plant, sensors, HIL frames, telemetry rows
wire          hot-path encoders/decoder of the per-step HIL frames
tlog          standard MAVLink .tlog files
server        the network loop: one TCP server per vehicle, lockstep or real time
control       pause, resume and speed of a running gateway over stdin lines
cli           ``quadcosim gateway``
"""
