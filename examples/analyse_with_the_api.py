"""A notebook-style session with the Python interface: fly, read, compare, export.

Flies the paper's disturbance scenario with both inner loops through ``quadcosim.run``, then
works on the results as a notebook would: the metrics as a dict, each vehicle's telemetry as a
pandas DataFrame (index ``t`` [s], SI units, NED), the two runs side by side with
``Run.compare``, a finished run opened again with ``quadcosim.load``, and its telemetry
exported as CSV for a spreadsheet.

Run ``python examples/analyse_with_the_api.py`` (two flights of 60 s; ``results/`` in the current folder).
"""

from __future__ import annotations

from pathlib import Path

import quadcosim
import quadcosim.scenarios

#: the shipped scenario file (installed with the package)
SCENARIO = Path(quadcosim.scenarios.__file__).with_name("paper_disturbance.toml")


def run(duration: float | None = None, out: str | Path = "results", figures: bool = False) -> dict:
    """Fly both inner loops and return what a notebook would look at.

    Parameters
    ----------
    duration : float, optional
        Simulated time [s] of each flight (default: the scenario's).
    out : path
        Parent folder of the results folders.
    figures : bool
        Draw the figures of each run.

    Returns
    -------
    dict
        ``runs`` (the two :class:`quadcosim.Run`), ``comparison`` (the metrics side by side, a
        DataFrame), ``worst_altitude_error_m`` per inner loop (the leader's, from its telemetry),
        ``peak_pitch_control_N`` per inner loop, and ``exported`` (the CSV files written).
    """
    scenario = quadcosim.load_scenario(SCENARIO)
    if duration is not None:  # a shorter flight keeps the disturbances that fall within it
        kept = [d for d in scenario.disturbances if d.time < duration]
        scenario = quadcosim.replace_in(scenario, duration=float(duration), disturbances=kept)
    hybrid = quadcosim.run(scenario, out=out, controller="anfis", figures=figures)
    baseline = quadcosim.run(scenario, out=out, controller="backstepping", figures=figures)

    worst, peak = {}, {}
    for name, r in (("anfis", hybrid), ("backstepping", baseline)):
        leader = r.telemetry("leader")  # a DataFrame indexed by t [s]
        worst[name] = float((leader["z"] - leader["z_ref"]).abs().max())
        peak[name] = float(leader["U3"].abs().max())

    comparison = hybrid.compare(baseline)
    reopened = quadcosim.load(hybrid.folder)  # the same run, from its folder
    from quadcosim.results.export import export_run

    exported = export_run(reopened.folder, "csv")
    return {"runs": (hybrid, baseline), "comparison": comparison, "worst_altitude_error_m": worst,
            "peak_pitch_control_N": peak, "exported": exported}


if __name__ == "__main__":
    got = run()
    table = got["comparison"]
    print(table.loc[[i for i in table.index if i.startswith("formation.followers")]].to_string())
    print("leader's worst altitude error [m]:", got["worst_altitude_error_m"])
    print("CSV:", *map(str, got["exported"]))
