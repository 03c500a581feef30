"""``quadcosim fmu build|info|validate``: build, inspect and check the plant FMU (FMI 2.0 and 3.0).

A thin shell over :func:`quadcosim.fmu.build.ensure_fmu` and fmpy. Without ``--fmi`` every
action covers both versions; with an FMU file, ``info`` and ``validate`` read its version from it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from quadcosim.fmu.build import FMI_VERSIONS, BuildError, ensure_fmu


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the ``fmu`` subcommand's arguments."""
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    b = sub.add_parser("build", help="build Quadrotor.fmu (FMI 2.0 and 3.0) if missing or older than its sources")
    b.add_argument("--force", action="store_true", help="rebuild even when up to date")
    i = sub.add_parser("info", help="print the FMU's variables, units and defaults")
    i.add_argument("fmu", nargs="?", type=Path, help="an FMU file (default: the project's)")
    v = sub.add_parser("validate", help="check the FMU with fmpy's validation")
    v.add_argument("fmu", nargs="?", type=Path, help="an FMU file (default: the project's)")
    for p in (b, i, v):
        p.add_argument("--fmi", type=int, choices=sorted(FMI_VERSIONS), default=None,
                       help="only this FMI version of the project's FMU (default: both)")


def validate(path: Path) -> list[str]:
    """Problems fmpy finds in an FMU of either FMI version (empty when valid)."""
    from fmpy.validation import validate_fmu

    return list(validate_fmu(str(path)))


def _versions(args: argparse.Namespace) -> list[int]:
    return [args.fmi] if args.fmi is not None else sorted(FMI_VERSIONS)


def main(args: argparse.Namespace) -> int:
    """Run one ``fmu`` action; returns the exit status."""
    try:
        if args.action == "build":
            for fmi in _versions(args):
                print(ensure_fmu(force=args.force, fmi=fmi))
            return 0
        if args.fmu is not None:
            paths = [args.fmu]
        else:
            paths = [ensure_fmu(fmi=fmi) for fmi in _versions(args)]
    except BuildError as exc:
        print(f"quadcosim fmu: {exc}", file=sys.stderr)
        return 1
    status = 0
    for path in paths:
        if not path.is_file():
            print(f"quadcosim fmu: {path} does not exist", file=sys.stderr)
            return 1
        if args.action == "info":
            from fmpy import dump

            dump(str(path))
            continue
        problems = validate(path)
        for problem in problems:
            print(problem)
        print(f"{path}: {'valid' if not problems else f'{len(problems)} problem(s)'}")
        status = status or (1 if problems else 0)
    return status
