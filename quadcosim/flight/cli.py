"""``quadcosim run SCENARIO``: fly a scenario end to end and write its results folder.

A thin shell over :func:`quadcosim.flight.runner.run_scenario` (and :func:`~quadcosim.flight.runner.run_compare`
for ``--compare``). Exit status: 0 done, 2 malformed scenario or option, or a results folder that
cannot be made or written (nothing started; one line names the path and the fix), 3 the run
failed (the folder holds what was flown), 130 interrupted (the folder holds what was
flown).

In real-time mode, on a terminal: space pauses and resumes, ``+`` doubles the speed, ``-``
halves it.
"""

from __future__ import annotations

import argparse
import sys


def _offset(text: str) -> int | str:
    if text == "auto":
        return text
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0 or 'auto', got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0 or 'auto', got {value}")
    return value


def _speed(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number > 0 (sim seconds per wall second), got {text!r}") from None
    if not value > 0 or value != value or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a number > 0 (sim seconds per wall second), got {text!r}")
    return value


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the ``run`` subcommand's arguments."""
    parser.add_argument("scenario", metavar="SCENARIO", help="scenario TOML file (see scenarios/README.md)")
    parser.add_argument("--controller", choices=("anfis", "backstepping"), default=None,
                        help="inner loop (default: the scenario's 'controller')")
    parser.add_argument("--compare", action="store_true", help="fly both inner loops and write a comparison report")
    parser.add_argument("--out", default="results", metavar="DIR", help="parent folder of the results folder (default: results)")
    parser.add_argument("--port-offset", type=_offset, default=None, metavar="K|auto",
                        help="move every port by K (default: a free offset)")
    parser.add_argument("--realtime", action="store_true", help="pace the plant to the wall clock (default: lockstep)")
    parser.add_argument("--speed", type=_speed, default=None, metavar="X", help="real-time speed factor (with --realtime)")
    parser.add_argument("--gateway-processes", type=int, default=1, metavar="N",
                        help="spread the vehicles over N gateway processes (default 1)")
    parser.add_argument("--ground-links", action="store_true",
                        help="PX4-style ground-station link per team vehicle (UDP to 14550 + offset): watch and command the team "
                             "from QGroundControl, MAVProxy or MAVSDK")
    parser.add_argument("--signing-key", default=None, metavar="KEY",
                        help="MAVLink 2 signing key of the ground-station links: 64 hex digits (the key) or a "
                             "passphrase (key = its SHA-256, as MAVProxy's 'signing setup'); with --ground-links")
    parser.add_argument("--require-signing", action="store_true",
                        help="refuse unsigned ground-station messages (commands get DENIED); needs --signing-key")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--no-figures", action="store_true",
                        help="draw no figures or animation (the reports say so; 'quadcosim report RUN' draws them later)")


def _warn_before_the_run(args: argparse.Namespace) -> None:
    """Warn (standard error) when the run's results would exceed 5 GB or its wall time an hour
    (:mod:`quadcosim.core.schema.estimate`); a scenario that does not load is the run's to report."""
    from quadcosim.core.schema.scenario import ScenarioError, load_scenario

    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError:
        return
    for warning in scenario.resource_warnings(runs=2 if args.compare else 1,
                                              mode="realtime" if args.realtime else None, speed=args.speed):
        print(f"warning: {warning}", file=sys.stderr)


def main(args: argparse.Namespace) -> int:
    """Entry point of ``quadcosim run``."""
    from quadcosim.flight.runner import RunError, run_compare, run_scenario
    from quadcosim.core.schema.scenario import ScenarioError

    if args.speed is not None and not args.realtime:
        print("error: --speed is for real-time runs; add --realtime", file=sys.stderr)
        return 2
    if args.compare and args.controller:
        print("error: --compare flies both inner loops; leave out --controller", file=sys.stderr)
        return 2
    if args.gateway_processes < 1:
        print("error: --gateway-processes must be >= 1", file=sys.stderr)
        return 2
    if (args.signing_key is not None or args.require_signing) and not args.ground_links:
        print("error: --signing-key and --require-signing are for the ground-station links; add --ground-links",
              file=sys.stderr)
        return 2
    if args.require_signing and not args.signing_key:
        print("error: --require-signing needs --signing-key KEY (64 hex digits or a passphrase)", file=sys.stderr)
        return 2
    if args.signing_key is not None:
        import os

        from quadcosim.controller.groundstation.signing import parse_key
        from quadcosim.controller.groundstation.hook import REQUIRE_SIGNING_ENV, SIGNING_KEY_ENV

        try:
            parse_key(args.signing_key)
        except ValueError as exc:
            print(f"error: --signing-key: {exc}", file=sys.stderr)
            return 2
        # the controller process inherits the key; it stays out of the results folder's files
        os.environ[SIGNING_KEY_ENV] = args.signing_key
        os.environ[REQUIRE_SIGNING_ENV] = "1" if args.require_signing else "0"
    _warn_before_the_run(args)
    kwargs = dict(port_offset=args.port_offset, realtime=args.realtime, speed=args.speed,
                  progress=not args.no_progress, gateway_processes=args.gateway_processes,
                  ground_links=args.ground_links, figures=not args.no_figures)  # fmt: skip
    try:
        if args.compare:
            runs, report = run_compare(args.scenario, args.out, **kwargs)
            for r in runs:
                print(f"{r.folder}  ({r.status}, x{(r.timing.get('real_time_factor') or 0):.1f} real time)")
            print(report)
            return 130 if any(r.status == "interrupted" for r in runs) else 0
        result = run_scenario(args.scenario, args.out, controller=args.controller, **kwargs)
    except ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except RunError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 3
    except OSError as exc:  # the results folder cannot be made or written (read-only, full, a file …)
        where = exc.filename or args.out
        print(f"error: cannot write {where}: {exc.strerror or exc}; choose another --out (a writable folder "
              "with free space)", file=sys.stderr)
        return 2
    rtf = result.timing.get("real_time_factor") or 0.0
    partial = "" if result.status == "done" else f", partial: t = {result.timing.get('sim_time_s', 0.0):.2f} s flown"
    print(f"{result.folder}  ({result.status}{partial}, x{rtf:.1f} real time)")
    if result.report is not None:
        print(result.report)
    return 130 if result.status == "interrupted" else 0
