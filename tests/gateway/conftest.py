"""Fixtures of the gateway tests; the helpers they use live in ``gateway_support``."""

from gateway_support import fmu_path, gateway  # noqa: F401 (fixtures)
