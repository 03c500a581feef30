"""The quadrotor plant: eq. (7) of the paper in C, packaged as FMI 2.0 and FMI 3.0
co-simulation FMUs from the same sources and the same variable table.

Files
-----
variables.py          the one declaration of the FMU's variables (names, units, defaults)
quadrotor.c/.h        the plant physics (knows nothing of FMI), NED world / FRD body, SI
model.h               what the FMI layers need from a model (flat data block, variable table)
model_table.h         a model's identity and variable table from its generated model_variables.h
model_quadrotor.c     binds the physics to model.h
fmi_core.c/.h         what both FMI layers share: phases, log categories, variable lookup, FMU-state snapshots
fmi2_cosim.c          the generic FMI 2.0 co-simulation layer (state machine, get/set, FMU state)
fmi3_cosim.c          the generic FMI 3.0 co-simulation layer (the same, in FMI 3.0 terms)
build.py              builds ``build/Quadrotor.fmu`` (FMI 2.0) and ``build/fmi3/Quadrotor.fmu``
                      (FMI 3.0) when missing or stale; ``ModelSpec`` builds other models the same way
cli.py                ``quadcosim fmu build|info|validate [--fmi 2|3]``
"""
