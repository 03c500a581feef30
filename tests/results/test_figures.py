"""Figures of a real flight: honest axis ranges, no offset texts, faithful thinning, same bytes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from quadcosim.core.schema.scenario import parse_scenario

from quadcosim.results import figures as F
from quadcosim.results.load import load_run

from short_flights import fly


@pytest.fixture(scope="module")
def level_run(tmp_path_factory):
    """paper_disturbance for 30 s: a level flight at 10 m, the leader kicked at 25 s."""
    return load_run(fly(tmp_path_factory.mktemp("level"), "paper_disturbance", 30.0))


def drawn(fig: Figure) -> Figure:
    FigureCanvasAgg(fig).draw()
    return fig


def offset_texts(fig: Figure) -> list[str]:
    return [a.get_offset_text().get_text() for ax in fig.axes
            for a in (ax.xaxis, ax.yaxis, getattr(ax, "zaxis", None)) if a is not None]


def span(lim: tuple[float, float]) -> float:
    return abs(lim[1] - lim[0])


def test_level_flight_z_axis_spans_the_formation_scale_and_has_no_offset_text(level_run):
    z = np.concatenate([v.data["z"] for v in level_run.team()])
    assert np.ptp(z) < 0.5  # the flight really is level: centimetres of motion, at 10 m
    minimum = F.position_span(level_run.scenario)
    assert minimum == 5.0  # the paper's formation offsets (−5, ±5)
    fig = drawn(F.axis_figure(level_run, "z"))
    ax = fig.axes[0]
    lo, hi = ax.get_ylim()
    assert lo > hi  # NED z drawn inverted: up on the page is up in the air
    assert span((lo, hi)) >= minimum - 1e-9
    assert (lo + hi) / 2 == pytest.approx((z.min() + z.max()) / 2, abs=0.01)  # centred on the data
    assert offset_texts(fig) == ["", ""]
    labels = [t.get_text() for t in ax.get_yticklabels()]
    assert any("10" in s for s in labels)  # the altitude itself, not an offset from it

    xyz = drawn(F.path_xyz_figure(level_run))
    assert span(xyz.axes[0].get_zlim()) >= minimum - 1e-9
    assert set(offset_texts(xyz)) == {""}
    xz = drawn(F.path_xz_figure(level_run))
    assert span(xz.axes[0].get_ylim()) >= minimum - 1e-9


def test_no_figure_shows_an_offset_and_velocity_and_control_axes_keep_their_spans(level_run):
    for spec in F.RUN_FIGURES:
        fig = spec.build(level_run, *spec.args)
        if fig is not None:
            assert set(offset_texts(drawn(fig))) == {""}, spec.filename
    limit = F.velocity_limit(level_run.scenario)
    vz = drawn(F.velocity_figure(level_run, "z")).axes[0]
    assert span(vz.get_ylim()) >= 2 * limit and min(vz.get_ylim()) <= -limit and max(vz.get_ylim()) >= limit
    for channel, (col, _) in F.CONTROL_CHANNELS.items():
        ax = drawn(F.control_figure(level_run, channel)).axes[0]
        assert span(ax.get_ylim()) >= F.CONTROL_MIN_SPAN[col] - 1e-12, channel
        data = np.concatenate([v.data[col] for v in level_run.team()])
        assert min(ax.get_ylim()) <= np.nanmin(data) and max(ax.get_ylim()) >= np.nanmax(data)


def test_position_span_follows_the_formation():
    base = {"name": "s", "duration": 10.0, "path": {"kind": "straight", "length": 50.0},
            "team": [{"name": "leader", "role": "leader", "position": [0.0, 0.0]},
                     {"name": "f1", "role": "follower", "position": [-8.0, 8.0]}]}
    assert F.position_span(None) == 1.0
    assert F.position_span(parse_scenario({**base, "formation": {"offsets": [[-8.0, 8.0]]}})) == 8.0
    assert F.position_span(parse_scenario({**base, "formation": {"spacing": 6.0}})) == 6.0
    assert F.position_span(parse_scenario({**base, "formation": {"shape": "line", "line_spacing": 12.0}})) == 12.0


def test_thinning_keeps_extremes_gaps_and_ends():
    n = 200_001
    t = np.linspace(0.0, 800.0, n)
    y = np.sin(t)
    y[123_457] = 9.0  # a one-sample spike
    y[50_001] = -7.0
    y[150_000:150_003] = np.nan  # a gap
    tt, yy = F.thin(t, y)
    assert len(tt) <= 3 * F.DRAW_BUCKETS + 2
    assert tt[0] == t[0] and tt[-1] == t[-1]
    assert np.nanmax(yy) == 9.0 and np.nanmin(yy) == -7.0
    assert np.isnan(yy).any()
    assert np.all(np.diff(tt) > 0)  # still in time order
    # per bucket the thinned series covers the same range as the full one
    size = -(-n // F.DRAW_BUCKETS)
    k = 77
    sl = slice(k * size, (k + 1) * size)
    inside = (tt >= t[sl][0]) & (tt <= t[sl][-1])
    assert np.nanmax(yy[inside]) == np.nanmax(y[sl]) and np.nanmin(yy[inside]) == np.nanmin(y[sl])
    short = np.arange(1000.0)
    assert F.thin(short, short)[0] is not None and len(F.thin(short, short)[0]) == 1000
    # a path keeps the extremes of every coordinate
    x = np.cos(t)
    x[99_999] = 5.0
    px, py = F.thin_path(x, y)
    assert px.max() == 5.0 and np.nanmax(py) == 9.0


def test_thinned_series_draw_as_the_full_ones(level_run):
    """Drawn from about a tenth of the samples, the figure is the same to the eye: hardly a pixel
    differs by more than a quarter of the colour range."""
    def render(thin: bool) -> np.ndarray:
        fig = Figure(figsize=F.SIZE, dpi=F.DPI)
        canvas = FigureCanvasAgg(fig)
        ax = fig.add_subplot()
        for v in level_run.team():
            t, z = (F.thin(v.t, v.data["z"]) if thin else (v.t, v.data["z"]))
            ax.plot(t, z, lw=1.2, color=F.vehicle_colour(level_run, v))
        z = np.concatenate([v.data["z"] for v in level_run.team()])
        ax.set_ylim(z.min(), z.max())  # the spikes fill the plot: the hardest case
        canvas.draw()
        return np.asarray(canvas.buffer_rgba())[..., :3].astype(int)

    leader = level_run.leader()
    assert len(F.thin(leader.t, leader.data["z"])[0]) < len(leader.t) / 3
    diff = np.abs(render(True) - render(False)).max(axis=2)
    assert (diff > 64).mean() < 1e-3


def test_figures_are_the_same_bytes_every_time_and_in_parallel(level_run, tmp_path):
    def pngs(folder: Path) -> dict[str, bytes]:
        return {p.name: p.read_bytes() for p in sorted(folder.glob("*.png"))}

    first = F.draw_run_figures(level_run, tmp_path / "a")
    F.draw_run_figures(level_run, tmp_path / "b")
    parallel = F.draw_run_figures(level_run, tmp_path / "c", workers=2)
    a = pngs(tmp_path / "a")
    assert sorted(a) == sorted(f.filename for f in first) and len(a) == 15
    assert pngs(tmp_path / "b") == a
    assert parallel == first and pngs(tmp_path / "c") == a
    assert all(b"Software" not in data for data in a.values())


def test_figures_shared_with_a_drawing_process_are_each_drawn_once_as_the_same_bytes(level_run, tmp_path):
    """The end of a run: a child process draws the animation and then figures from the last one
    back, this process figures from the first one on; each file is drawn by exactly one of them
    and is the same bytes as when one process draws them all."""
    import shutil

    from quadcosim.results import draw

    alone = F.draw_run_figures(level_run, tmp_path / "alone" / "figures")
    shutil.rmtree(draw.claims_dir(level_run.folder), ignore_errors=True)
    child = draw.start(level_run.folder, tmp_path / "shared", shared=True)
    try:
        here, gif = draw.draw(load_run(level_run.folder), tmp_path / "shared", animation=False, shared=True)
        there, child_gif, _rss = child.result(timeout=300)
    finally:
        shutil.rmtree(draw.claims_dir(level_run.folder), ignore_errors=True)
    assert gif is None and child_gif == "figures/flight.gif"
    names_here, names_there = {f.filename for f in here}, {f.filename for f in there}
    assert not names_here & names_there
    assert names_here | names_there == {f.filename for f in alone}
    for f in alone:
        assert (tmp_path / "shared" / "figures" / f.filename).read_bytes() == \
            (tmp_path / "alone" / "figures" / f.filename).read_bytes()  # fmt: skip
