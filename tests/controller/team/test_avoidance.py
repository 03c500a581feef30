"""Obstacle laws: circumscribed circle, bypass geometry and side rule, tracks, conflict resolution."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadcosim.controller.team.avoidance import (
    ObstacleTrack,
    OffsetFilter,
    bypass_primitives,
    choose_side,
    circumscribed_circle,
    cpa_distance,
    distance_to_rectangle,
    evasion_offset,
)
from quadcosim.controller.team.path import Geometry, right_normal


def test_circumscribed_circle_exact() -> None:
    c = circumscribed_circle(1.0, 7.0, -2.0, 6.0)  # 6 x 8 rectangle: diagonal 10
    assert c.center == (4.0, 2.0)
    assert c.radius == 5.0
    # every corner lies on the circle
    for x in (1.0, 7.0):
        for y in (-2.0, 6.0):
            assert math.dist((x, y), c.center) == pytest.approx(c.radius)


def test_distance_to_rectangle() -> None:
    assert distance_to_rectangle((0.0, 0.0), 3.0, 5.0, -1.0, 1.0) == 3.0
    assert distance_to_rectangle((8.0, 5.0), 3.0, 5.0, -1.0, 1.0) == 5.0
    assert distance_to_rectangle((4.0, 0.0, -10.0), 3.0, 5.0, -1.0, 1.0) == 0.0


def test_side_rule() -> None:
    assert choose_side(+2.0) == -1  # centre to the right of the path: pass on the left
    assert choose_side(-2.0) == +1  # centre to the left: pass on the right
    assert choose_side(0.0) == +1  # through the centre: the tie side, right by default
    assert choose_side(0.0, tie_side="left") == -1
    assert choose_side(-2.0, side_rule="left") == -1
    assert choose_side(+2.0, side_rule="right") == +1
    with pytest.raises(ValueError, match="allowed 'away', 'left', 'right'"):
        choose_side(1.0, side_rule="up")


def sample_bypass(bp, n: int = 40001):
    g = Geometry(bp.primitives)
    ss = np.linspace(0.0, g.length, n)
    pts = np.array([g.point(float(s))[0] for s in ss])
    tans = np.array([g.point(float(s))[1] for s in ss])
    return g, ss, pts, tans


@pytest.mark.parametrize(
    "lateral, rule, expected_side",
    [(-1.5, "away", +1), (+1.5, "away", -1), (0.0, "away", +1), (-1.5, "left", -1)],
    ids=["centre-left", "centre-right", "through-centre", "forced-towards-centre"],
)
def test_bypass_arc_geometry(lateral: float, rule: str, expected_side: int) -> None:
    # path along +x from the origin; obstacle 10 x 4 m centred at x = 40, y = lateral
    circle = circumscribed_circle(35.0, 45.0, lateral - 2.0, lateral + 2.0)
    side = choose_side(lateral, rule, "right")
    assert side == expected_side
    bp = bypass_primitives((0.0, 0.0), (1.0, 0.0), circle, safety_distance=5.0, fillet=5.0, side=side)
    g, ss, pts, tans = sample_bypass(bp)
    radius = circle.radius + 5.0
    assert bp.radius == radius
    # minimum distance to the centre equals R_c + δ_d
    d = np.linalg.norm(pts - np.asarray(circle.center), axis=1)
    assert d.min() == pytest.approx(radius, rel=1e-9)
    assert d.min() >= radius * (1 - 1e-12)
    # leaves and rejoins the path tangentially, on the path line
    np.testing.assert_allclose(pts[0], [0.0, 0.0])
    np.testing.assert_allclose(pts[-1], [bp.exit_u, 0.0], atol=1e-9)
    np.testing.assert_allclose(tans[0], [1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(tans[-1], [1.0, 0.0], atol=1e-9)
    # tangent continuity at every joint (and everywhere): no corner sharper than the sampling
    ds = ss[1] - ss[0]
    assert np.max(np.linalg.norm(np.diff(tans, axis=0), axis=1)) <= ds / bp.fillet * 1.001
    for a, b in zip(bp.primitives, bp.primitives[1:]):
        ta = a.point(a.length)[1]
        tb = b.point(0.0)[1]
        np.testing.assert_allclose(ta, tb, atol=1e-9)
    # the detour lies on the chosen side (+y is right when flying north)
    lateral_extent = pts[:, 1]
    if side > 0:
        assert lateral_extent.max() == pytest.approx(circle.center[1] + radius, rel=1e-6)
        assert lateral_extent.min() >= -1e-9
    else:
        assert lateral_extent.min() == pytest.approx(circle.center[1] - radius, rel=1e-6)
        assert lateral_extent.max() <= 1e-9
    # entry and exit symmetric about the centre
    assert bp.entry_u + bp.exit_u == pytest.approx(2 * 40.0)


def test_bypass_is_a_half_circle_in_the_limit_of_small_fillets() -> None:
    circle = circumscribed_circle(35.0, 45.0, -2.0, 2.0)
    bp = bypass_primitives((0.0, 0.0), (1.0, 0.0), circle, 5.0, fillet=1e-3, side=+1)
    arc = bp.primitives[2]
    assert abs(arc.sweep) == pytest.approx(math.pi, abs=0.03)


def test_bypass_in_any_direction() -> None:
    heading = np.array([math.cos(2.0), math.sin(2.0)])
    centre = np.array([3.0, 4.0]) + 30.0 * heading
    circle = circumscribed_circle(centre[0] - 3, centre[0] + 3, centre[1] - 3, centre[1] + 3)
    bp = bypass_primitives((3.0, 4.0), heading, circle, 4.0, 5.0, side=-1)
    _, _, pts, _ = sample_bypass(bp, 20001)
    d = np.linalg.norm(pts - centre, axis=1)
    assert d.min() == pytest.approx(circle.radius + 4.0, rel=1e-9)
    lat = (pts - np.array([3.0, 4.0])) @ right_normal(heading)
    assert lat.min() < -(circle.radius + 4.0) + 1e-6 and lat.max() <= 1e-9  # left side


def test_late_detection_shrinks_the_fillet_and_too_late_raises() -> None:
    circle = circumscribed_circle(-5.0, 5.0, 12.0, 18.0)  # centre 15 m ahead (path along +y)
    bp = bypass_primitives((0.0, 0.0), (0.0, 1.0), circle, 5.0, fillet=10.0, side=1)
    assert bp.fillet < 10.0 and bp.entry_u == pytest.approx(0.0, abs=1e-6)
    with pytest.raises(ValueError, match="too close"):
        bypass_primitives((0.0, 0.0), (0.0, 1.0), circle, 15.0, 5.0, 1)


def test_obstacle_track_estimates_velocity_from_reports() -> None:
    track = ObstacleTrack(window=0.5)
    v = np.array([1.0, -0.5, 0.0])
    for k in range(10):
        t = 0.1 * k
        assert track.add(t, np.array([20.0, 5.0, -10.0]) + v * t)
    assert not track.add(0.9, [0.0, 0.0, 0.0])  # a repeat of the last time is ignored
    assert not track.add(1.0, [math.nan, 0.0, 0.0])
    assert track.rejected == 1
    np.testing.assert_allclose(track.velocity(), v, atol=1e-12)
    np.testing.assert_allclose(track.predict(2.0), np.array([20.0, 5.0, -10.0]) + 2.0 * v, atol=1e-12)


def test_cpa_distance() -> None:
    # head-on with a 3 m miss distance
    assert cpa_distance(np.array([10.0, 3.0]), np.array([-2.0, 0.0]), 100.0) == pytest.approx(3.0)
    # separating: the closest point is now
    assert cpa_distance(np.array([10.0, 3.0]), np.array([2.0, 0.0]), 100.0) == pytest.approx(math.hypot(10, 3))
    # beyond the horizon
    assert cpa_distance(np.array([10.0, 0.0]), np.array([-1.0, 0.0]), 4.0) == pytest.approx(6.0)


def test_evasion_offset_clears_a_head_on_obstacle() -> None:
    members = np.array([[0.0, 0.0, -10.0], [-5.0, 5.0, -10.0], [-5.0, -5.0, -10.0]])
    vel = np.tile([1.0, 0.0, 0.0], (3, 1))
    obstacle = np.array([[60.0, 0.0, -10.0]])
    ovel = np.array([[-1.0, 0.0, 0.0]])
    normal = np.array([0.0, 1.0, 0.0])
    w = evasion_offset(members, vel, obstacle, ovel, normal, 0.0, 11.5, 40.0, 30.0, "right")
    assert w == pytest.approx(16.5)  # the left follower (−5 m) must pass 11.5 m clear: to the right
    shifted = members + w * normal
    d = cpa_distance(shifted - obstacle, vel - ovel, 40.0)
    assert d.min() >= 11.5 - 1e-9
    assert evasion_offset(members, vel, obstacle, ovel, normal, 0.0, 11.5, 40.0, 30.0, "left") == pytest.approx(-16.5)
    # a side once taken is kept
    assert evasion_offset(members, vel, obstacle, ovel, normal, -3.0, 11.5, 40.0, 30.0, "right") < 0
    # no conflict: an obstacle moving away, or far outside the horizon
    assert evasion_offset(members, vel, obstacle, -ovel * 3, normal, 0.0, 11.5, 40.0, 30.0) == 0.0
    assert evasion_offset(members, vel, np.array([[600.0, 0.0, -10.0]]), ovel, normal, 0.0, 11.5, 40.0, 30.0) == 0.0
    assert evasion_offset(members, vel, np.zeros((0, 3)), np.zeros((0, 3)), normal, 0.0, 11.5, 40.0, 30.0) == 0.0


def test_offset_filter_is_smooth_bounded_and_does_not_overshoot() -> None:
    f = OffsetFilter(rate=1.0, accel=0.5)
    ws, wds = [], []
    for _ in range(int(60 / 0.01)):
        w, wd, wdd = f.step(16.5, 0.01)
        ws.append(w)
        wds.append(wd)
        assert abs(wd) <= 1.0 + 1e-9 and abs(wdd) <= 0.5 + 1e-9
    assert ws[-1] == pytest.approx(16.5, abs=0.05)
    assert max(ws) <= 16.5 + 0.02
    assert np.max(np.abs(np.diff(wds))) <= 0.5 * 0.01 + 1e-12
