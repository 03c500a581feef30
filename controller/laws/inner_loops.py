"""The inner loops a cascade can fly, by name: the one registry the scenario schema, the
controller processes and the training read."""

from __future__ import annotations

from collections.abc import Callable

from quadcosim.controller.laws.anfis_controller import AnfisAttitudeController
from quadcosim.controller.laws.attitude import BacksteppingAttitude
from quadcosim.controller.laws.params import NominalParams
from quadcosim.controller.laws.types import AttitudeController

#: inner loop name -> constructor from the vehicle's nominal parameters
INNER_LOOPS: dict[str, Callable[[NominalParams], AttitudeController]] = {
    "anfis": AnfisAttitudeController,
    "backstepping": BacksteppingAttitude,
}


def make_inner_loop(kind: str, params: NominalParams) -> AttitudeController:
    """The inner loop ``kind`` (a key of :data:`INNER_LOOPS`) for a vehicle of ``params``."""
    try:
        make = INNER_LOOPS[kind]
    except KeyError:
        raise ValueError(f"inner loop {kind!r} is unknown; allowed: {', '.join(INNER_LOOPS)}") from None
    return make(params)
