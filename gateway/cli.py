"""``quadcosim gateway``: run simulated vehicles (the simulator side of MAVLink HIL).

Examples
--------
One vehicle, defaults (lockstep, 4 ms steps, TCP 127.0.0.1:4560)::

    quadcosim gateway --instance 0

Three vehicles in one process from the runner's config, ports moved by 1000::

    quadcosim gateway --config gw.toml --port-offset 1000

Real time, paused, resumed and sped up from a pipe on standard input (one command a line)::

    quadcosim gateway --config gw.toml --mode realtime --control stdin
    python -m quadcosim.gateway.cli --config gw.toml --control stdin   # the same

When every vehicle listens, one line ``QUADCOSIM_GATEWAY_READY {json}`` is printed on stdout
(and the config's ``ready_file`` written); see :mod:`quadcosim.gateway.server`. With
``--control stdin`` the lines ``pause``, ``resume``, ``speed X`` and ``status`` on standard
input act on the clock, and each applied one is reported on stdout as
``QUADCOSIM_GATEWAY_CONTROL {json}``; see :mod:`quadcosim.gateway.control`.

Exit codes: 0 finished (end time or stop request: SIGINT/SIGTERM), 2 bad configuration,
3 autopilot time-out, 4 plant (FMU) failure, 1 other gateway error.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import threading
from pathlib import Path

from quadcosim.core import lifeline

from quadcosim.core.schema.common import replace
from quadcosim.core.schema.gateway import (
    MODES,
    ConfigError,
    GatewayConfig,
    VehicleConfig,
    config_from_mapping,
    load_config,
)

log = logging.getLogger(__name__)

READY_PREFIX = "QUADCOSIM_GATEWAY_READY "
CONTROL_PREFIX = "QUADCOSIM_GATEWAY_CONTROL "
CONTROL_CHANNELS = ("none", "stdin")


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the ``gateway`` arguments."""
    parser.add_argument("--instance", type=int, action="append", metavar="N",
                        help="vehicle instance to serve (repeat for several); with --config, a subset of its vehicles")
    parser.add_argument("--config", type=Path, metavar="FILE", help="gateway config TOML (schema: quadcosim.core.schema.gateway)")
    parser.add_argument("--mode", choices=MODES, help="lockstep (default) or realtime")
    parser.add_argument("--speed", type=float, help="real-time speed factor (sim s per wall s)")
    parser.add_argument("--dt", type=float, help="plant step [s] (default 0.004)")
    parser.add_argument("--port-offset", type=int, help="added to every port (vehicle N: 4560 + N + offset)")
    parser.add_argument("--bind", metavar="ADDR", help="listening address (default 127.0.0.1)")
    parser.add_argument("--vehicle", metavar="NAME", help="vehicle definition for vehicles not in --config (default os4)")
    parser.add_argument("--end-time", type=float, metavar="S", help="stop at this simulation time [s]")
    parser.add_argument("--altitude", type=float, metavar="M",
                        help="vehicles not in --config start hovering this high above home [m] (default: on the ground)")
    parser.add_argument("--output", type=Path, metavar="DIR",
                        help="write telemetry/<sysid>_<name>.parquet and mavlink/<sysid>_<name>.tlog under DIR")
    parser.add_argument("--ready-file", type=Path, metavar="FILE", help="write the ready info here as JSON")
    parser.add_argument("--summary-file", type=Path, metavar="FILE", help="write the exit summary here as JSON")
    parser.add_argument("--fmu", type=Path, metavar="FILE", help="Quadrotor.fmu (default: build it if needed)")
    parser.add_argument("--control", choices=CONTROL_CHANNELS, default="none",
                        help="real-time control lines (pause, resume, speed X, status) from this channel (default none)")


