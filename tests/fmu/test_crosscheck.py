"""The FMU against an independent scipy integration of the same equations."""

from __future__ import annotations

import numpy as np
import pytest
from fmu_support import HOVER
from reference_model import Reference
from scipy.integrate import solve_ivp

from quadcosim.fmu.variables import PARAMETERS


def _smooth_commands(n_steps: int, h: float, rng: np.random.Generator) -> np.ndarray:
    """Rotor commands within +-5 % of hover: sums of random sinusoids, one row per step."""
    t = np.arange(n_steps) * h
    out = np.empty((n_steps, 4))
    for j in range(4):
        amp = rng.uniform(0.2, 1.0, 3)
        amp *= 0.05 / amp.sum()
        freq = rng.uniform(0.5, 2.0, 3)
        phase = rng.uniform(0, 2 * np.pi, 3)
        out[:, j] = HOVER * (1 + (amp[:, None] * np.sin(2 * np.pi * freq[:, None] * t + phase[:, None])).sum(0))
    return out


@pytest.mark.parametrize("layout", [0, 1])
def test_fmu_matches_scipy_within_1e_6_m_over_10_s(make_instance, layout):
    rng = np.random.default_rng(20240 + layout)
    params = {name: v.start for name, v in PARAMETERS.items()}
    params.update({"z0": -50.0, "omega0": HOVER, "vx0": 0.5, "vy0": -0.3, "p0": 0.05, "r0": 0.1,
                   "layout": layout, "dt_internal": 5e-4})
    wind = np.array([1.0, -0.5, 0.2])
    h, duration = 0.05, 10.0
    n = int(round(duration / h))
    cmds = _smooth_commands(n, h, rng)

    q = make_instance(params)
    q.set({"wind_x": wind[0], "wind_y": wind[1], "wind_z": wind[2]})
    fmu_pos = []
    for k in range(n):
        q.commands(cmds[k])
        q.step(h)
        fmu_pos.append(q.get("x", "y", "z"))
    fmu_pos = np.array(fmu_pos)

    ref = Reference(params)
    y = ref.initial()
    zero = np.zeros(3)
    ref_pos = []
    for k in range(n):
        sol = solve_ivp(lambda _t, yy, c=cmds[k]: ref.rhs(yy, c, wind, zero, zero), (0.0, h), y,
                        method="DOP853", rtol=1e-12, atol=1e-12)
        y = sol.y[:, -1]
        ref_pos.append(y[0:3])
    ref_pos = np.array(ref_pos)

    err = np.max(np.abs(fmu_pos - ref_pos))
    print(f"layout {layout}: max |FMU - scipy| = {err:.2e} m, travelled {np.ptp(ref_pos, axis=0)}")
    assert err < 1e-6
    assert np.ptp(ref_pos, axis=0).max() > 0.5  # the vehicle moved: the check is not trivial
