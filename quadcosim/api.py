"""The Python interface: fly a scenario, open a finished run, compare runs.

>>> import quadcosim                                                    # doctest: +SKIP
>>> run = quadcosim.run("scenarios/paper_scenario1.toml", figures=False)  # doctest: +SKIP
>>> run.metrics["formation"]["followers"]["follower1"]["rmse_after_convergence_m"]  # doctest: +SKIP
>>> leader = run.telemetry("leader")        # pandas DataFrame, index t [s], SI columns  # doctest: +SKIP
>>> leader[["x", "x_ref"]].plot()                                       # doctest: +SKIP
>>> other = quadcosim.run(run.scenario, controller="backstepping")      # doctest: +SKIP
>>> run.compare(other)                      # metrics side by side      # doctest: +SKIP

:func:`run` takes a scenario file or a :class:`~quadcosim.core.schema.scenario.Scenario`
(e.g. one from :func:`load_scenario` changed with :func:`replace_in` or ``model_copy``);
:func:`load` opens a results folder written earlier (by :func:`run` or ``quadcosim run``).
Both give a :class:`Run`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

from quadcosim.core.schema.scenario import Scenario, load_scenario, replace_in
from quadcosim.results import layout

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["Run", "run", "load", "load_scenario", "replace_in", "run_campaign"]


class Run:
    """A finished (or partial) run: its folder and everything in it.

    Attributes
    ----------
    folder : Path
        The results folder.
    """

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        if not (self.folder / layout.TELEMETRY_DIR).is_dir():
            raise layout.ResultsError(f"{self.folder} is not a results folder (it has no {layout.TELEMETRY_DIR}/)")
        self._frames: dict[str, pd.DataFrame] = {}

    def __repr__(self) -> str:
        return f"Run({str(self.folder)!r}, status={self.status!r}, vehicles={self.vehicles})"

    # -- what the folder holds -------------------------------------------------------------

    @cached_property
    def _loaded(self):
        from quadcosim.results.load import load_run

        return load_run(self.folder)

    @property
    def scenario(self) -> Scenario | None:
        """The scenario as flown (every default filled in), or None if the folder has none."""
        return self._loaded.scenario

    @property
    def name(self) -> str:
        """The scenario's name."""
        return self._loaded.name

    @property
    def vehicles(self) -> list[str]:
        """The vehicles' names, in system-id order (team first, then moving obstacles)."""
        return [v.name for v in self._loaded.vehicles]

    @property
    def metrics(self) -> dict[str, Any]:
        """``metrics.json`` (see :mod:`quadcosim.results.metrics`); computed if the folder has none."""
        path = self.folder / layout.METRICS_FILE
        if path.exists():
            return json.loads(path.read_text(encoding="utf-8"))
        from quadcosim.results.metrics import compute_metrics

        return compute_metrics(self._loaded)

    @property
    def status(self) -> str:
        """``done``, or ``interrupted`` / ``failed`` for a partial run."""
        from quadcosim.results.metrics import read_status

        return read_status(self.folder)

    @property
    def timing(self) -> dict[str, Any]:
        """``timing.json``: the machine-dependent figures (empty if absent)."""
        path = self.folder / layout.TIMING_FILE
        return json.loads(path.read_text(encoding="utf-8")) if path.exists() else {}

    @property
    def units(self) -> dict[str, str]:
        """Telemetry column → unit (``telemetry/units.json``)."""
        path = self.folder / layout.TELEMETRY_DIR / layout.UNITS_FILE
        return json.loads(path.read_text(encoding="utf-8")) if path.exists() else {}

    @property
    def figures(self) -> list[Path]:
        """The figures drawn (PNG and GIF), sorted by name; empty for a run flown without figures
        (:meth:`draw_figures` draws them)."""
        folder = self.folder / layout.FIGURES_DIR
        return sorted(p for p in folder.glob("*") if p.suffix in (".png", ".gif")) if folder.is_dir() else []

    @property
    def report(self) -> Path | None:
        """``report.html`` if written, else ``report.md``, else None."""
        for name in (layout.REPORT_HTML_FILE, layout.REPORT_FILE):
            if (self.folder / name).exists():
                return self.folder / name
        return None

    def telemetry(self, vehicle: str | None = None) -> pd.DataFrame:
        """One vehicle's telemetry as a pandas DataFrame: index ``t`` [s], columns in SI units
        (world NED, body FRD; ``df.attrs["units"]`` maps each to its unit). Default: the leader.

        Raises
        ------
        KeyError
            No vehicle of that name (the message lists them).
        """
        import pandas as pd

        v = self._vehicle(vehicle)
        if v.name not in self._frames:
            frame = pd.read_parquet(layout.telemetry_path(self.folder, v.sysid, v.name)).set_index("t")
            units = self.units
            frame.attrs["units"] = {c: units.get(c, "?") for c in frame.columns}
            frame.attrs["vehicle"] = v.name
            self._frames[v.name] = frame
        return self._frames[v.name]

    def _vehicle(self, name: str | None):
        if name is None:
            leader = self._loaded.leader()
            if leader is None:
                raise KeyError(f"run {self.folder} has no leader; vehicles: {self.vehicles}")
            return leader
        return self._loaded.vehicle(name)

    # -- doing things with it ---------------------------------------------------------------

    def draw_figures(self) -> list[Path]:
        """Draw (or re-draw) the figures and the reports, as ``quadcosim report RUN`` does."""
        from quadcosim.results.cli import make_reports

        make_reports([self.folder])
        return self.figures

    def compare(self, *others: Run) -> pd.DataFrame:
        """The numeric metrics of this run and ``others`` side by side: one row per metric
        (its path in ``metrics.json``, e.g. ``tracking_rmse_m.leader.x``), one column per run
        (labelled by its controller, else its folder), and for two runs ``difference``
        (other − this) and ``ratio`` (other / this)."""
        import pandas as pd

        runs = (self, *others)
        labels = [r.scenario.controller if r.scenario is not None else r.folder.name for r in runs]
        if len(set(labels)) != len(labels):
            labels = [f"{lab} ({r.folder.name})" for lab, r in zip(labels, runs)]
        table = pd.DataFrame({lab: pd.Series(_numbers(r.metrics)) for lab, r in zip(labels, runs)})
        if len(runs) == 2:
            a, b = table[labels[0]], table[labels[1]]
            table["difference"] = b - a
            table["ratio"] = (b / a).where(a != 0)
        table.index.name = "metric"
        return table


