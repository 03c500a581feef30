"""The results read the telemetry block by block: streamed metrics equal the whole-flight
definitions, another vehicle's columns are resampled exactly as over the whole flight, and the
figures' view stays bounded whatever the flight's length."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadcosim.core.telemetry_table import TableWriter
from quadcosim.results import metrics as M
from quadcosim.results.blocks import Window, clock_of, iter_blocks
from quadcosim.results.load import load_run
from quadcosim.results.metrics_stream import stream_metrics
from quadcosim.results.view import FIGURE_COLUMNS, figure_view

from short_flights import fly

#: relative bound of the streamed sums (RMS, integrals) against the whole-array ones
SUM_BOUND = 1e-12


@pytest.fixture(scope="module")
def moving(tmp_path_factory):
    return fly(tmp_path_factory.mktemp("stream"), "paper_scenario2_moving", 12.0)


def _close(a, b, path=""):
    """Equal structure; floats equal within SUM_BOUND relative (nan/None alike)."""
    if isinstance(a, dict):
        assert set(a) == set(b), path
        for k in a:
            _close(a[k], b[k], f"{path}/{k}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _close(x, y, f"{path}[{i}]")
    elif isinstance(a, float) and isinstance(b, float):
        if math.isnan(a) or math.isnan(b):
            assert math.isnan(a) and math.isnan(b), path
        else:
            assert abs(a - b) <= SUM_BOUND * max(abs(a), abs(b), 1e-300), (path, a, b)
    else:
        assert a == b, (path, a, b)


@pytest.mark.parametrize("block_rows", [97, 1000, None])
def test_streamed_metrics_over_many_blocks_equal_the_whole_flight_ones(moving, block_rows):
    run = load_run(moving)
    assert stream_metrics(run, block_rows=block_rows) == M.compute_metrics(run)


def test_streamed_metrics_unrounded_are_within_the_stated_bound(moving, monkeypatch):
    monkeypatch.setattr(M, "round_floats", lambda obj, digits=6: obj)
    run = load_run(moving)
    whole = M.compute_metrics(run)
    _close(stream_metrics(run, block_rows=211), whole)


def test_metrics_json_is_the_streamed_computation(moving):
    import json

    data = json.loads((moving / "metrics.json").read_text(encoding="utf-8"))
    data.pop("status")
    assert data == M.compute_metrics(load_run(moving))


def _write(path, t, cols):
    names = ["t", *cols]
    block = np.column_stack([t, *cols.values()])
    with TableWriter(path, names) as w:
        for lo in range(0, len(t), 5000):
            w.write(block[lo : lo + 5000])
    return path


def test_window_resamples_as_the_whole_flight_interpolation(tmp_path):
    rng = np.random.default_rng(3)
    ta = np.cumsum(rng.uniform(0.001, 0.01, 20_000))
    tb = np.cumsum(rng.uniform(0.001, 0.02, 9_000)) + 0.05
    vb = rng.normal(size=tb.size)
    vb[rng.integers(0, tb.size, 50)] = np.nan
    b = _write(tmp_path / "b.parquet", tb, {"x": vb})
    win = Window(b, ["x"], same_clock=False, block_rows=333)
    got = np.concatenate([win.at(ta[lo : lo + 701])[:, 0] for lo in range(0, ta.size, 701)])
    want = M.resample(tb, vb, ta)
    assert np.array_equal(got, want, equal_nan=True)


def test_clock_tells_a_shared_clock_and_the_median_step(tmp_path):
    t = np.arange(1, 3001) * 0.004
    a = _write(tmp_path / "a.parquet", t, {"x": t})
    b = _write(tmp_path / "b.parquet", t.copy(), {"x": -t})
    c = _write(tmp_path / "c.parquet", t[:-1], {"x": t[:-1]})
    ca, cb, cc = clock_of(a, 77), clock_of(b), clock_of(c)
    assert ca.same_as(cb) and not ca.same_as(cc)
    assert ca.rows == 3000 and ca.t0 == t[0] and ca.t1 == t[-1]
    keys = np.maximum(np.round(t * 1e6).astype(np.int64), 1)
    assert ca.median_step_us == int(np.median(np.diff(keys)))


def test_blocks_cover_every_row_once_in_order(tmp_path):
    t = np.arange(12_345) * 0.004
    path = _write(tmp_path / "a.parquet", t, {"x": t * 2})
    got = np.concatenate([b["t"] for b in iter_blocks(path, ["t"], block_rows=1000)])
    assert np.array_equal(got, t)
    late = np.concatenate([b["t"] for b in iter_blocks(path, ["t"], t_from=30.0)])
    assert late[0] <= 30.0 and late[-1] == t[-1]  # whole row groups from the one holding t = 30 s


def test_the_figure_view_is_bounded_and_keeps_extremes_and_gaps(tmp_path):
    from quadcosim.results.load import Columns, Run, VehicleRun

    rows = []
    for n in (50_000, 400_000):
        t = np.arange(n) * 0.004
        x = np.sin(t / 7.0)
        x[n // 3] = 9.0  # a spike
        x[n // 2] = np.nan  # a gap
        cols = {c: x for c in FIGURE_COLUMNS if c != "t"}
        path = _write(tmp_path / f"{n}.parquet", t, cols)
        names = tuple(["t", *cols])
        run = Run(folder=tmp_path, scenario=None, vehicles=(VehicleRun(1, "leader", "leader", Columns(path, names), {}),))
        v = figure_view(run, buckets=500).vehicles[0]
        assert np.nanmax(v.data["x"]) == 9.0 and np.isnan(v.data["x"]).any()
        assert v.data["t"][0] == 0.0 and v.data["t"][-1] == t[-1]
        assert np.all(np.diff(v.data["t"]) > 0)
        rows.append(len(v.data["t"]))
    # bounded: the same rows for an 8x longer flight, within the blocks' edges
    assert rows[1] <= 4 * 500 + 2 * 100 and abs(rows[1] - rows[0]) <= 2 * 100


# --------------------------------------------------------------------------------------------
# the logs: written block by block, byte for byte the whole-array writers' files
# (reference_ulog.py and reference_gcs_tlog.py are frozen copies of those writers)

import reference_gcs_tlog  # noqa: E402
import reference_ulog  # noqa: E402

from quadcosim.results.gcs_tlog import write_gcs_tlog  # noqa: E402
from quadcosim.results.load import Run, VehicleRun  # noqa: E402
from quadcosim.results.ulog import write_ulog  # noqa: E402


def _same_logs(tmp_path, vehicle, scenario, block_sizes):
    ref_ulg, ref_tlog = tmp_path / "ref.ulg", tmp_path / "ref.tlog"
    reference_ulog.write_ulog(ref_ulg, vehicle, scenario)
    reference_gcs_tlog.write_gcs_tlog(ref_tlog, vehicle, scenario)
    for rows in block_sizes:
        ulg, tlog = tmp_path / f"{rows}.ulg", tmp_path / f"{rows}.tlog"
        write_ulog(ulg, vehicle, scenario, block_rows=rows)
        write_gcs_tlog(tlog, vehicle, scenario, block_rows=rows)
        assert ulg.read_bytes() == ref_ulg.read_bytes(), (vehicle.name, rows)
        assert tlog.read_bytes() == ref_tlog.read_bytes(), (vehicle.name, rows)


def test_logs_of_a_flight_written_in_small_blocks_are_the_whole_array_files(moving, tmp_path):
    run = load_run(moving)
    for v in run.vehicles:  # the team, and the moving obstacles (no mode column)
        _same_logs(tmp_path, v.fresh(), run.scenario, [None, 1, 97, 1000])


def _irregular_vehicle(n: int, seed: int, *, acc: bool, estimate: bool) -> VehicleRun:
    """Telemetry that exercises every carry: uneven steps (the gradient's non-uniform case),
    rows whose time does not advance, control columns with NaN stretches (held values), mode
    changes and unanswered rows, landing and take-off (arming, nav_state stretches)."""
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.choice([0.001, 0.002, 0.004, 0.0045], size=n))
    t[[50, 51, 400]] = t[[49, 49, 399]]  # time that does not advance
    d: dict[str, np.ndarray] = {"t": t}
    for c in ("x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r"):
        d[c] = np.cumsum(rng.normal(scale=0.01, size=n))
    for c in ("x_ref", "y_ref", "z_ref", "phi_ref", "theta_ref", "psi_ref", "U1", "U2", "U3", "U4"):
        d[c] = rng.normal(size=n)
    for j in range(1, 5):
        spin = np.where((t > 0.8) & (t < 1.6), 0.0, 400.0 + rng.normal(scale=5.0, size=n))
        d[f"omega_{j}"] = spin
        d[f"omega_cmd_{j}"] = spin + 1.0
    d["on_ground"] = ((t > 0.7) & (t < 1.8)).astype(float)
    if acc:
        for c in ("acc_x", "acc_y", "acc_z"):
            d[c] = rng.normal(size=n)
    if estimate:
        for c in ("x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi"):
            e = d[c] + rng.normal(scale=0.01, size=n)
            e[:30] = np.nan  # before the estimator's first fix
            d[c + "_est"] = e
    unanswered = rng.random(n) < 0.05
    unanswered[:5] = True  # the controller answers late
    for c in ("x_ref", "y_ref", "z_ref", "phi_ref", "theta_ref", "psi_ref", "U1", "U2", "U3", "U4",
              *(f"omega_cmd_{j}" for j in range(1, 5))):
        d[c][unanswered] = np.nan
    modes = np.array(["takeoff", "formation", "line", "bypass", "resume"], dtype=object)[np.minimum(np.arange(n) // 250, 4)]
    modes[unanswered] = ""
    return VehicleRun(sysid=2, name="follower1", role="follower", data=d, text={"mode": tuple(modes.tolist())})


@pytest.mark.parametrize("acc, estimate", [(True, False), (False, True)])
def test_logs_of_irregular_telemetry_written_in_small_blocks_are_the_whole_array_files(tmp_path, acc, estimate):
    from quadcosim.core.schema.scenario import load_scenario
    from short_flights import SCENARIOS

    scenario = load_scenario(SCENARIOS / "paper_scenario1.toml")
    v = _irregular_vehicle(1500, 7, acc=acc, estimate=estimate)
    _same_logs(tmp_path, v, scenario, [None, 1, 2, 33, 250])


def test_the_ulog_folds_the_group_the_whole_file_folds(tmp_path):
    """With rows every 20 ms, the 20 ms topics and vehicle_status are regular, and so is the
    100 ms group; when the 20 ms rows are uneven the writer finds another group first and writes
    the file again in that order."""
    for seed in range(3):
        rng = np.random.default_rng(seed)
        n = 600
        steps = np.where(rng.random(n) < 0.5, 0.02, 0.019)
        t = np.cumsum(steps)
        d = {c: rng.normal(size=n) for c in ("x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r")}
        d["t"] = t
        v = VehicleRun(sysid=1, name="leader", role="leader", data=d, text={})
        ref = tmp_path / "ref.ulg"
        reference_ulog.write_ulog(ref, v, None)
        for rows in (None, 7, 64):
            out = tmp_path / f"{rows}.ulg"
            write_ulog(out, v, None, block_rows=rows)
            assert out.read_bytes() == ref.read_bytes(), (seed, rows)


def test_the_writers_hold_blocks_not_the_flight(tmp_path, monkeypatch):
    """Fed a long flight in blocks, the writers never see more than a block and the row after it."""
    import quadcosim.results.ulog as U

    v = _irregular_vehicle(3000, 3, acc=True, estimate=False)
    seen = []
    original = U._Flight.__init__

    def spy(self, vehicle, block, *args):
        seen.append(len(block["t"]))
        original(self, vehicle, block, *args)

    monkeypatch.setattr(U._Flight, "__init__", spy)
    write_ulog(tmp_path / "a.ulg", v, None, block_rows=100)
    assert len(seen) >= 30 and max(seen) <= 100
