"""The one command-line entry point, ``quadcosim``.

Each subcommand lives in the module that does the job; this file only routes. A subcommand
module exposes ``configure(parser)`` (adds its arguments) and ``main(args) -> int``. Modules are
imported only when their subcommand runs, so ``quadcosim --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

#: subcommand -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "fmu": ("quadcosim.exchange.fmu_cli", "build every FMU (plant, controller, reference; FMI 2.0 and 3.0), inspect and check them"),
    "gateway": ("quadcosim.gateway.cli", "run simulated vehicles (MAVLink HIL simulator side)"),
    "run": ("quadcosim.flight.cli", "fly a scenario end to end and write its results folder"),
    "campaign": ("quadcosim.campaign.cli", "run a campaign file (hundreds of varied runs) on Dask distributed"),
    "validate": ("quadcosim.validate_cli", "check a scenario or campaign file without flying"),
    "schema": ("quadcosim.schema_cli", "write the JSON Schema of a scenario file (for editors) or the README's key tables"),
    "report": ("quadcosim.results.cli", "re-draw or compare finished runs"),
    "export": ("quadcosim.results.export", "write a run's telemetry as CSV or another format"),
    "train-anfis": ("quadcosim.training.cli", "train the ANFIS attitude controller"),
    "ssp": ("quadcosim.exchange.ssp_cli", "export a scenario's closed loop as an SSP 1.0 archive, or run one in libcosim"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="quadcosim", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (_module, help_text) in SUBCOMMANDS.items():
        sub.add_parser(name, help=help_text, add_help=False)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    # Parse only the global options and the command name; the command's own parser takes the rest.
    known, rest = parser.parse_known_args(argv)
    if known.command is None:
        parser.print_help()
        return 2
    module_name, help_text = SUBCOMMANDS[known.command]
    module = importlib.import_module(module_name)
    sub_parser = argparse.ArgumentParser(prog=f"quadcosim {known.command}", description=help_text)
    module.configure(sub_parser)
    args = sub_parser.parse_args(rest)
    logging.basicConfig(
        level=logging.WARNING - 10 * min(known.verbose, 2),
        format="%(asctime)s %(name)s %(levelname)s: %(message)s",
    )
    return int(module.main(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
