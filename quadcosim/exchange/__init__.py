"""FMU exchange beyond the plant: the paper's controller and the free-flight reference as FMUs.

* :mod:`.specs`: the controller FMU ``QuadrotorController`` and the reference FMU
  ``FormationReference`` (:data:`~.specs.CONTROLLER`, :data:`~.specs.REFERENCE`), their build
  (:func:`~.specs.ensure_exchange_fmus`) and a controller with a user's ANFIS systems
  (:func:`~.specs.with_fis`);
* :mod:`.parameters`: the parameter values that make a scenario's vehicle fly in those FMUs as
  ``quadcosim run`` flies it (:func:`~.parameters.controller_parameters`,
  :func:`~.parameters.reference_parameters`);
* :mod:`.controller_variables`, :mod:`.reference_variables`: their variable tables.
"""
