"""What a gateway process runs: the typed models of :mod:`quadcosim.core.schema.gateway`, loaded
from and written to TOML by that module (every key with its unit, default and range is declared
there; the file's shape is in its docstring).

:func:`load_config` reads a config file (the scenario runner writes one per gateway process with
:func:`dump_config`; users running ``quadcosim gateway --config FILE`` write their own),
:func:`config_from_mapping` takes the same content as a dict. Every problem is collected and
reported at once in a :class:`ConfigError`, each as ``field.path: what is wrong; allowed: …``.
"""

from __future__ import annotations

from quadcosim.core.schema.common import DisturbanceEvent, Home, replace
from quadcosim.core.schema.common import Wind as WindConfig
from quadcosim.core.schema.errors import ConfigError
from quadcosim.core.schema.gateway import (
    DEFAULT_EPOCH_USEC,
    MODES,
    GatewayConfig,
    InitialState,
    SensorConfig,
    VehicleConfig,
    config_from_mapping,
    config_to_mapping,
    dump_config,
    load_config,
    single_vehicle_config,
)

DISTURBANCE_KINDS = ("impulse", "step")

__all__ = [
    "DEFAULT_EPOCH_USEC", "DISTURBANCE_KINDS", "MODES", "ConfigError", "DisturbanceEvent", "GatewayConfig", "Home",
    "InitialState", "SensorConfig", "VehicleConfig", "WindConfig", "config_from_mapping", "config_to_mapping",
    "dump_config", "load_config", "replace", "single_vehicle_config",
]
