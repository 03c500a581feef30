"""``quadcosim validate FILE``: check scenario files without flying.

Prints ``OK`` and a one-line summary per valid file, and a warning on standard error when its
run would take more than 5 GB of results or an hour of wall time (an estimate,
:mod:`quadcosim.core.schema.estimate`; the file is still valid); for an invalid one, every error
(field path, problem, allowed values) on standard error, and exits with code 2.
"""

from __future__ import annotations

import argparse
import sys

from quadcosim.campaign.cli import validate_campaign_files
from quadcosim.campaign.schema import is_campaign_file
from quadcosim.core.schema.scenario import ScenarioError, dump_scenario, load_scenario


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("files", nargs="+", metavar="FILE", help="scenario or campaign TOML file(s)")
    parser.add_argument("--dump", action="store_true",
                        help="also print each valid scenario with every default filled in")


def validate_files(files: list[str], dump: bool = False) -> int:
    """Validate each file; return 0 if all are valid, 2 otherwise (output goes to stdout/stderr)."""
    status = 0
    for name in files:
        if is_campaign_file(name):  # a [campaign] table: a campaign file (quadcosim.campaign.schema)
            status = max(status, validate_campaign_files([name], dump))
            continue
        try:
            scenario = load_scenario(name)
        except ScenarioError as exc:
            print(str(exc), file=sys.stderr)
            status = 2
            continue
        print(f"OK {name}: {scenario.summary()}")
        for warning in scenario.resource_warnings():
            print(f"warning: {warning}", file=sys.stderr)
        if dump:
            print(dump_scenario(scenario))
    return status


def main(args: argparse.Namespace) -> int:
    return validate_files(list(args.files), dump=bool(args.dump))
