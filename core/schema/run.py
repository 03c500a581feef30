"""The controller processes' run config: what the runner tells the team's and the obstacle
pilots' processes (TOML, every path relative to the working directory, the results folder).

The runner builds a :class:`RunConfig` and writes it with :func:`dump_run_config`; each process
reads it back with :func:`load_run_config` (the same model) and then loads its ``scenario``.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import tomli_w
from pydantic import ValidationError

from quadcosim.core import ports, waiting
from quadcosim.core.schema.common import Bool, Integer, Number, SchemaModel, Text, choice, integer, key, number
from quadcosim.core.schema.errors import ConfigError
from quadcosim.core.schema.messages import messages
from quadcosim.core.schema.scenario import CONTROLLERS

RunController = choice(("", *CONTROLLERS))


class RunConfig(SchemaModel):
    """The controller process's settings."""

    scenario: Text = key("scenario.toml", "The scenario as run")
    port_offset: Integer = integer(0, "Every port of the run moves by it: the HIL port of vehicle i is "
                                      "4560 + i + port_offset", ge=0, le=60000)
    traffic_port: Integer = integer(ports.TRAFFIC_BASE, "UDP port where the obstacles' broadcasts arrive (offset "
                                                        "included)", ge=1, le=65535)
    controller: RunController = key("", "Inner loop override (\"\": the scenario's)",
                                    allowed=", ".join(CONTROLLERS) + " or \"\" (the scenario's)")
    spool_dir: Text = key(".run", "Folder of the control rows while the run flies: <spool_dir>/<sysid>_<name>.control.spool "
                                   "(binary, see quadcosim.core.spool; the runner merges them into telemetry/)")
    status_file: Text = key(".run/status.json", "Progress/status file the runner reads")
    connect_timeout: Number = number(60.0, "Waiting for a gateway to listen (wall clock)", "s", gt=0.0)
    frame_timeout: Number = number(30.0, "Waiting for a frame set before giving up (wall clock)", "s", gt=0.0)
    broadcast_wait: Number = number(20.0, "Waiting for an obstacle broadcast, asking for it again meanwhile, before the "
                                          "run fails naming the obstacle pilot (wall clock; below the gateways' give-up "
                                          "time, so the blame is right)", "s", ge=0.0)
    ground_links: Bool = key(False, "One PX4-style ground-station link per team vehicle (UDP to ground stations)")
    spin_wait: Number = number(waiting.DEFAULT_SPIN, "Non-blocking polls before a lockstep wait blocks "
                                                     "(quadcosim.core.waiting; wall clock)", "s", ge=0.0, le=0.01)
    pilot_spin_wait: Number = number(waiting.DEFAULT_SPIN, "The same for the obstacle pilots' process", "s",
                                     ge=0.0, le=0.01)


def load_run_config(path: str | Path) -> RunConfig:
    """Read a run config TOML.

    Raises
    ------
    ConfigError
        (a ValueError) naming every unknown key, wrong type or value out of range.
    """
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError([f"(file): cannot read the run config {path}: {exc.strerror}; allowed: a readable TOML file"],
                          str(path)) from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError([f"(file): not valid TOML: {exc}; allowed: TOML 1.0 syntax"], str(path)) from None
    try:
        return RunConfig.model_validate(raw)
    except ValidationError as exc:
        raise ConfigError(messages(exc, RunConfig), str(path)) from None


def dump_run_config(cfg: RunConfig) -> str:
    """TOML text of a run config (every key); :func:`load_run_config` reads it back equal."""
    return tomli_w.dumps(cfg.to_toml())
