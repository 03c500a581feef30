"""Each paper scenario end to end: real gateways (real FMU through fmpy), real MAVLink over
loopback TCP/UDP, lockstep, full cascade with the shipped ANFIS inner loop; the metrics meet
the bounds stated per test."""

from __future__ import annotations

import math

import pytest

from quadcosim.results.load import load_run


pytestmark = pytest.mark.slow

#: scenario avoidance.member_distance: the triangle's closest pair (leader-follower) is 7.07 m
MEMBER_DISTANCE = 5.0


def _formation_holds(m: dict, rmse_after: float, t_converged: float) -> None:
    f = m["formation"]
    assert f["t_converged_s"] is not None and f["t_converged_s"] <= t_converged
    assert f["rmse_after_convergence_m"] <= rmse_after


def _team_separated(m: dict) -> None:
    assert m["separation"]["min_distance_m"] >= MEMBER_DISTANCE


def test_scenario1_free_flight(module_tmp, flight):
    result, m = flight("paper_scenario1", module_tmp)
    assert result.status == "done"
    # followers join the triangle from (7, 5) and (-7, -7) within the 15 s join time and then
    # hold their slots to within 5 cm RMS
    _formation_holds(m, rmse_after=0.05, t_converged=20.0)
    _team_separated(m)
    for name, v in m["vehicles"].items():
        assert v["tracking_rmse_m"]["xyz"] < 0.1, name
        # |v| <= 2 m/s flight needs only small tilts
        assert v["attitude"]["theta"]["peak_rad"] < 0.15, name
    run = load_run(result.folder)
    leader = run.leader()
    # the leader flew the 75 m path along x at the formation altitude
    assert leader.data["x"][-1] == pytest.approx(75.0, abs=0.5)
    assert leader.data["z"][-1] == pytest.approx(-10.0, abs=0.1)
    assert all(mode == "formation" for mode in leader.text["mode"])
    for fig in ("path_xy.png", "traj_x.png", "separation.png"):
        assert (result.folder / "figures" / fig).stat().st_size > 1000
    assert "real_time_factor" in result.timing


def test_scenario2_stationary_obstacle(module_tmp, flight):
    result, m = flight("paper_scenario2_static", module_tmp)
    modes = [x["mode"] for x in m["modes"]]
    # triangle -> single file -> bypass -> resume -> triangle, in that order
    assert modes == ["formation", "line", "bypass", "resume", "formation"]
    ob = m["obstacles"]["obstacles"]["block"]
    # the bypass arc keeps the circumscribed circle + 5 m safety distance from the centre,
    # so every vehicle stays at least ~5 m from the rectangle (10 cm tracking tolerance)
    assert ob["min_distance_m"] >= 4.9
    _team_separated(m)
    _formation_holds(m, rmse_after=0.1, t_converged=20.0)
    leader = load_run(result.folder).leader()
    # past the block (x_max = 45 m) and back on the path y = 0 after a detour to the right
    assert leader.data["x"][-1] > 60.0
    assert abs(leader.data["y"][-1]) < 0.2
    assert leader.data["y"].max() > 8.0


def test_scenario2_moving_obstacles(module_tmp, flight):
    result, m = flight("paper_scenario2_moving", module_tmp)
    obs = m["obstacles"]["obstacles"]
    assert set(obs) == {"slow_uav", "oncoming_uav"}
    # protected distance 10 m kept from both UAVs, which the team knew only by broadcast
    for name, o in obs.items():
        assert o["kind"] == "moving"
        assert o["min_distance_m"] >= 10.0, name
    _team_separated(m)
    run = load_run(result.folder)
    # the obstacles flew their scripted paths (their own autopilot): the slow one 0.5 m/s from x = 30
    slow = run.vehicle("slow_uav")
    assert slow.data["x"][-1] == pytest.approx(30.0 + 0.5 * 90.0, abs=3.0)
    oncoming = run.vehicle("oncoming_uav")
    assert oncoming.data["x"][-1] < 160.0 - 60.0


def test_disturbance_rejection(module_tmp, flight):
    result, m = flight("paper_disturbance", module_tmp)
    d = m["disturbances"]
    assert [x["vehicle"] for x in d] == ["leader", "follower1", "follower2"]
    for x in d:
        # a 2 N / 0.03 N·m pulse for 0.2 s knocks the vehicle off by tens of cm; it is back
        # within its band in under 3 s
        assert 0.05 < x["peak_error_m"] < 1.0, x
        assert x["rejection_time_s"] is not None and x["rejection_time_s"] < 3.0, x
    _team_separated(m)


def test_takeoff_from_ground(module_tmp, flight):
    result, m = flight("takeoff", module_tmp, duration=30.0)
    run = load_run(result.folder)
    leader = run.leader()
    assert leader.data["z"][0] == 0.0
    assert leader.text["mode"][0] == "takeoff"
    assert leader.text["mode"][-1] == "formation"
    for v in run.team():
        assert v.data["z"][-1] == pytest.approx(-10.0, abs=0.2), v.name
        assert math.isfinite(v.data["x"][-1])
    _team_separated(m)
