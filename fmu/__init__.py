"""The quadrotor plant: eq. (7) of the paper in C, packaged as FMI 2.0 co-simulation FMU.

Files
-----
variables.py          the one declaration of the FMU's variables (names, units, defaults)
quadrotor.c/.h        the plant physics (knows nothing of FMI), NED world / FRD body, SI
model.h               what the FMI layer needs from a model (flat data block, variable table)
model_quadrotor.c     binds the physics to model.h
fmi2_cosim.c          the generic FMI 2.0 co-simulation layer (state machine, get/set, FMU state)
build.py              builds ``build/Quadrotor.fmu`` when missing or stale
cli.py                ``quadcosim fmu build|info|validate``
"""
