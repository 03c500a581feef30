"""Formation shapes, follower slots and smooth shape transitions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadcosim.controller.team.formation import (
    Blend,
    Heading,
    line_lags,
    rigid_slot,
    smoothstep5,
    trail_slot,
    transition_time,
    triangle_offsets,
)
from quadcosim.controller.team.path import PathReference, SpeedProfile, polyline


def moving_leader(v: float = 1.5):
    def fn(t: float):
        return np.array([v * t, 0.0, -10.0]), np.array([v, 0.0, 0.0]), np.zeros(3)

    return fn


def test_paper_triangle_offsets_exact() -> None:
    o1, o2 = triangle_offsets(2, 5.0)
    np.testing.assert_array_equal(o1, [-5.0, 5.0, 0.0])
    np.testing.assert_array_equal(o2, [-5.0, -5.0, 0.0])
    assert np.linalg.norm(o1 - o2) == 10.0  # the paper: 10 m between the followers
    four = triangle_offsets(4, 5.0)
    np.testing.assert_array_equal(four[2], [-10.0, 10.0, 0.0])
    np.testing.assert_array_equal(four[3], [-10.0, -10.0, 0.0])
    assert line_lags(3, 10.0) == [10.0, 20.0, 30.0]


def test_rigid_slot_world_frame_is_leader_plus_offset() -> None:
    leader = (np.array([3.0, 4.0, -10.0]), np.array([1.0, 0.5, 0.0]), np.array([0.1, 0.0, 0.0]))
    p, v, a = rigid_slot(leader, [-5.0, 5.0, 0.0], "world")
    np.testing.assert_array_equal(p, [-2.0, 9.0, -10.0])
    np.testing.assert_array_equal(v, leader[1])
    np.testing.assert_array_equal(a, leader[2])


def test_rigid_slot_heading_frame_rotates_the_offset() -> None:
    leader = (np.zeros(3), np.zeros(3), np.zeros(3))
    # heading east (ψ = 90°): "behind and to the right" is west and south
    p, _, _ = rigid_slot(leader, [-5.0, 5.0, 0.0], "leader_heading", Heading(math.pi / 2))
    np.testing.assert_allclose(p, [-5.0, -5.0, 0.0], atol=1e-12)
    with pytest.raises(ValueError, match="allowed 'world', 'leader_heading'"):
        rigid_slot(leader, [0, 0, 0], "body")


def test_rigid_slot_heading_frame_derivatives_are_exact() -> None:
    omega, alpha = 0.3, 0.05

    def slot(t: float):
        h = Heading(omega * t + 0.5 * alpha * t**2, omega + alpha * t, alpha)
        return rigid_slot(moving_leader()(t), [-5.0, 5.0, 0.0], "leader_heading", h)

    t, h = 2.0, 1e-4
    p_m, p_0, p_p = slot(t - h)[0], slot(t), slot(t + h)[0]
    np.testing.assert_allclose(p_0[1], (p_p - p_m) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(p_0[2], (p_p - 2 * p_0[0] + p_m) / h**2, atol=1e-4)


def test_trail_slot_is_on_the_path_behind_the_leader() -> None:
    g = polyline([(0, 0), (40, 0), (40, 40)], 8.0)
    ref = PathReference(g, SpeedProfile(0.0, 0.0, 0.0, 1.0, 0.3, g.length), 10.0)
    t = 50.0
    now = ref(t)
    p, v, _ = trail_slot(ref, t, 10.0)
    back = g.point(now.s - 10.0)[0]
    np.testing.assert_allclose(p[:2], back)
    assert np.linalg.norm(v) == pytest.approx(now.s_dot)


def test_smoothstep5_endpoints() -> None:
    assert smoothstep5(0.0) == (0.0, 0.0, 0.0)
    assert smoothstep5(1.0) == (1.0, 0.0, 0.0)
    lam, d1, d2 = smoothstep5(0.5)
    assert lam == 0.5 and d1 == pytest.approx(1.875) and d2 == pytest.approx(0.0)


@pytest.mark.parametrize("polar", [False, True])
def test_blend_has_no_reference_jumps(polar: bool) -> None:
    leader = moving_leader()
    a = lambda t: rigid_slot(leader(t), [7.0, 5.0, 0.0])  # noqa: E731
    b = lambda t: rigid_slot(leader(t), [-5.0, 5.0, 0.0])  # noqa: E731
    blend = Blend(a, b, 1.0, 10.0, about=leader if polar else None)
    for t, ref in ((1.0, a), (11.0, b)):
        for got, want in zip(blend(t), ref(t)):
            np.testing.assert_allclose(got, want, atol=1e-6)
    # derivative consistency in the middle
    t, h = 4.3, 1e-4
    p_m, mid, p_p = blend(t - h)[0], blend(t), blend(t + h)[0]
    np.testing.assert_allclose(mid[1], (p_p - p_m) / (2 * h), atol=1e-4)
    np.testing.assert_allclose(mid[2], (p_p - 2 * mid[0] + p_m) / h**2, atol=2e-2)


def test_polar_blend_keeps_its_distance_to_the_leader() -> None:
    leader = moving_leader()
    a = lambda t: rigid_slot(leader(t), [7.0, 5.0, 0.0])  # noqa: E731
    b = lambda t: rigid_slot(leader(t), [-5.0, 5.0, 0.0])  # noqa: E731
    straight = Blend(a, b, 0.0, 10.0)
    polar = Blend(a, b, 0.0, 10.0, about=leader)
    ts = np.linspace(0.0, 10.0, 501)
    d_polar = [np.linalg.norm(polar(t)[0] - leader(t)[0]) for t in ts]
    d_straight = [np.linalg.norm(straight(t)[0] - leader(t)[0]) for t in ts]
    assert min(d_polar) >= math.hypot(5.0, 5.0) - 1e-9  # between the end radii 8.6 and 7.07 m
    assert min(d_straight) == pytest.approx(5.0, abs=1e-3)  # a straight blend passes closer


def test_transition_time_respects_the_velocity_limit() -> None:
    leader = moving_leader(1.0)
    a = lambda t: rigid_slot(leader(t), [-20.0, 0.0, 0.0])  # noqa: E731
    b = lambda t: rigid_slot(leader(t), [-5.0, -5.0, 0.0])  # noqa: E731
    T = transition_time(lambda T: Blend(a, b, 0.0, T), 0.0, 5.0, 2.0)
    # follower gains 15 m on a leader at 1 m/s: peak 1.875·15/T ≤ 0.95·2 − 1
    assert T >= 1.875 * 15.0 / 0.9 - 1e-6
    assert T <= 1.1 * 1.875 * 15.0 / 0.9 + 1e-6
    peak = max(np.abs(Blend(a, b, 0.0, T)(t)[1]).max() for t in np.linspace(0, T, 400))
    assert peak <= 2.0


def test_blend_rejects_zero_duration() -> None:
    f = moving_leader()
    with pytest.raises(ValueError, match="duration"):
        Blend(f, f, 0.0, 0.0)
