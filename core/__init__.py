"""The kernel every part shares: the HIL link's MAVLink codec, geodesy, ports, waiting, the
telemetry spool, vehicle definitions and the scenario schema.

It imports nothing of the project but the FMU's variable table (``quadcosim.fmu.variables``);
``gateway``, ``controller`` and the application import it, never the other way round.

Modules
-------
link       MAVLink 2 framing and the HIL messages of PX4's simulator interface (no sockets)
geo        flat-earth NED ↔ geodetic conversion about a home, the geomagnetic field
ports      every port of a run (HIL, ground links, traffic) and the run's port offset
waiting    lockstep waits: spin briefly on a non-blocking poll, then block
spool      binary spool of telemetry rows, written as CSV when its writer closes
vehicle    vehicle definitions: the plant's parameters as data, with units and sources
schema     the scenario schema: what a run flies, validated once
"""
