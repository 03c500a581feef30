"""Training the ANFIS inner loop on a backstepping teacher (``quadcosim train-anfis``)."""
