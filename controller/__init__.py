"""The autopilot side: control laws (pure numpy), formation, avoidance, and the MAVLink process around them.

Modules
-------
types            shared vocabulary: VehicleState, references, Commands, the AttitudeController protocol
params           the controller's nominal vehicle parameters (SI)
kinematics       ZYX Euler-angle rates ↔ body rates
backstepping     backstepping building blocks: reduced attitude model, integral-backstepping law
position         outer loop: position and altitude control in NED → thrust and attitude reference
attitude         inner loop: Bouabdallah & Siegwart's backstepping attitude law
anfis            first-order Sugeno ANFIS with hybrid learning
anfis_controller inner loop: three trained ANFIS systems, one per attitude channel
fis_io           trained ANFIS saved and loaded (JSON, MATLAB .fis)
mixer            virtual controls U1…U4 ↔ rotor speeds Ω1…Ω4 (plus and PX4 quad-X)
cascade          one vehicle's full cascade: outer loop → inner loop → mixer
path             leader reference paths (lines, arcs, speed profile)
formation        formation shapes and follower references
avoidance        stationary-rectangle bypass and moving-UAV evasion laws
planner          the team's planner: path, formation, avoidance modes
autopilot        the autopilot side of one vehicle's HIL link (TCP client of its gateway)
telemetry_log    the controller's per-step telemetry CSV of a vehicle
team             the controller process: every team vehicle in lockstep
obstacle_pilot   moving-obstacle UAVs with their own small autopilot
groundlink, gcs  the ground-station face of a vehicle (PX4-style MAVLink to GCS and offboard API)
training         ANFIS training pipeline (teacher flights, data, training, saving)
training_cli     ``quadcosim train-anfis``
"""
