"""Fly one scenario with both inner loops (ANFIS, backstepping) and put their metrics side by side.

``quadcosim run SCENARIO --compare`` does the same and writes a comparison report; this script
keeps the numbers: each follower's formation RMSE and the team's control effort per control.

Run ``python examples/compare_inner_loops.py`` (20 s of scenario 1 twice; ``results/``).
"""

from __future__ import annotations

import json
from pathlib import Path

import quadcosim.scenarios
from quadcosim.core.schema.scenario import load_scenario, replace_in
from quadcosim.flight.runner import run_scenario

INNER_LOOPS = ("anfis", "backstepping")
SCENARIO = Path(quadcosim.scenarios.__file__).with_name("paper_scenario1.toml")


def summary(metrics: dict) -> dict[str, float]:
    """The compared figures of one run's metrics, by row name (unit in brackets)."""
    rows = {}
    for name, follower in metrics["formation"]["followers"].items():
        rows[f"formation RMSE {name} [m]"] = follower["rmse_m"]
    units = metrics["units"]["control_effort"]
    for control in ("U1", "U2", "U3", "U4"):
        total = sum(v["control_effort"][control] for v in metrics["vehicles"].values())
        rows[f"control effort {control}, team [{units[control]}]"] = total
    return rows


def run(scenario: str | Path = SCENARIO, duration: float | None = 20.0, out: str | Path = "results",
        port_offset: int | str | None = "auto", progress: bool = True) -> dict[str, dict[str, float]]:  # fmt: skip
    """Fly ``scenario`` (shortened to ``duration`` [s] if given) once per inner loop.

    Returns
    -------
    dict
        Row name (see :func:`summary`) → {"anfis": value, "backstepping": value}.
    """
    sc = load_scenario(scenario)
    if duration is not None:
        sc = replace_in(sc, duration=float(duration))
    columns = {}
    for inner in INNER_LOOPS:
        result = run_scenario(sc, Path(out), controller=inner, port_offset=port_offset, progress=progress)
        columns[inner] = summary(json.loads((result.folder / "metrics.json").read_text(encoding="utf-8")))
    return {row: {inner: columns[inner][row] for inner in INNER_LOOPS} for row in columns[INNER_LOOPS[0]]}


if __name__ == "__main__":
    table = run()
    width = max(map(len, table))
    print(f"{'':{width}}  {'anfis':>12}  {'backstepping':>12}")
    for row, values in table.items():
        print(f"{row:{width}}  {values['anfis']:12.5g}  {values['backstepping']:12.5g}")
