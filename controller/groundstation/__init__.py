"""The ground-station face of a vehicle: MAVLink protocols spoken to QGroundControl, MAVProxy, MAVSDK.

Pieces, one job each:

- :mod:`.vehicle_api` — the boundary to the controller process (``VehicleSnapshot`` in,
  ``VehicleCommands`` out);
- :mod:`.commanded` — PX4-like mode logic, a ready ``VehicleCommands`` giving position targets;
- :mod:`.rtl` — PX4's return: climb, return, descend, wait, land;
- :mod:`.heading` — headings of automatic flight (``MPC_YAW_MODE``, ``MPC_YAWRAUTO_MAX``);
- :mod:`.geofence` — geofence polygons and circles, distance limits and their breach check;
- :mod:`.flight_settings` — the PX4 parameter values the mode logic and the link act on;
- :mod:`.px4_params` — those values as PX4 parameters (names, types, units, ranges);
- :mod:`.fleet` — the team's commands: the leader's mode logic drives the team planner,
  followers keep the formation (and refuse flight commands), team parameters;
- :mod:`.px4_modes` — PX4's custom-mode encoding of flight modes in ``HEARTBEAT``;
- :mod:`.geodesy` — flat-earth conversion between local NED and WGS-84 about the origin;
- :mod:`.battery` — the energy model behind ``BATTERY_STATUS``;
- :mod:`.telemetry_streams` — telemetry messages built from a snapshot, and their schedule;
- :mod:`.commands` — ``COMMAND_LONG`` / ``COMMAND_INT`` handling;
- :mod:`.params` — the parameter table, the ``PARAM_*`` protocol and the change broadcast;
- :mod:`.mission` — the mission protocol (upload, download, clear, current, reached; fences, rally points);
- :mod:`.offboard` — offboard set-points, manual control and their loss-of-stream failsafes;
- :mod:`.signing` — MAVLink 2 message signing;
- :mod:`.ftp` — a NAK to MAVLink FTP, which the vehicle does not offer.

:class:`quadcosim.controller.groundstation.link.GroundLink` ties them to the UDP sockets.
"""
