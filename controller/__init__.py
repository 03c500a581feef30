"""The autopilot side: pure control laws, the team's references, estimation, and the MAVLink
processes around them. Imports the kernel (``quadcosim.core``), never the gateway or the application.

Subpackages, in the order they may import each other (a lower one never imports a higher)
------------------------------------------------------------------------------------------
laws           one vehicle's cascade: position outer loop, ANFIS or backstepping inner loop, mixer (pure)
team           leader path, formation, avoidance and the team planner (pure)
estimation     attitude and position estimates from the HIL sensors (pure)
groundstation  the PX4-style ground-station face of each vehicle (UDP MAVLink to GCS and offboard API)
autopilot      the processes: HIL clients, the team's lockstep, the obstacle pilots and their traffic
"""