def _numbers(tree: Any, prefix: str = "") -> dict[str, float]:
    """The finite numbers of a JSON tree, keyed by their dotted path (list items by index)."""
    out: dict[str, float] = {}
    if isinstance(tree, Mapping):
        for k, v in tree.items():
            out.update(_numbers(v, f"{prefix}{k}."))
    elif isinstance(tree, list):
        for i, v in enumerate(tree):
            out.update(_numbers(v, f"{prefix}{i}."))
    elif isinstance(tree, (int, float)) and not isinstance(tree, bool) and math.isfinite(tree):
        out[prefix[:-1]] = float(tree)
    return out


def run(scenario: str | Path | Scenario, *, out: str | Path = "results", controller: str | None = None,
        figures: bool = True, progress: bool = False, **options: Any) -> Run:  # fmt: skip
    """Fly ``scenario`` end to end, as ``quadcosim run`` does, and return the :class:`Run`.

    Parameters
    ----------
    scenario : path or Scenario
        A scenario file, or a scenario object (e.g. changed in code with :func:`replace_in`).
    out : path
        Parent of the results folder.
    controller : "anfis" | "backstepping", optional
        Inner loop (default: the scenario's).
    figures : bool
        Draw the figures and animation (False: none; :meth:`Run.draw_figures` draws them later).
    progress : bool
        Show the progress bar on stderr.
    **options
        Further options of :func:`quadcosim.flight.runner.run_scenario`: ``realtime``, ``speed``,
        ``port_offset``, ``ground_links``, ``gateway_processes``, ``folder_name``.

    Raises
    ------
    ScenarioError
        The scenario is malformed (every problem listed; nothing was flown).
    RunError
        A process failed; ``.folder`` holds the partial results (open them with :func:`load`).
    """
    from quadcosim.flight.runner import run_scenario

    result = run_scenario(scenario, out=out, controller=controller, figures=figures, progress=progress, **options)
    return Run(result.folder)


def load(folder: str | Path) -> Run:
    """Open a results folder written by :func:`run` or ``quadcosim run``.

    A partial run whose processes were killed still holds its telemetry spools in ``.run/``:
    they are merged into its telemetry first.
    """
    from quadcosim.results.telemetry import merge_leftovers

    merge_leftovers(folder)
    return Run(folder)


def run_campaign(file: str | Path | None = None, **options: Any):
    """Run a campaign file on Dask, as ``quadcosim campaign`` does; returns its result (the
    campaign folder with ``runs.parquet`` and the report). Options: those of
    :func:`quadcosim.campaign.engine.run_campaign` (``out``, ``scheduler``, ``workers``,
    ``resume``, ``runs``, ``progress``)."""
    from quadcosim.campaign.engine import run_campaign as run_it

    return run_it(file, **options)