def config_from_args(args: argparse.Namespace) -> GatewayConfig:
    """The :class:`GatewayConfig` the command-line arguments describe."""
    if args.config is not None:
        cfg = load_config(args.config)
        if args.instance:
            wanted = set(args.instance)
            known = {v.instance for v in cfg.vehicles}
            missing = sorted(wanted - known)
            if missing:
                raise ConfigError([f"--instance {missing}: not in {args.config}; allowed: {sorted(known)}"], "command line")
            cfg = replace(cfg, vehicles=tuple(v for v in cfg.vehicles if v.instance in wanted))
    else:
        instances = args.instance or [0]
        raw = {"vehicle": [{"instance": n, "vehicle": args.vehicle or "os4"} for n in instances]}
        if args.altitude is not None:
            for v in raw["vehicle"]:
                v["initial"] = {"position": [0.0, 0.0, -float(args.altitude)]}
        cfg = config_from_mapping(raw, "command line")
    overrides = {}
    for name in ("mode", "speed", "dt", "port_offset", "bind", "end_time", "ready_file", "summary_file", "fmu"):
        value = getattr(args, name, None)
        if value is not None:
            overrides[name] = value
    if overrides:
        # Re-validate the overridden settings through the same checks as the file.
        probe = {"gateway": {k: (str(v) if isinstance(v, Path) else v) for k, v in overrides.items()},
                 "vehicle": [{"instance": 0}]}  # fmt: skip
        checked = config_from_mapping(probe, "command line")
        cfg = replace(cfg, **{k: getattr(checked, k) for k in overrides})
    if args.output is not None:
        out = Path(args.output)
        cfg = replace(cfg, vehicles=tuple(_with_outputs(v, out) for v in cfg.vehicles))
    return cfg


def _with_outputs(v: VehicleConfig, out: Path) -> VehicleConfig:
    stem = f"{v.sysid}_{v.name}"
    return replace(v, telemetry=out / "telemetry" / f"{stem}.parquet", tlog=out / "mavlink" / f"{stem}.tlog")


def run_gateway(config: GatewayConfig | str | Path, print_ready: bool = False, stop: threading.Event | None = None,
                control: str = "none") -> int:  # fmt: skip
    """Run a gateway to its end; the entry the scenario runner calls (e.g. in a subprocess).

    Parameters
    ----------
    config : GatewayConfig or path of a config TOML
    print_ready : bool
        Print ``QUADCOSIM_GATEWAY_READY {json}`` on stdout when listening.
    stop : threading.Event, optional
        Set to end the run; SIGINT and SIGTERM set it too (when called in the main thread).
    control : "none" or "stdin"
        Read real-time control lines from standard input (reported on stdout when
        ``print_ready``).

    Returns
    -------
    int
        Exit code (see the module docstring). Errors are logged, not raised.
    """
    from quadcosim.gateway.plant import PlantError

    from .server import AutopilotTimeout, GatewayError, serve

    try:
        cfg = config if isinstance(config, GatewayConfig) else load_config(config)
    except ConfigError as exc:
        log.error("%s", exc)
        return 2
    if control not in CONTROL_CHANNELS:
        log.error("control = %r: allowed %s", control, ", ".join(CONTROL_CHANNELS))
        return 2
    stop = stop or threading.Event()
    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, lambda *_: stop.set())

    def ready(info: dict) -> None:
        if print_ready:
            sys.stdout.write(READY_PREFIX + json.dumps(info) + "\n")
            sys.stdout.flush()

    def controlled(event: dict) -> None:
        if print_ready:
            sys.stdout.write(CONTROL_PREFIX + json.dumps(event) + "\n")
            sys.stdout.flush()

    control_fd = sys.stdin.fileno() if control == "stdin" else None
    try:
        serve(cfg, stop=stop, on_ready=ready, control_fd=control_fd, on_control=controlled)
    except AutopilotTimeout as exc:
        log.error("%s", exc)
        return 3
    except PlantError as exc:
        log.error("plant failure: %s", exc)
        return 4
    except (GatewayError, ValueError) as exc:
        log.error("%s", exc)
        return 1
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0


def main(args: argparse.Namespace) -> int:
    """Entry of ``quadcosim gateway``."""
    lifeline.follow_parent()  # started by a run: end with it
    try:
        cfg = config_from_args(args)
    except ConfigError as exc:
        print(exc, file=sys.stderr)
        return 2
    return run_gateway(cfg, print_ready=True, control=args.control)


if __name__ == "__main__":
    logging.basicConfig(level=logging.WARNING, format="%(name)s %(levelname)s: %(message)s")
    _parser = argparse.ArgumentParser(prog="python -m quadcosim.gateway.cli", description=__doc__.splitlines()[0])
    configure(_parser)
    sys.exit(main(_parser.parse_args()))
