"""Mixer saturation against an independent linear program, its continuity, and the PX4 quad-X layout
against the real plant FMU (layout = 1)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from fmpy import extract, instantiate_fmu, read_model_description
from scipy.optimize import linprog

from quadcosim.fmu.build import ensure_fmu

from quadcosim.controller.laws.mixer import (
    forward,
    forward_quad_x,
    mix,
    mix_quad_x,
    residual_speed,
    residual_speed_quad_x,
)
from quadcosim.controller.laws.params import NominalParams

P = NominalParams()
W = P.omega_max**2
LAYOUTS = {"plus": (mix, forward), "quad_x": (mix_quad_x, forward_quad_x)}


def _moment_rows(layout: str) -> np.ndarray:
    """Rows mapping w = Ω² to (U1, U2, U3, U4), written from the rotor positions and spins."""
    if layout == "plus":
        pos = [(1, 0), (0, 1), (-1, 0), (0, -1)]
        spin = [1, -1, 1, -1]  # +1 clockwise seen from above = about +z FRD
        arm = P.l
    else:
        pos = [(1, 1), (-1, -1), (1, -1), (-1, 1)]
        spin = [-1, -1, 1, 1]
        arm = P.l / math.sqrt(2)
    rows = np.zeros((4, 4))
    for j, ((x, y), s) in enumerate(zip(pos, spin)):
        force = -P.b  # per unit w, along z FRD
        rows[0, j] = P.b
        rows[1, j] = (y * arm * force) / P.l  # τx = r_y·F_z, U2 = τx / l
        rows[2, j] = (-x * arm * force) / P.l  # τy = −r_x·F_z
        rows[3, j] = -s * P.d  # drag torque opposes the spin
    return rows


def _largest_scale_lp(layout: str, u1: float, u2: float, u3: float) -> float:
    """max k s.t. some w in [0, W]^4 gives U1 = u1, (U2, U3) = k·(u2, u3), any U4."""
    a = _moment_rows(layout)
    # variables: w1..w4, k ; maximise k
    a_eq = np.zeros((3, 5))
    a_eq[0, :4] = a[0]
    a_eq[1, :4], a_eq[1, 4] = a[1], -u2
    a_eq[2, :4], a_eq[2, 4] = a[2], -u3
    res = linprog(c=[0, 0, 0, 0, -1], A_eq=a_eq, b_eq=[u1, 0, 0], bounds=[(0, W)] * 4 + [(0, 1)],
                  method="highs")
    assert res.status == 0
    return float(res.x[4])


@pytest.mark.parametrize("layout", LAYOUTS)
def test_forward_matrices_are_the_rotor_geometry(layout):
    _mix, fwd = LAYOUTS[layout]
    omega = np.array([310.0, 290.0, 330.0, 270.0])
    np.testing.assert_allclose(fwd(omega, P).as_array(), _moment_rows(layout) @ omega**2, rtol=1e-12)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_achieved_roll_never_drops_as_the_request_grows(layout):
    """Continuity of the saturation at low thrust: sweeping U2 through the point where no yaw fits."""
    mixer, _fwd = LAYOUTS[layout]
    u1 = 0.5 * P.m * P.g
    achieved = [mixer(u1, u2, 0.0, 0.0, P).achieved.U2 for u2 in np.linspace(0.0, 3.0 * u1, 301)]
    assert np.all(np.diff(achieved) >= -1e-12)


@settings(max_examples=150, deadline=None)
@given(st.sampled_from(list(LAYOUTS)), st.floats(0.05, 40.0), st.floats(-30, 30), st.floats(-30, 30),
       st.floats(-1.0, 1.0))
def test_clipped_moments_keep_direction_and_are_the_largest_that_fit(layout, u1, u2, u3, u4):
    mixer, fwd = LAYOUTS[layout]
    out = mixer(u1, u2, u3, u4, P)
    a = out.achieved
    np.testing.assert_allclose(fwd(out.omega, P).as_array(), a.as_array(), rtol=1e-7, atol=1e-9)
    k_lp = _largest_scale_lp(layout, a.U1, u2, u3)
    if out.roll_clipped or out.pitch_clipped:
        k = a.U2 / u2 if abs(u2) >= abs(u3) else a.U3 / u3
        assert a.U2 == pytest.approx(k * u2, rel=1e-9, abs=1e-12)
        assert a.U3 == pytest.approx(k * u3, rel=1e-9, abs=1e-12)
        assert k == pytest.approx(k_lp, rel=1e-6, abs=1e-9)
    else:
        assert k_lp == pytest.approx(1.0, abs=1e-9)
        assert (a.U2, a.U3) == pytest.approx((u2, u3), rel=1e-9, abs=1e-12)


@settings(max_examples=150, deadline=None)
@given(st.floats(200.0, 580.0), st.floats(200.0, 580.0), st.floats(200.0, 580.0), st.floats(200.0, 580.0))
def test_quad_x_round_trip_inside_limits(o1, o2, o3, o4):
    omega = np.array([o1, o2, o3, o4])
    c = forward_quad_x(omega, P)
    out = mix_quad_x(c.U1, c.U2, c.U3, c.U4, P)
    assert not out.any_clipped
    np.testing.assert_allclose(out.omega, omega, rtol=1e-9, atol=1e-7)


def test_quad_x_yaw_given_up_first():
    out = mix_quad_x(P.m * P.g, 0.3, -0.2, 1.0, P)
    assert out.yaw_clipped and not (out.roll_clipped or out.pitch_clipped or out.thrust_clipped)
    assert 0.0 < out.achieved.U4 < 1.0


@pytest.fixture(scope="module")
def fmu(tmp_path_factory):
    path = str(ensure_fmu())
    return path, read_model_description(path), extract(path, str(tmp_path_factory.mktemp("fmu")))


class _Plant:
    """The real FMU through fmpy, initialised with ``params``."""

    def __init__(self, fmu, params):
        path, md, folder = fmu
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.slave = instantiate_fmu(folder, md, fmi_type="CoSimulation")
        self.slave.setupExperiment(startTime=0.0)
        self.slave.enterInitializationMode()
        for name, value in params.items():
            if name == "layout":
                self.slave.setInteger([self.vr[name]], [int(value)])
            else:
                self.slave.setReal([self.vr[name]], [float(value)])
        self.slave.exitInitializationMode()

    def commands(self, omegas):
        self.slave.setReal([self.vr[f"omega_cmd_{j + 1}"] for j in range(4)], [float(w) for w in omegas])

    def get(self, *names):
        return np.array(self.slave.getReal([self.vr[n] for n in names]))

    def close(self):
        self.slave.terminate()
        self.slave.freeInstance()


@pytest.mark.parametrize("layout,fmu_layout", [("plus", 0), ("quad_x", 1)])
def test_mixer_matches_the_plant_response(fmu, layout, fmu_layout):
    """Commands through the mixer into the real FMU: accelerations give back l·U2, l·U3, U4 and U1."""
    mixer = {"plus": mix, "quad_x": mix_quad_x}[layout]
    residual = {"plus": residual_speed, "quad_x": residual_speed_quad_x}[layout]
    hover = P.hover_omega
    u = (P.m * P.g * 1.1, 0.4, -0.3, 0.02)
    out = mixer(*u, P)
    assert not out.any_clipped
    q = _Plant(fmu, {"z0": -10.0, "tau_motor": 0.0, "omega0": hover, "layout": fmu_layout,
                     "Cx": 0.0, "Cy": 0.0, "Cz": 0.0, "rotor_solidity": 0.0, "hub_height": 0.0})
    try:
        q.commands(out.omega)
        h = 1e-6
        q.slave.doStep(0.0, h)
        p, qq, r = q.get("p", "q", "r")
        acc_z = q.get("acc_z")[0]
    finally:
        q.close()
    assert p * P.Ixx / h == pytest.approx(P.l * u[1], rel=1e-4)
    assert qq * P.Iyy / h == pytest.approx(P.l * u[2], rel=1e-4)
    # ideal rotors jump to the command: yaw takes the impulse Jr·ΔΩ_r, then accelerates with U4
    d_omega_r = residual(out.omega) - residual([hover] * 4)
    assert d_omega_r != 0.0
    assert r == pytest.approx(P.Jr * d_omega_r / P.Izz + u[3] / P.Izz * h, rel=1e-4)
    assert acc_z == pytest.approx(-u[0] / P.m, rel=1e-9)
