"""``quadcosim train-anfis``: regenerate the ANFIS attitude controller from its teacher.

The teacher flies the operating points through the co-simulation (``quadcosim run``'s gateway
and controller processes over MAVLink); a thin shell over :func:`quadcosim.training.train.run_training`.
"""

from __future__ import annotations

import argparse
from importlib import resources
from pathlib import Path


def default_points_file() -> Path:
    """The shipped operating-point file ``scenarios/training/default.toml``."""
    return Path(str(resources.files("quadcosim.scenarios") / "training" / "default.toml"))


DEFAULT_POINTS = default_points_file()


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the subcommand's arguments."""
    parser.add_argument(
        "--points",
        type=Path,
        default=DEFAULT_POINTS,
        help="operating-point file (TOML); default: scenarios/training/default.toml",
    )
    parser.add_argument("--epochs", type=int, default=None, help="training epochs (default: the file's, 2)")
    parser.add_argument("--seed", type=int, default=None, help="seed of the random excitation points (default: the file's)")
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output folder for anfis_{roll,pitch,yaw}.json/.fis (default: the package's controller/data)",
    )
    parser.add_argument(
        "--runs",
        type=Path,
        default=None,
        help="keep the co-simulation runs' results folders here (default: a temporary folder, removed)",
    )


def format_report(rep: dict) -> str:
    """The training report as text: RMSE per epoch, data ranges, the paper's ranges."""
    lines = []
    for ch, r in rep["channels"].items():
        tr = " ".join(f"{v:.4g}" for v in r["train_rmse"])
        ck = " ".join(f"{v:.4g}" for v in r["check_rmse"])
        p = r["paper"]
        lines += [
            f"{ch}: output {r['output']}, {r['n_train']} training / {r['n_check']} checking samples, "
            f"kept epoch {r['selected_epoch']}",
            f"  RMSE per epoch  train: {tr}   check: {ck}",
            f"  e    [rad]   {r['e_range'][0]:+.4g} … {r['e_range'][1]:+.4g}   (paper {p['e'][0]:+.4g} … {p['e'][1]:+.4g})",
            f"  ė    [rad/s] {r['edot_range'][0]:+.4g} … {r['edot_range'][1]:+.4g}   "
            f"(paper {p['edot'][0]:+.4g} … {p['edot'][1]:+.4g})",
            f"  out          {r['output_range'][0]:+.4g} … {r['output_range'][1]:+.4g}   "
            f"(paper {p['output'][0]:+.4g} … {p['output'][1]:+.4g}, units not stated)",
        ]
    if rep.get("ranges_vs_paper"):
        lines.append(f"ranges vs the paper: {rep['ranges_vs_paper']}")
    lines += ["wrote:"] + [f"  {f}" for f in rep["files"]]
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    """Run the pipeline and print its report."""
    from quadcosim.training.train import run_training

    if not args.points.is_file():
        raise SystemExit(f"train-anfis: --points {args.points}: no such file")
    if args.epochs is not None and args.epochs < 1:
        raise SystemExit("train-anfis: --epochs must be ≥ 1")
    rep = run_training(args.points, args.out, epochs=args.epochs, seed=args.seed, runs_dir=args.runs)
    print(format_report(rep))
    return 0
