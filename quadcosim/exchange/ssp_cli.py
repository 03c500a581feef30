"""``quadcosim ssp export|run``: a scenario's closed loop as an SSP 1.0 archive, and running one in libcosim.

A thin shell over :func:`quadcosim.exchange.ssp.export_ssp` and :func:`quadcosim.exchange.ssp.run_ssp`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the ``ssp`` subcommand's arguments."""
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    e = sub.add_parser("export", help="write a scenario's references, controllers and plants as an SSP 1.0 archive")
    e.add_argument("scenario", type=Path, metavar="SCENARIO", help="scenario file (.toml)")
    e.add_argument("--out", type=Path, default=None, metavar="FILE",
                   help="the .ssp file to write (default: <scenario name>.ssp in the working directory)")
    r = sub.add_parser("run", help="run an SSP archive in libcosim and write each vehicle's trajectory as CSV")
    r.add_argument("ssp", type=Path, metavar="FILE.ssp", help="an SSP archive (as 'quadcosim ssp export' writes)")
    r.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="folder of the CSV files (default: <FILE>_libcosim/ beside the archive)")
    r.add_argument("--stop-time", type=float, default=None, metavar="S",
                   help="end of the run [s] (default: the archive's DefaultExperiment stopTime)")


def main(args: argparse.Namespace) -> int:
    """Entry point of ``quadcosim ssp``: 0 on success, 2 on a malformed scenario or a missing archive, 1 on any
    other failure (a scenario the system cannot fly, an FMU that does not build, an OS error, libcosim)."""
    from quadcosim.core.schema.errors import ScenarioError
    from quadcosim.exchange.ssp import SSPError, export_ssp, run_ssp
    from quadcosim.fmu.build import BuildError

    try:
        if args.action == "export":
            print(export_ssp(args.scenario, args.out))
            return 0
        if not args.ssp.is_file():
            print(f"quadcosim ssp: {args.ssp} is not a file (give an .ssp archive)", file=sys.stderr)
            return 2
        out = args.out if args.out is not None else args.ssp.with_name(f"{args.ssp.stem}_libcosim")
        for path in run_ssp(args.ssp, out, stop_time=args.stop_time):
            print(path)
        return 0
    except ScenarioError as exc:
        print(f"quadcosim ssp: {exc}", file=sys.stderr)
        return 2
    except (SSPError, BuildError, ValueError) as exc:
        print(f"quadcosim ssp: {exc}", file=sys.stderr)
        return 1
