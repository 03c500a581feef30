"""Fixtures of the plant tests; the helpers they use live in ``fmu_support``."""

from fmu_support import (  # noqa: F401 (fixtures)
    fmu3_path,
    fmu_path,
    make_instance,
    make_instance3,
    model_description,
    model_description3,
    unzipped,
    unzipped3,
)
