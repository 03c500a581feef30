"""Fixtures of the plant tests; the helpers they use live in ``fmu_support``."""

from fmu_support import fmu_path, make_instance, model_description, unzipped  # noqa: F401 (fixtures)
