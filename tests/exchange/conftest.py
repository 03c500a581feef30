"""Fixtures of the exchange tests; they and the helpers live in ``exchange_support``."""

from exchange_support import (  # noqa: F401 (fixtures)
    controller_fmu,
    exchange_fmus,
    flights,
    reference_fmu,
    scenario1,
)
