"""``quadcosim fmu build|info|validate``: every FMU of the project, plant, controller and reference.

The plant's own command (:mod:`quadcosim.fmu.cli`) knows only the plant, since the plant's
package imports nothing above it; this shell adds the controller FMU ``QuadrotorController`` and
the reference FMU ``FormationReference`` (:mod:`quadcosim.exchange.specs`), built in the same
FMI versions.
"""

from __future__ import annotations

import argparse
import sys

from quadcosim.fmu import cli as plant_cli
from quadcosim.fmu.build import FMI_VERSIONS, BuildError, ensure_fmu


def configure(parser: argparse.ArgumentParser) -> None:
    """The plant command's arguments; ``build`` builds every FMU."""
    plant_cli.configure(parser)


def _build_all(args: argparse.Namespace) -> int:
    from quadcosim.exchange.specs import CONTROLLER, REFERENCE

    versions = [args.fmi] if args.fmi is not None else sorted(FMI_VERSIONS)
    try:
        for spec in (None, CONTROLLER, REFERENCE):
            for fmi in versions:
                path = ensure_fmu(force=args.force, fmi=fmi) if spec is None else \
                    ensure_fmu(force=args.force, spec=spec, fmi=fmi)
                print(path)
    except BuildError as exc:
        print(f"quadcosim fmu: {exc}", file=sys.stderr)
        return 1
    return 0


def main(args: argparse.Namespace) -> int:
    """Run one ``fmu`` action; returns the exit status."""
    if args.action == "build":
        return _build_all(args)
    return plant_cli.main(args)
