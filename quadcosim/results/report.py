"""Reports: one run (``report.md`` and ``report.html`` with its metrics and figures), or several
side by side.

A report is first built as a list of blocks (:mod:`quadcosim.results.report_blocks`), then
written as Markdown and as a self-contained HTML page (:mod:`quadcosim.results.report_html`),
so the two always say the same.

Reports hold no dates or machine figures, so a rerun of the same scenario gives the same files.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from quadcosim.core.schema.scenario import Scenario
from quadcosim.results import metrics as M
from quadcosim.results.layout import FIGURES_DIR, REPORT_FILE, REPORT_HTML_FILE
from quadcosim.results.load import Run
from quadcosim.results.metrics_stream import run_metrics
from quadcosim.results.report_blocks import Block, Bullets, Heading, Notice, Paragraph, Picture, Table, _fmt, to_markdown

if TYPE_CHECKING:  # matplotlib only where figures are drawn: a run without figures never imports it
    from quadcosim.results import figures as F

COMPARISON_DIR = "figures"
ANGLE_SYMBOL = {"phi": "φ", "theta": "θ"}
#: how to draw the figures of a run reported without them
DRAW_HINT = "quadcosim report <run folder>"


def controller_name(scenario: Scenario | None) -> str | None:
    """The inner-loop controller the scenario flew (None without a scenario)."""
    return scenario.controller if scenario is not None else None


def run_labels(runs: Sequence[Run]) -> list[str]:
    """A short distinct label per run: its controller name, else its folder name."""
    labels = [controller_name(r.scenario) or r.folder.name for r in runs]
    if len(set(labels)) != len(labels):
        labels = [f"{lab} ({r.folder.name})" for lab, r in zip(labels, runs)]
    return labels


def _get(d: object, *keys: str) -> object:
    for k in keys:
        if not isinstance(d, Mapping) or k not in d:
            return None
        d = d[k]
    return d


def metrics_blocks(m: Mapping[str, object]) -> list[Block]:
    """The tables (with their headings and notes) of one run's metrics dict
    (:func:`quadcosim.results.metrics.compute_metrics`)."""
    blocks: list[Block] = []
    vehicles = m.get("vehicles") or {}
    rows = []
    for name, v in vehicles.items():  # type: ignore[union-attr]
        att = v.get("attitude", {})
        rows.append((
            name, v.get("role"),
            _get(v, "tracking_rmse_m", "x"), _get(v, "tracking_rmse_m", "y"), _get(v, "tracking_rmse_m", "z"),
            _get(v, "tracking_rmse_m", "xyz"),
            _get(att, "phi", "peak_rad"), _get(att, "theta", "peak_rad"),
            _get(att, "phi", "rms_rad"), _get(att, "theta", "rms_rad"),
            _get(v, "control_effort", "U2"), _get(v, "control_effort", "U3"), _get(v, "control_effort", "U4"),
        ))
    blocks += [Heading(3, "Per vehicle"),
               _tab(["vehicle", "role", "RMSE x [m]", "RMSE y [m]", "RMSE z [m]", "RMSE 3-D [m]",
                     "peak φ [rad]", "peak θ [rad]", "RMS φ [rad]", "RMS θ [rad]",
                     "∫U2² [N²s]", "∫U3² [N²s]", "∫U4² [N²m²s]"], rows)]
    est_rows = [[name, _get(v, "estimation_error", "position_m", "rms"), _get(v, "estimation_error", "position_m", "peak"),
                 _get(v, "estimation_error", "velocity_m_s", "rms"), *(_get(v, "estimation_error", "attitude_rad", a, "rms")
                 for a in ("phi", "theta", "psi"))]
                for name, v in vehicles.items() if "estimation_error" in v]  # type: ignore[union-attr]  # fmt: skip
    if est_rows:
        blocks += [Heading(3, "State estimation"),
                   Paragraph("The autopilots flew on their own estimates from HIL_SENSOR and HIL_GPS; their error "
                             "against the plant's state:"),
                   _tab(["vehicle", "position RMS [m]", "position peak [m]", "velocity RMS [m/s]",
                         "φ RMS [rad]", "θ RMS [rad]", "ψ RMS [rad]"], est_rows)]
    form = m.get("formation") or {}
    if form:
        blocks += [Heading(3, "Formation"),
                   Paragraph(f"The team reached its formation slots at t = {_fmt(form.get('t_converged_s'))} s "
                             f"(every follower within {_fmt(_get(m, 'settings', 'convergence_band'))} m of its slot for "
                             f"{_fmt(_get(m, 'settings', 'convergence_hold'))} s); from then on the formation error "
                             f"(actual minus commanded offset from the leader) has RMSE "
                             f"{_fmt(form.get('rmse_after_convergence_m'))} m."),
                   _tab(["follower", "RMSE [m]", "max [m]", "converged at [s]", "RMSE after [m]"],
                        [[n, f.get("rmse_m"), f.get("max_error_m"), f.get("t_converged_s"), f.get("rmse_after_convergence_m")]
                         for n, f in form.get("followers", {}).items()])]
    sep = m.get("separation") or {}
    if sep:
        blocks += [Heading(3, "Separation"),
                   Paragraph(f"Minimum distance between team members: {_fmt(sep.get('min_distance_m'))} m "
                             f"({_fmt(sep.get('pair'))} at t = {_fmt(sep.get('t_s'))} s)."),
                   _tab(["pair", "min distance [m]", "at t [s]"],
                        [[k, p.get("min_distance_m"), p.get("t_s")] for k, p in sep.get("pairs", {}).items()])]
    obs = m.get("obstacles") or {}
    if obs:
        blocks += [Heading(3, "Obstacles"),
                   _tab(["obstacle", "kind", "min distance [m]", "vehicle", "at t [s]"],
                        [[k, o.get("kind"), o.get("min_distance_m"), o.get("vehicle"), o.get("t_s")]
                         for k, o in obs.get("obstacles", {}).items()])]
    modes = m.get("modes") or []
    if any(iv.get("mode") != "formation" for iv in modes):  # type: ignore[union-attr]
        blocks += [Heading(3, "Leader modes"),
                   _tab(["mode", "from [s]", "to [s]"], [[iv.get("mode"), iv.get("t_start_s"), iv.get("t_end_s")] for iv in modes])]
    dist = m.get("disturbances") or []
    if dist:
        blocks += [Heading(3, "Disturbances"),
                   Paragraph("Rejection time: from the disturbance until the tracking error is back within "
                             f"{_fmt(_get(m, 'settings', 'rejection_margin'))} m of its pre-disturbance level and "
                             f"stays there {_fmt(_get(m, 'settings', 'rejection_hold'))} s."),
                   _tab(["vehicle", "t [s]", "pre error [m]", "peak error [m]", "rejection time [s]"],
                        [[d.get("vehicle"), d.get("t_s"), d.get("pre_error_m"), d.get("peak_error_m"),
                          d.get("rejection_time_s")] for d in dist])]
    return blocks


def metrics_tables(m: Mapping[str, object]) -> list[str]:
    """Markdown lines of :func:`metrics_blocks` (one run's metrics tables)."""
    return to_markdown(metrics_blocks(m)).splitlines()


def _tab(header: Sequence[str], rows: Sequence[Sequence[object]]) -> Table:
    return Table(tuple(header), tuple(tuple(r) for r in rows))


def _figure_blocks(drawn: Sequence[F.FigureInfo], rel_dir: str) -> list[Block]:
    return [Picture(f"{rel_dir}/{f.filename}", f.caption, f.paper) for f in drawn]


def partial_notice(run: Run, status: str) -> Notice | None:
    """The warning a run whose ``status`` is not ``done`` opens with (None for a finished run)."""
    if status == "done":
        return None
    planned = f" of {run.scenario.duration:g} s" if run.scenario is not None else ""
    flown = max((float(v.t[-1]) for v in run.vehicles), default=0.0)
    return Notice(f"**Partial run** (status `{status}`): the flight ended at t = {flown:.2f} s{planned}; "
                  "the metrics and figures cover what was flown.")


def run_blocks(run: Run, m: Mapping[str, object], drawn: Sequence[F.FigureInfo] | None,
               animation: str | None = None, status: str = "done") -> list[Block]:  # fmt: skip
    """One run's report: title, the partial-run notice (``status`` not ``done``), description,
    the run's facts, metrics tables, then the animation (``animation``, relative to the report)
    and the figures (``drawn``, in ``figures/``), or, when ``drawn`` is None, how to draw them."""
    blocks: list[Block] = [Heading(1, run.name)]
    notice = partial_notice(run, status)
    if notice is not None:
        blocks.append(notice)
    desc = run.scenario.description if run.scenario is not None else ""
    if desc:
        blocks.append(Paragraph(desc.strip()))
    ctrl = controller_name(run.scenario)
    blocks += [
        Bullets((f"inner loop: {ctrl or 'not stated'}",
                 f"simulated: {_fmt(m.get('duration_s'))} s",
                 "vehicles: " + ", ".join(f"{v.sysid} {v.name} ({v.role})" for v in run.vehicles))),
        Heading(2, "Metrics"),
        Paragraph("All in SI (m, s, rad, N); the full set is in `metrics.json`."),
    ]
    blocks += metrics_blocks(m)
    blocks.append(Heading(2, "Figures"))
    if drawn is None:
        blocks.append(Paragraph(f"The figures and the flight animation were not drawn for this report; draw them "
                                f"with `{DRAW_HINT}`."))
        return blocks
    if animation is not None:
        blocks.append(Picture(animation, "Animation of the flight in the XY plane", embed=False))
    blocks += _figure_blocks(drawn, FIGURES_DIR)
    return blocks


def write_report(run: Run, out_dir: str | Path | None = None, settings: M.MetricSettings | None = None,
                 status: str = "done", *, figures: bool = True, animation: bool = True, workers: int | None = None,
                 metrics: Mapping[str, object] | None = None,
                 drawn: tuple[Sequence[F.FigureInfo], str | None] | None = None) -> Path:  # fmt: skip
    """Write ``<out_dir>/report.md`` and the self-contained ``<out_dir>/report.html`` (``out_dir``
    defaults to the run folder); return the Markdown report's path.

    ``figures``: draw the figures into ``<out_dir>/figures/`` (``workers``: see
    :func:`quadcosim.results.figures.draw_run_figures`) and, with ``animation``, the flight's
    GIF (:mod:`quadcosim.results.animation`); without figures the reports say how to draw them.
    ``metrics``: the run's metrics dict when already computed (else computed here with
    ``settings``). A run whose ``status`` is not ``done`` is marked partial at the top.
    The figures are drawn from the run's bounded figure view (:mod:`quadcosim.results.draw`);
    ``drawn``: the (figures, animation path) of figures already drawn into ``out_dir``, e.g. by
    a drawing process (:func:`quadcosim.results.draw.start`), instead of drawing them here.
    """
    from quadcosim.results import report_html  # it renders this module's blocks
    from quadcosim.results.draw import draw

    out_dir = Path(out_dir or run.folder)
    figs, gif = None, None
    if figures:
        figs, gif = drawn if drawn is not None else draw(run, out_dir, animation=animation, workers=workers)
        figs = list(figs)
    m = metrics if metrics is not None else run_metrics(run, settings)
    blocks = run_blocks(run, m, figs, gif, status)
    path = out_dir / REPORT_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(to_markdown(blocks), encoding="utf-8")
    report_html.write_html(blocks, out_dir / REPORT_HTML_FILE, title=run.name)
    return path


def _comparison_rows(ms: Sequence[Mapping[str, object]], runs: Sequence[Run]) -> list[list[object]]:
    rows: list[list[object]] = []
    leaders = [r.leader() for r in runs]
    for axis in ("x", "y", "z", "xyz"):
        rows.append([f"leader tracking RMSE {axis} [m]"] +
                    [_get(m, "vehicles", ld.name, "tracking_rmse_m", axis) if ld else None for m, ld in zip(ms, leaders)])
    rows.append(["formation converged at [s]"] + [_get(m, "formation", "t_converged_s") for m in ms])
    rows.append(["formation RMSE after convergence [m]"] + [_get(m, "formation", "rmse_after_convergence_m") for m in ms])
    rows.append(["min team separation [m]"] + [_get(m, "separation", "min_distance_m") for m in ms])
    rows.append(["min obstacle distance [m]"] + [_get(m, "obstacles", "min_distance_m") for m in ms])
    for ang in ("phi", "theta"):
        rows.append([f"peak {ANGLE_SYMBOL[ang]} magnitude over team [rad]"] + [
            _max([_get(v, "attitude", ang, "peak_rad") for v in (m.get("vehicles") or {}).values() if v.get("role") != "obstacle"])
            for m in ms])
    for ch, unit in (("U2", "N²s"), ("U3", "N²s"), ("U4", "N²m²s"), ("rotor", "rad²/s")):
        label = "∫ΣΩ_cmd² dt" if ch == "rotor" else f"∫{ch}² dt"
        rows.append([f"team effort {label} [{unit}]"] + [
            _sum([_get(v, "control_effort", ch) for v in (m.get("vehicles") or {}).values() if v.get("role") != "obstacle"])
            for m in ms])
    rows.append(["max disturbance rejection time [s]"] + [
        _max([d.get("rejection_time_s") for d in (m.get("disturbances") or [])], none_if_any_none=True) for m in ms])
    return rows


def _max(values: Sequence[object], none_if_any_none: bool = False) -> float | None:
    nums = [float(v) for v in values if isinstance(v, (int, float))]
    if not nums or (none_if_any_none and len(nums) != len(values)):
        return None
    return max(nums)


def _sum(values: Sequence[object]) -> float | None:
    nums = [float(v) for v in values if isinstance(v, (int, float))]
    return sum(nums) if nums else None


def write_comparison(runs: Sequence[Run], out_dir: str | Path, labels: Sequence[str] | None = None,
                     settings: M.MetricSettings | None = None) -> Path:
    """Side-by-side report of several runs (e.g. ANFIS vs backstepping on one scenario).

    Writes ``<out_dir>/report.md`` and ``<out_dir>/report.html`` with a metrics table (one
    column per run) and the comparison figures in ``<out_dir>/figures/``. Returns the Markdown
    report's path.
    """
    from quadcosim.results import report_html  # it renders this module's blocks

    if len(runs) < 2:
        raise ValueError(f"a comparison needs at least 2 runs, got {len(runs)}")
    labels = list(labels) if labels is not None else run_labels(runs)
    out_dir = Path(out_dir)
    from quadcosim.results import figures as F
    from quadcosim.results.view import figure_view

    drawn = F.draw_comparison_figures([figure_view(r) for r in runs], labels, out_dir / COMPARISON_DIR)
    ms = [run_metrics(r, settings) for r in runs]
    title = "Comparison: " + " vs ".join(labels)
    blocks: list[Block] = [
        Heading(1, title),
        Bullets(tuple(f"{lab}: `{r.folder}` (scenario {r.name})" for lab, r in zip(labels, runs))),
        Heading(2, "Metrics"),
        _tab(["metric", *labels], _comparison_rows(ms, runs)),
        Heading(2, "Figures"),
        *_figure_blocks(drawn, COMPARISON_DIR),
    ]
    path = out_dir / REPORT_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(to_markdown(blocks), encoding="utf-8")
    report_html.write_html(blocks, out_dir / REPORT_HTML_FILE, title=title)
    return path
