"""Fly the paper's scenario 1 from Python and read its metrics.

The same run as ``quadcosim run scenarios/paper_scenario1.toml``: the gateway and controller
processes, lockstep, a results folder with telemetry, tlogs, figures and ``metrics.json``.
``duration`` shortens the flight (the scenario re-validated with it).

Run ``python examples/fly_paper_scenario1.py`` (60 s of flight; ``results/`` in the current folder).
"""

from __future__ import annotations

import json
from pathlib import Path

import quadcosim.scenarios
from quadcosim.core.schema.scenario import load_scenario, replace_in
from quadcosim.flight.runner import run_scenario

#: the shipped scenario file (installed with the package)
SCENARIO = Path(quadcosim.scenarios.__file__).with_name("paper_scenario1.toml")


def run(duration: float | None = None, out: str | Path = "results", controller: str | None = None,
        port_offset: int | str | None = "auto", progress: bool = True) -> dict:  # fmt: skip
    """Fly scenario 1 and return its metrics.

    Parameters
    ----------
    duration : float, optional
        Simulated time [s] (default: the scenario's, 60 s).
    out : path
        Parent folder of the results folder.
    controller : "anfis" | "backstepping", optional
        Inner loop (default: the scenario's, ANFIS).
    port_offset : int or "auto"
        Moves every port of the run ("auto": a free one).
    progress : bool
        Show the progress bar.

    Returns
    -------
    dict
        The contents of the run's ``metrics.json``, with ``folder`` (the results folder) added.
    """
    scenario = load_scenario(SCENARIO)
    if duration is not None:
        scenario = replace_in(scenario, duration=float(duration))
    result = run_scenario(scenario, out, controller=controller, port_offset=port_offset, progress=progress)
    metrics = json.loads((result.folder / "metrics.json").read_text(encoding="utf-8"))
    metrics["folder"] = str(result.folder)
    return metrics


if __name__ == "__main__":
    m = run()
    print(f"results in {m['folder']}")
    for name, follower in m["formation"]["followers"].items():
        print(f"{name}: formation RMSE {follower['rmse_m']:.3f} m, after convergence {follower['rmse_after_convergence_m']} m")
    print(f"closest approach {m['separation']['min_distance_m']:.2f} m ({m['separation']['pair']})")
