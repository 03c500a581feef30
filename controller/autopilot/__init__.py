"""The autopilot process around the laws: the HIL client of each vehicle, the team's lockstep,
the obstacle pilots and their traffic, the per-vehicle control log.

Modules
-------
hil_client       the autopilot side of one vehicle's HIL link (TCP client of its gateway)
control_log      the controller's per-step telemetry of a vehicle
team_flight      the controller process: every team vehicle in lockstep
obstacle_pilots  moving-obstacle UAVs with their own small autopilot
"""
