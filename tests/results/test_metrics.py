"""Metrics on synthetic telemetry whose answers are known in closed form."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from quadcosim.core.schema.scenario import Scenario, StationaryObstacle, parse_scenario
from quadcosim.results import metrics as M
from quadcosim.results.load import Run, VehicleRun


def scenario(followers: int = 2, **sections: object) -> Scenario:
    """A valid scenario of a leader and ``followers`` (f1, f2 …) with the given sections."""
    team = [{"name": "leader", "role": "leader", "position": [0.0, 0.0]}]
    team += [{"name": f"f{k + 1}", "role": "follower", "position": [-5.0, 5.0 * (-1) ** k]} for k in range(followers)]
    return parse_scenario({"name": "small", "duration": 30.0, "path": {"kind": "straight", "length": 20.0},
                           "team": team, **sections})


def vehicle(name: str, role: str, t: np.ndarray, sysid: int = 1, **columns: np.ndarray) -> VehicleRun:
    data = {"t": np.asarray(t, dtype=float)}
    data.update({k: np.asarray(v, dtype=float) for k, v in columns.items()})
    return VehicleRun(sysid=sysid, name=name, role=role, data=data)


def moving(name: str, role: str, t: np.ndarray, p: np.ndarray, sysid: int = 1) -> VehicleRun:
    return vehicle(name, role, t, sysid, x=p[:, 0], y=p[:, 1], z=p[:, 2])


def grid(t_end: float, dt: float) -> np.ndarray:
    return np.arange(int(round(t_end / dt)) + 1) * dt


# ---- tracking -------------------------------------------------------------------------------


def test_tracking_rmse_of_known_sinusoid_and_constant_offset():
    # 4 whole periods of a 2 s sinusoid, sampled without the repeated end point: mean sin² = 1/2.
    dt, period, amp = 0.01, 2.0, 0.8
    t = np.arange(800) * dt
    ref = np.column_stack([0.5 * t, np.zeros_like(t), np.full_like(t, -10.0)])
    v = vehicle("leader", "leader", t,
                x=ref[:, 0] + amp * np.sin(2 * np.pi * t / period), y=ref[:, 1] + 0.3, z=ref[:, 2],
                x_ref=ref[:, 0], y_ref=ref[:, 1], z_ref=ref[:, 2])
    r = M.tracking_rmse(v)
    assert r["x"] == pytest.approx(amp / math.sqrt(2), abs=1e-12)
    assert r["y"] == pytest.approx(0.3, abs=1e-12)
    assert r["z"] == 0.0
    assert r["xyz"] == pytest.approx(math.sqrt(amp**2 / 2 + 0.09), abs=1e-12)


def test_tracking_rmse_skips_rows_without_reference_and_is_empty_without_columns():
    t = np.arange(4.0)
    v = vehicle("a", "leader", t, x=[1, 1, 1, 5], y=[0] * 4, z=[0] * 4,
                x_ref=[0, 0, 0, np.nan], y_ref=[0] * 4, z_ref=[0] * 4)
    assert M.tracking_rmse(v)["x"] == 1.0
    assert M.tracking_rmse(vehicle("b", "leader", t, x=t, y=t, z=t)) == {}


def test_attitude_peak_and_rms_and_yaw_error_wrapped():
    t = np.arange(400) * 0.01  # 2 periods of 2 s; t = 0.5 s is a sample, so the peak is hit
    phi = 0.1 * np.sin(np.pi * t)
    psi = np.full_like(t, math.pi - 0.05)
    v = vehicle("a", "leader", t, phi=phi, theta=-2 * phi, psi=psi, psi_ref=np.full_like(t, -math.pi + 0.05))
    s = M.attitude_stats(v)
    assert s["phi"]["peak_rad"] == pytest.approx(0.1, abs=1e-12)
    assert s["phi"]["rms_rad"] == pytest.approx(0.1 / math.sqrt(2), abs=1e-12)
    assert s["theta"]["peak_rad"] == pytest.approx(0.2, abs=1e-12)
    # ψ − ψ_ref = 2π − 0.1 wraps to −0.1 rad: a 0.1 rad heading error, not 6.18 rad.
    assert s["psi_error"]["peak_rad"] == pytest.approx(0.1, abs=1e-9)
    assert "psi" not in s


def test_control_effort_integrals():
    t = grid(10.0, 0.01)  # 5 whole periods of 2 s, trapezoid includes both ends
    const = np.full_like(t, 5.2)
    v = vehicle("a", "leader", t, U1=const, U2=0.3 * np.sin(np.pi * t), U3=np.zeros_like(t), U4=np.full_like(t, -0.01),
                omega_cmd_1=np.full_like(t, 400.0), omega_cmd_2=np.full_like(t, 400.0),
                omega_cmd_3=np.full_like(t, 400.0), omega_cmd_4=np.full_like(t, 400.0))
    e = M.control_effort(v)
    assert e["U1"] == pytest.approx(5.2**2 * 10.0, rel=1e-12)
    assert e["U2"] == pytest.approx(0.09 * 10.0 / 2, rel=1e-9)  # ∫ sin² over whole periods = T/2
    assert e["U3"] == 0.0
    assert e["U4"] == pytest.approx(1e-4 * 10.0, rel=1e-12)
    assert e["rotor"] == pytest.approx(4 * 400.0**2 * 10.0, rel=1e-12)


# ---- formation ------------------------------------------------------------------------------


def test_formation_error_uses_commanded_offsets_even_when_the_shape_changes():
    t = grid(20.0, 0.1)
    lead = np.column_stack([t, np.zeros_like(t), np.full_like(t, -10.0)])
    # commanded offset: triangle slot (−5, 5) until t = 10, then line slot (−10, 0)
    offset = np.where((t < 10.0)[:, None], [-5.0, 5.0, 0.0], [-10.0, 0.0, 0.0])
    fref = lead + offset
    fpos = fref + [0.2, -0.1, 0.0]
    L = vehicle("leader", "leader", t, x=lead[:, 0], y=lead[:, 1], z=lead[:, 2],
                x_ref=lead[:, 0], y_ref=lead[:, 1], z_ref=lead[:, 2])
    F = vehicle("f1", "follower", t, sysid=2, x=fpos[:, 0], y=fpos[:, 1], z=fpos[:, 2],
                x_ref=fref[:, 0], y_ref=fref[:, 1], z_ref=fref[:, 2])
    _, e = M.formation_error(L, F)
    np.testing.assert_allclose(e, np.tile([0.2, -0.1, 0.0], (len(t), 1)), atol=1e-12)


def test_formation_error_counts_the_leader_own_tracking_error_out():
    # Follower reference built from the leader's *actual* position: a leader lagging its
    # reference by 1 m must not show up as formation error.
    t = grid(5.0, 0.1)
    lref = np.column_stack([t, np.zeros_like(t), np.full_like(t, -10.0)])
    lpos = lref - [1.0, 0.0, 0.0]
    fref = lpos + [-5.0, 5.0, 0.0]
    L = vehicle("leader", "leader", t, x=lpos[:, 0], y=lpos[:, 1], z=lpos[:, 2],
                x_ref=lref[:, 0], y_ref=lref[:, 1], z_ref=lref[:, 2])
    F = vehicle("f1", "follower", t, 2, x=fref[:, 0], y=fref[:, 1], z=fref[:, 2],
                x_ref=fref[:, 0], y_ref=fref[:, 1], z_ref=fref[:, 2])
    _, e = M.formation_error(L, F)
    # actual offset (−5, 5, 0); commanded r_f − r_L = (−6, 5, 0): the 1 m is charged to the formation
    np.testing.assert_allclose(e, np.tile([1.0, 0.0, 0.0], (len(t), 1)), atol=1e-12)


def test_convergence_time_of_exponential_decay():
    dt = 0.01
    t = grid(20.0, dt)
    e = 5.0 * np.exp(-t / 2.0)
    tc = M.convergence_time(t, e, band=0.5, hold=2.0)
    assert tc == pytest.approx(2.0 * math.log(10.0), abs=dt)
    assert tc >= 2.0 * math.log(10.0)
    # a later excursion does not move the convergence time (the band was held 2 s before it)
    e2 = e.copy()
    e2[(t > 15) & (t < 16)] = 3.0
    assert M.convergence_time(t, e2, 0.5, 2.0) == tc
    # a window shorter than the hold at the very start does not count
    e3 = e.copy()
    e3[t < 1.0] = 0.0
    assert M.convergence_time(t, e3, 0.5, 2.0) == tc
    assert M.convergence_time(t, np.full_like(t, 1.0), 0.5, 2.0) is None


# ---- distances ------------------------------------------------------------------------------


def test_min_distance_of_crossing_straight_lines_between_samples():
    # A moves along x, B along y, 3 m below; both pass the origin at t = 5 s, which is not a
    # sample (dt = 0.3 s): the piecewise-linear minimum still finds exactly 3 m at 5 s.
    t = np.arange(40) * 0.3
    a = moving("a", "leader", t, np.column_stack([t - 5, 0 * t, 0 * t - 10]))
    b = moving("b", "follower", t, np.column_stack([0 * t, t - 5, 0 * t - 13]), 2)
    d, tm = M.min_pair_distance(a, b)
    assert d == pytest.approx(3.0, abs=1e-12)
    assert tm == pytest.approx(5.0, abs=1e-12)


def test_min_distance_of_lines_passing_the_crossing_at_different_times():
    t = np.arange(0.0, 12.0, 0.7)
    a = moving("a", "leader", t, np.column_stack([t - 5, 0 * t, 0 * t]))
    b = moving("b", "follower", t, np.column_stack([0 * t, t - 6, 0 * t]), 2)
    d, tm = M.min_pair_distance(a, b)
    # |d|² = (t − 5)² + (t − 6)², least at t = 5.5: √0.5
    assert d == pytest.approx(math.sqrt(0.5), abs=1e-12)
    assert tm == pytest.approx(5.5, abs=1e-12)


def test_separation_metrics_reports_the_closest_pair():
    t = np.arange(0.0, 10.0, 0.5)
    far = moving("leader", "leader", t, np.column_stack([t, 0 * t + 50, 0 * t]))
    a = moving("f1", "follower", t, np.column_stack([t, 0 * t, 0 * t]), 2)
    b = moving("f2", "follower", t, np.column_stack([t, 0 * t + 7, 0 * t]), 3)
    s = M.separation_metrics([far, a, b])
    assert s["pair"] == "f1-f2"
    assert s["min_distance_m"] == pytest.approx(7.0)
    assert s["pairs"]["leader-f1"]["min_distance_m"] == pytest.approx(50.0)


def test_rectangle_distance_outside_inside_and_above():
    r = StationaryObstacle(name="box", x_min=10.0, x_max=20.0, y_min=-5.0, y_max=5.0, height=10.0)
    pts = np.array([
        [15.0, 0.0, -5.0],     # inside
        [23.0, 9.0, -5.0],     # beyond the corner (3, 4): 5 m
        [5.0, 0.0, -5.0],      # 5 m before the face
        [15.0, 0.0, -12.0],    # 2 m above the top
        [23.0, 9.0, -22.0],    # corner and 12 m above the top: √(25 + 144) = 13
    ])
    np.testing.assert_allclose(M.rectangle_distance(r, pts), [0.0, 5.0, 5.0, 2.0, 13.0], atol=1e-12)
    unbounded = StationaryObstacle(name="wall", x_min=10.0, x_max=20.0, y_min=-5.0, y_max=5.0)
    assert M.rectangle_distance(unbounded, pts)[3] == 0.0


def test_obstacles_and_disturbances_come_from_the_typed_scenario():
    sc = scenario(obstacles=[{"name": "box", "x_min": 1.0, "x_max": 2.0, "y_min": 0.0, "y_max": 1.0}],
                  disturbances=[{"vehicle": "f1", "time": 9.0}, {"vehicle": "leader", "time": 3.0, "kind": "step"}])
    assert M.stationary_obstacles(sc) == sc.obstacles and M.stationary_obstacles(None) == ()
    assert [(d.vehicle, d.time) for d in M.scenario_disturbances(sc)] == [("leader", 3.0), ("f1", 9.0)]
    assert M.scenario_disturbances(None) == [] and M.nominal_offsets(None, ["f1"]) == {}


def test_resample_is_exact_on_a_shared_clock_and_interpolates_otherwise():
    t = np.arange(5) * 0.004
    v = np.arange(5.0) ** 2
    assert np.array_equal(M.resample(t, v, t.copy()), v)
    out = M.resample(np.array([0.0, 1.0]), np.array([0.0, 2.0]), np.array([0.25, 2.0]))
    assert out[0] == 0.5 and math.isnan(out[1])


# ---- disturbances ---------------------------------------------------------------------------


def test_rejection_time_of_known_exponential():
    dt, td, tau = 0.01, 10.0, 0.5
    t = grid(20.0, dt)
    e = np.where(t < td, 0.02, 0.02 + 1.0 * np.exp(-(t - td) / tau))
    r = M.rejection_time(t, e, td, margin=0.1, hold=1.0, pre_window=2.0)
    exact = tau * math.log(1.0 / 0.1)  # 1.0·exp(−s/τ) = 0.1
    assert r["pre_error_m"] == pytest.approx(0.02, abs=1e-15)
    assert r["band_m"] == pytest.approx(0.12, abs=1e-15)
    assert r["peak_error_m"] == pytest.approx(1.02, abs=1e-12)
    assert exact <= r["rejection_time_s"] <= exact + dt + 1e-12


def test_rejection_time_zero_when_never_out_and_none_when_never_back():
    t = grid(10.0, 0.01)
    small = np.where(t < 5, 0.02, 0.05)
    assert M.rejection_time(t, small, 5.0, margin=0.1)["rejection_time_s"] == 0.0
    stuck = np.where(t < 5, 0.02, 1.0)
    assert M.rejection_time(t, stuck, 5.0, margin=0.1)["rejection_time_s"] is None


def test_rejection_needs_the_hold_not_a_single_dip():
    t = grid(10.0, 0.01)
    e = np.where(t < 2, 0.0, 1.0)
    e[(t >= 3.0) & (t < 3.2)] = 0.0  # a 0.2 s dip back into the band
    e[t >= 6.0] = 0.0
    r = M.rejection_time(t, e, 2.0, margin=0.1, hold=1.0)
    assert r["rejection_time_s"] == pytest.approx(4.0, abs=1e-9)


# ---- compute_metrics ------------------------------------------------------------------------


def small_run(tmp_path: Path) -> Run:
    t = grid(30.0, 0.1)
    lref = np.column_stack([0.5 * t, 0 * t, 0 * t - 10])
    lpos = lref.copy()
    vs = [vehicle("leader", "leader", t, x=lpos[:, 0], y=lpos[:, 1], z=lpos[:, 2],
                  x_ref=lref[:, 0], y_ref=lref[:, 1], z_ref=lref[:, 2])]
    for k, (off, start) in enumerate((([-5, 5, 0], [7, 5, -10]), ([-5, -5, 0], [-7, -7, -10]))):
        fref = lref + off
        decay = np.exp(-t / 3.0)[:, None]
        fpos = fref + (np.array(start) - fref[0]) * decay
        vs.append(vehicle(f"f{k + 1}", "follower", t, sysid=k + 2, x=fpos[:, 0], y=fpos[:, 1], z=fpos[:, 2],
                          x_ref=fref[:, 0], y_ref=fref[:, 1], z_ref=fref[:, 2]))
    sc = scenario(obstacles=[{"name": "box", "x_min": 5.0, "x_max": 7.0, "y_min": 20.0, "y_max": 22.0}],
                  disturbances=[{"vehicle": "leader", "time": 12.0, "duration": 0.1}])
    return Run(folder=tmp_path, scenario=sc, vehicles=tuple(vs))


def test_compute_metrics_is_json_rounded_and_complete(tmp_path):
    run = small_run(tmp_path)
    m = M.compute_metrics(run)
    text = json.dumps(m, sort_keys=True)
    assert json.loads(text) == m
    assert m["duration_s"] == 30.0
    assert set(m["vehicles"]) == {"leader", "f1", "f2"}
    assert m["vehicles"]["leader"]["tracking_rmse_m"]["xyz"] == 0.0
    form = m["formation"]
    # f1 starts |(12, 0, 0)| = 12 m out, decaying with τ = 3 s: inside 0.5 m from 3·ln 24 = 9.53 s
    assert form["followers"]["f1"]["t_converged_s"] == pytest.approx(3 * math.log(24.0), abs=0.1)
    assert form["t_converged_s"] == max(form["followers"]["f1"]["t_converged_s"], form["followers"]["f2"]["t_converged_s"])
    assert form["rmse_after_convergence_m"] < 0.5
    assert m["obstacles"]["obstacle"] == "box"
    assert m["obstacles"]["obstacles"]["box"]["min_distance_m"] == pytest.approx(15.0, abs=1e-6)  # f1 at y = 5
    assert m["disturbances"][0]["vehicle"] == "leader"
    assert m["disturbances"][0]["rejection_time_s"] == 0.0
    # rounding: at most SIGNIFICANT_DIGITS significant digits everywhere
    def floats(o):
        if isinstance(o, float):
            yield o
        elif isinstance(o, dict):
            for v in o.values():
                yield from floats(v)
        elif isinstance(o, list):
            for v in o:
                yield from floats(v)
    assert all(float(f"{x:.{M.SIGNIFICANT_DIGITS}g}") == x for x in floats(m))


def test_round_floats_turns_nan_into_null_and_rejects_objects():
    assert M.round_floats({"a": math.nan, "b": [1.23456789, np.float64(2.0)], "c": np.int64(3)}) == \
        {"a": None, "b": [1.23457, 2.0], "c": 3}
    with pytest.raises(TypeError, match="not JSON-able"):
        M.round_floats({"x": object()})


def _team(t, lref, fref, fpos, psi_ref=None):
    extra = {} if psi_ref is None else {"psi_ref": psi_ref}
    L = vehicle("leader", "leader", t, x=lref[:, 0], y=lref[:, 1], z=lref[:, 2],
                x_ref=lref[:, 0], y_ref=lref[:, 1], z_ref=lref[:, 2], **extra)
    F = vehicle("f1", "follower", t, 2, x=fpos[:, 0], y=fpos[:, 1], z=fpos[:, 2],
                x_ref=fref[:, 0], y_ref=fref[:, 1], z_ref=fref[:, 2])
    return L, F


def test_convergence_is_to_the_nominal_slot_even_when_references_blend_the_join(tmp_path):
    # The follower's reference moves linearly from its start (12 m ahead of its slot) into the
    # slot over 15 s and is tracked perfectly: no formation error, but the team only reaches the
    # triangle when the slot error 12·(1 − t/15) is under 0.5 m, at t = 14.375 s.
    dt = 0.005
    t = grid(30.0, dt)
    lref = np.column_stack([t, 0 * t, 0 * t - 10])
    slot = lref + [-5.0, 5.0, 0.0]
    join = np.clip(1.0 - t / 15.0, 0.0, 1.0)[:, None] * [12.0, 0.0, 0.0]
    L, F = _team(t, lref, slot + join, slot + join)
    run = Run(tmp_path, scenario(1, formation={"offsets": [[-5.0, 5.0, 0.0]]}), (L, F))
    f = M.formation_metrics(run, M.MetricSettings())
    assert f["followers"]["f1"]["rmse_m"] == 0.0
    assert f["followers"]["f1"]["converged_to"] == "nominal slot"
    assert f["t_converged_s"] == pytest.approx(14.375, abs=dt + 1e-9)
    # without offsets in the scenario the commanded geometry decides, and it is met from t = 0
    run2 = Run(tmp_path, None, (L, F))
    assert M.formation_metrics(run2, M.MetricSettings())["t_converged_s"] == 0.0


def test_slot_error_in_the_leader_heading_frame():
    t = np.arange(3.0)
    lref = np.column_stack([0 * t, 10 * t, 0 * t - 10])  # flying east, ψ = π/2
    # 5 m behind and 5 m to the right of an east-bound leader is 5 m west and 5 m south
    fpos = lref + [-5.0, -5.0, 0.0]
    L, F = _team(t, lref, fpos, fpos, psi_ref=np.full_like(t, math.pi / 2))
    _, e = M.slot_error(L, F, [-5.0, 5.0, 0.0], frame="leader_heading")
    np.testing.assert_allclose(e, 0.0, atol=1e-12)
    _, e_world = M.slot_error(L, F, [-5.0, 5.0, 0.0], frame="world")
    np.testing.assert_allclose(e_world, np.tile([0.0, -10.0, 0.0], (3, 1)), atol=1e-12)


def test_rejection_peak_is_the_response_not_a_later_excursion():
    t = grid(30.0, 0.01)
    e = np.where(t < 10, 0.0, 0.5 * np.exp(-(t - 10) / 0.3))
    e[t >= 25] = 3.0  # something else, long after the disturbance was rejected
    r = M.rejection_time(t, e, 10.0, margin=0.1, hold=1.0)
    assert r["peak_error_m"] == pytest.approx(0.5, abs=1e-12)
    assert r["rejection_time_s"] == pytest.approx(0.3 * math.log(5.0), abs=0.01 + 1e-12)
    # never out of band: rejection 0, peak over the hold window after t_d
    quiet = np.where(t < 10, 0.0, 0.05)
    r = M.rejection_time(t, quiet, 10.005, margin=0.1, hold=1.0)
    assert r["rejection_time_s"] == 0.0 and r["peak_error_m"] == 0.05


def test_formation_error_series_in_metrics(tmp_path):
    m = M.compute_metrics(small_run(tmp_path))
    series = m["formation"]["error_over_time_m"]
    assert series["t_s"] == [float(k) for k in range(31)]
    # f1 starts 12 m from its slot and decays with τ = 3 s
    assert series["f1"][0] == pytest.approx(12.0, rel=1e-5)
    assert series["f1"][3] == pytest.approx(12.0 * math.exp(-1.0), rel=1e-5)


def test_mode_intervals():
    t = np.arange(6.0)
    v = VehicleRun(1, "leader", "leader", {"t": t}, {"mode": ("formation", "formation", "line", "bypass", "bypass", "formation")})
    assert M.mode_intervals(v) == [
        {"mode": "formation", "t_start_s": 0.0, "t_end_s": 2.0},
        {"mode": "line", "t_start_s": 2.0, "t_end_s": 3.0},
        {"mode": "bypass", "t_start_s": 3.0, "t_end_s": 5.0},
        {"mode": "formation", "t_start_s": 5.0, "t_end_s": 5.0},
    ]
    assert M.mode_intervals(vehicle("x", "leader", t)) == []
