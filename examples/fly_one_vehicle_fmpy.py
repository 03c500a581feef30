"""Fly one vehicle with fmpy alone: the plant FMU, a table of rotor speeds, no controller.

The plant is a standard FMI 2.0 co-simulation FMU, so any FMI tool flies it. Here fmpy's
``simulate_fmu`` does: the vehicle starts in hover at ``altitude`` (the FMU's ``z0`` and
``omega0`` parameters), holds the hover rotor speed, then at ``climb_at`` all four rotors step to
``climb_ratio`` × hover and it climbs. The hover speed comes from the FMU's own parameters
(4·b·Ω² = m·g), nothing of the project but the FMU's build is used.

Run ``python examples/fly_one_vehicle_fmpy.py``.
"""

from __future__ import annotations

import math

import numpy as np
from fmpy import read_model_description, simulate_fmu

from quadcosim.fmu.build import ensure_fmu

#: FMU outputs returned (DESIGN.md names): NED position [m], velocity [m/s], ZYX Euler angles
#: [rad], body rates [rad/s], rotor speeds [rad/s]
OUTPUTS = ("x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r",
           "omega_1", "omega_2", "omega_3", "omega_4")  # fmt: skip


def hover_speed(parameters: dict[str, float]) -> float:
    """Rotor speed [rad/s] at which the four rotors carry the vehicle: 4·b·Ω² = m·g."""
    return math.sqrt(parameters["m"] * parameters["g"] / (4.0 * parameters["b"]))


def run(duration: float = 4.0, climb_at: float = 2.0, climb_ratio: float = 1.02, altitude: float = 10.0,
        step_size: float = 0.004) -> dict[str, float]:  # fmt: skip
    """Fly the table and return the final state.

    Parameters
    ----------
    duration : float
        Simulated time [s].
    climb_at : float
        Time of the step from hover to climb [s] (≥ duration: hover only).
    climb_ratio : float
        Rotor speed of the climb as a multiple of the hover speed [-].
    altitude : float
        Start altitude above the ground [m] (z0 = −altitude, NED).
    step_size : float
        Communication step [s].

    Returns
    -------
    dict
        ``t`` [s], the :data:`OUTPUTS` at the end, and ``hover_omega`` [rad/s].
    """
    fmu = str(ensure_fmu())
    md = read_model_description(fmu)
    defaults = {v.name: float(v.start) for v in md.modelVariables if v.causality == "parameter" and v.start is not None}
    hover = hover_speed(defaults)
    climb = climb_ratio * hover
    # the input table, one column per FMU input (force, torque and wind at zero); a step is two
    # rows at the same time
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    table = np.zeros(4, dtype=[("time", float)] + [(name, float) for name in inputs])
    table["time"] = [0.0, climb_at, climb_at, max(duration, climb_at)]
    for j in range(1, 5):
        table[f"omega_cmd_{j}"] = [hover, hover, climb, climb]
    result = simulate_fmu(fmu, start_time=0.0, stop_time=duration, step_size=step_size, output_interval=step_size,
                          start_values={"z0": -altitude, "omega0": hover}, input=table, output=list(OUTPUTS))  # fmt: skip
    final = result[-1]
    state = {"t": float(final["time"])}
    state.update({name: float(final[name]) for name in OUTPUTS})
    state["hover_omega"] = hover
    return state


if __name__ == "__main__":
    for name, value in run().items():
        print(f"{name:>12} {value: .6g}")
