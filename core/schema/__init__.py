"""The scenario schema: every key of a scenario file (and of the gateway and controller processes'
configs), declared once with its unit, default and range, validated once and passed on as typed
objects.

Modules: :mod:`~quadcosim.core.schema.common` (base model, value types, Home, Wind, a disturbance
event), :mod:`~quadcosim.core.schema.plant` (plant parameter overrides, from the FMU's table),
:mod:`~quadcosim.core.schema.scenario` (the scenario file), :mod:`~quadcosim.core.schema.gateway`
(a gateway process), :mod:`~quadcosim.core.schema.run` (the controller processes),
:mod:`~quadcosim.core.schema.errors` and :mod:`~quadcosim.core.schema.messages` (errors as
``field.path: what is wrong; allowed: ...``), :mod:`~quadcosim.core.schema.docs` (JSON Schema and
the tables of ``scenarios/README.md``).
"""

from quadcosim.core.schema.common import DisturbanceEvent, Home, Wind, replace
from quadcosim.core.schema.errors import ConfigError, ScenarioError, SchemaError
from quadcosim.core.schema.plant import plant_parameters
from quadcosim.core.schema.scenario import (
    CONTROLLERS,
    Avoidance,
    Disturbance,
    Formation,
    LeaderPath,
    MovingObstacle,
    Results,
    Scenario,
    Sensors,
    StartState,
    StationaryObstacle,
    TeamVehicle,
    default_triangle_offsets,
    dump_scenario,
    known_vehicle_definitions,
    load_scenario,
    loads_scenario,
    parse_scenario,
    replace_in,
    scenario_to_dict,
)

__all__ = [
    "CONTROLLERS", "Avoidance", "ConfigError", "Disturbance", "DisturbanceEvent", "Formation", "Home", "LeaderPath",
    "MovingObstacle", "Results", "Scenario", "ScenarioError", "SchemaError", "Sensors", "StartState",
    "StationaryObstacle", "TeamVehicle", "Wind", "default_triangle_offsets", "dump_scenario",
    "known_vehicle_definitions", "load_scenario", "loads_scenario", "parse_scenario", "plant_parameters", "replace",
    "replace_in", "scenario_to_dict",
]
