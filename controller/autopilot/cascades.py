"""Each vehicle's onboard laws built from its definition: nominal parameters, cascade, estimator."""

from __future__ import annotations

import functools
import logging

from quadcosim.controller.laws.cascade import Cascade
from quadcosim.controller.laws.inner_loops import make_inner_loop
from quadcosim.controller.laws.native import compiled
from quadcosim.controller.laws.params import NominalParams
from quadcosim.controller.laws.position import PositionController
from quadcosim.core.geo import Home

log = logging.getLogger(__name__)


@functools.lru_cache(maxsize=32)
def nominal_params(vehicle: str) -> NominalParams:
    """The autopilot's nominal parameters from vehicle definition ``vehicle`` (as the plant
    reads it); read once per name (the parameters are immutable)."""
    from quadcosim.core.vehicle import VehicleError, load_vehicle

    try:
        values = load_vehicle(vehicle)
    except VehicleError:
        # scenario names the ICRA 2005 set "icra2005"; its file is os4_icra2005.toml
        values = load_vehicle(f"os4_{vehicle}")
    return NominalParams.from_mapping(values)


def make_estimator(scenario, home: Home):
    """The state estimator of one team vehicle when the scenario flies on estimates
    (``state_source = "estimator"``), else None (ground truth)."""
    if scenario.state_source != "estimator":
        return None
    from quadcosim.controller.estimation.estimator import StateEstimator

    return StateEstimator(home)


def build_cascade(vehicle: str, inner: str) -> Cascade:
    """One vehicle's cascade: default outer loop, inner loop ``inner``, nominal params of
    ``vehicle``; flown compiled when it can be (:func:`quadcosim.controller.laws.native.compiled`)."""
    p = nominal_params(vehicle)
    return compiled(Cascade(p, PositionController(p), make_inner_loop(inner, p)))
