"""A golden trajectory of the default plant guards every later change of the physics.

Regenerate deliberately (and say why in the commit) with
``QUADCOSIM_REGEN_GOLDEN=1 pytest tests/fmu/test_golden.py``.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
from fmu_support import HOVER

GOLDEN = Path(__file__).parent / "data" / "golden.csv"
COLUMNS = ("x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r",
           "acc_x", "acc_y", "acc_z", "omega_1", "omega_2", "omega_3", "omega_4")


def _fly(make_instance) -> np.ndarray:
    """Take off from the ground under wind and a side force, manoeuvre, record every 0.1 s."""
    q = make_instance()  # every default: OS4, on the ground, rotor lag, all aerodynamics on
    q.set({"wind_x": 2.0, "wind_y": -1.0, "f_ext_y": 0.05})
    h, rows = 0.004, []
    for k in range(1000):
        t = k * h
        base = 1.08 * HOVER if t < 1.5 else 0.95 * HOVER
        q.commands([base * (1 + 0.003 * math.sin(4 * t + 1.3 * j)) for j in range(4)])
        q.step(h)
        if (k + 1) % 25 == 0:
            rows.append([q.time, *q.get(*COLUMNS), float(q.on_ground())])
    return np.array(rows)


def test_golden_trajectory(make_instance):
    got = _fly(make_instance)
    header = ",".join(("t", *COLUMNS, "on_ground"))
    if os.environ.get("QUADCOSIM_REGEN_GOLDEN"):
        GOLDEN.parent.mkdir(exist_ok=True)
        np.savetxt(GOLDEN, got, delimiter=",", header=header, comments="", fmt="%.17g")
    want = np.loadtxt(GOLDEN, delimiter=",", skiprows=1)
    assert open(GOLDEN).readline().strip() == header
    assert want.shape == got.shape
    # it took off, climbed, came down and landed without bouncing
    assert got[0, -1] == 0.0 and got[:, 3].min() < -0.5 and got[-1, -1] == 1.0
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)
