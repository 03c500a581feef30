"""The controller processes' run config: what the runner tells the team's and the obstacle
pilots' processes (TOML, all paths relative to the working directory, the results folder)::

    scenario = "scenario.toml"     # the scenario as run
    port_offset = 0                # HIL port of vehicle i: 4560 + i + offset
    traffic_port = 14560           # UDP port where obstacle broadcasts arrive (offset included)
    controller = "anfis"           # inner loop override ("" = the scenario's)
    raw_dir = "raw"                # control CSVs: raw/<sysid>_<name>.control.csv
    status_file = ".run/status.json"
    connect_timeout = 60.0         # s wall, waiting for a gateway to listen
    frame_timeout = 30.0           # s wall, waiting for a frame set before giving up
    broadcast_wait = 30.0          # s wall, waiting for an obstacle broadcast before going on
    ground_links = false           # one GroundLink per team vehicle (PX4-style UDP to ground stations)
    spin_wait = 0.0005             # s wall: non-blocking polls before a lockstep wait blocks (quadcosim.core.waiting)
    pilot_spin_wait = 0.0005       # s wall: the same for the obstacle pilots' process
"""

from __future__ import annotations

import logging
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path

from quadcosim.controller.laws.inner_loops import INNER_LOOPS
from quadcosim.core import ports, waiting

log = logging.getLogger(__name__)




@dataclass(frozen=True)
class RunConfig:
    """The controller process's settings (see the module docstring for each key)."""

    scenario: str = "scenario.toml"
    port_offset: int = 0
    traffic_port: int = ports.TRAFFIC_BASE
    controller: str = ""
    raw_dir: str = "raw"
    status_file: str = ".run/status.json"
    connect_timeout: float = 60.0
    frame_timeout: float = 30.0
    broadcast_wait: float = 30.0
    ground_links: bool = False
    spin_wait: float = waiting.DEFAULT_SPIN
    pilot_spin_wait: float = waiting.DEFAULT_SPIN


def load_run_config(path: str | Path) -> RunConfig:
    """Read a run config TOML; unknown keys and wrong types raise ValueError naming the key."""
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"{path}: cannot read the run config: {exc}") from exc
    known = {f.name: f for f in fields(RunConfig)}
    errors = []
    kwargs = {}
    for key, value in raw.items():
        f = known.get(key)
        if f is None:
            errors.append(f"{key}: unknown key; allowed: {', '.join(known)}")
            continue
        want = type(getattr(RunConfig(), key))
        if want is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if not isinstance(value, want) or (isinstance(value, bool) and want is not bool):
            errors.append(f"{key}: must be {want.__name__}, got {value!r}")
            continue
        kwargs[key] = value
    cfg = RunConfig(**kwargs)
    if cfg.controller and cfg.controller not in INNER_LOOPS:
        errors.append(f"controller: {cfg.controller!r} is not an inner loop; allowed: {', '.join(INNER_LOOPS)} or \"\"")
    if errors:
        raise ValueError(f"{path}: " + "; ".join(errors))
    return cfg


def dump_run_config(cfg: RunConfig) -> str:
    """TOML text of a run config."""
    import tomli_w

    return tomli_w.dumps({f.name: getattr(cfg, f.name) for f in fields(cfg)})
