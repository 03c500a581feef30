"""The controller processes' run config: the typed model of :mod:`quadcosim.core.schema.run`,
which the runner builds and dumps and each controller process loads (every key with its unit,
default and range is declared there)."""

from __future__ import annotations

from quadcosim.core.schema.run import RunConfig, dump_run_config, load_run_config

__all__ = ["RunConfig", "dump_run_config", "load_run_config"]
