"""The quadrotor plant: eq. (7) of the paper in C, packaged as FMI 2.0 co-simulation FMU."""
