"""quadcosim: co-simulation of cooperative quadrotors.

Subpackages
-----------
quadcosim.fmu         the quadrotor plant as an FMI 2.0 co-simulation FMU (C), and its build
quadcosim.gateway     one simulated vehicle on MAVLink (simulator side of PX4's HIL interface)
quadcosim.controller  control laws (pure numpy) and the autopilot process around them
quadcosim.scenarios   scenario and vehicle definitions (data)
"""

__version__ = "0.1.0"
