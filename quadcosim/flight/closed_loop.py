"""Fly one vehicle's control cascade directly on the plant FMU, without MAVLink.

A test and training harness: each control step reads the plant's outputs, runs the cascade,
sets the rotor speed commands and steps the plant by ``dt`` (the same lockstep order as the
gateway: sensors at t, commands, then the step to t + dt). The MAVLink runner is the real
co-simulation; this is the short path for step-response tests and for ANFIS training data.

Example::

    import numpy as np
    from quadcosim.controller.laws.cascade import make_cascade
    from quadcosim.controller.laws.types import PositionReference

    log = fly(make_cascade(), lambda t: PositionReference(np.array([1.0, 0.0, -10.0])), 5.0)
    log["state"][-1, 0]  # north position after 5 s [m]
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from quadcosim.controller.laws.cascade import Cascade
from quadcosim.controller.laws.types import PositionReference, VehicleState
from quadcosim.core.vehicle import load_vehicle

#: Columns of ``state``: position NED [m], velocity NED [m/s], Euler (φ, θ, ψ) [rad], body rates [rad/s].
STATE_NAMES = ("x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r")
#: Columns of ``refs``: the references the cascade tracked [m, rad] and the desired Euler rates [rad/s].
REF_NAMES = ("x_ref", "y_ref", "z_ref", "phi_ref", "theta_ref", "psi_ref", "dphi_ref", "dtheta_ref", "dpsi_ref")
#: Columns of ``commands``: requested U1..U3 [N], U4 [N·m], then rotor speed commands [rad/s].
COMMAND_NAMES = ("U1", "U2", "U3", "U4", "omega_cmd_1", "omega_cmd_2", "omega_cmd_3", "omega_cmd_4")
#: Columns of ``clipped``: mixer saturation flags.
CLIP_NAMES = ("thrust", "roll", "pitch", "yaw")

#: Initial condition when none is given: hovering at 10 m altitude (z = −10 m NED), at rest.
DEFAULT_ALTITUDE = 10.0


def vehicle_parameters(vehicle: str | Mapping[str, float]) -> dict[str, float]:
    """Plant parameters [SI, FMU names] of a vehicle: a mapping as given, or a vehicle definition.

    A name or path is read by :func:`quadcosim.core.vehicle.load_vehicle` (``"os4"``,
    ``"os4_icra2005"`` or a ``.toml`` file); an unknown one raises
    :class:`quadcosim.core.vehicle.VehicleError` (a ValueError) listing the known names.
    """
    if isinstance(vehicle, Mapping):
        return {str(k): float(v) for k, v in vehicle.items()}
    if not isinstance(vehicle, str):
        raise TypeError(f"vehicle must be a name or a mapping of plant parameters, got {type(vehicle).__name__}")
    return load_vehicle(vehicle)


def _initial_parameters(initial: Mapping[str, float] | None, hover_omega: float) -> dict[str, float]:
    init = {"z0": -DEFAULT_ALTITUDE, "omega0": hover_omega}
    if initial is not None:
        allowed = {"x0", "y0", "z0", "phi0", "theta0", "psi0", "vx0", "vy0", "vz0", "p0", "q0", "r0", "omega0"}
        for key, value in initial.items():
            if key not in allowed:
                raise ValueError(f"initial: unknown key {key!r}; use the FMU's initial-state names {sorted(allowed)}")
            if not math.isfinite(float(value)):
                raise ValueError(f"initial: {key} must be finite, got {value!r}")
            init[key] = float(value)
    return init


def fly(
    cascade: Cascade,
    reference_fn: Callable[[float], PositionReference],
    duration: float,
    dt: float = 0.004,
    vehicle: str | Mapping[str, float] = "os4",
    initial: Mapping[str, float] | None = None,
    record: bool = True,
    fmu_path: str | Path | None = None,
    plant: Any = None,
) -> dict[str, np.ndarray]:
    """Close the loop of ``cascade`` on the plant for ``duration`` seconds.

    Parameters
    ----------
    cascade : Cascade
        The controller (its nominal parameters may differ from the plant's).
    reference_fn : callable
        t [s] → PositionReference (NED).
    duration, dt : float
        Flight time and control/communication step [s].
    vehicle : str or mapping
        Plant parameters: a vehicle definition name or a mapping of FMU parameters (SI);
        see :func:`vehicle_parameters`.
    initial : mapping, optional
        Initial state by FMU parameter name (``x0`` … ``r0``, ``omega0``), SI; unspecified
        entries default to hover at 10 m altitude with rotors at the cascade's hover speed.
    record : bool
        Keep every sample (otherwise only the last one is returned).
    fmu_path : path, optional
        The FMU (default: ``quadcosim.fmu.build.ensure_fmu()``).
    plant : object, optional
        An already-open plant with the :class:`quadcosim.gateway.plant.Plant` interface
        (``set_rotor_commands``, ``step``, ``outputs_view``); ``vehicle``, ``initial`` and
        ``fmu_path`` are then ignored and the caller closes it.

    Returns
    -------
    dict of ndarray
        ``t`` (n,) [s]; ``state`` (n, 12) in :data:`STATE_NAMES`; ``outputs`` (n, k) every
        plant output in ``output_names``; ``refs`` (n, 9) in :data:`REF_NAMES`; ``commands``
        (n, 8) in :data:`COMMAND_NAMES`; ``clipped`` (n, 4) booleans in :data:`CLIP_NAMES`.
        Row i holds the state at t_i and the commands computed from it.
    """
    from quadcosim.gateway.plant import OUTPUT_INDEX, OUTPUT_NAMES, Plant

    if not (math.isfinite(duration) and duration > 0.0):
        raise ValueError(f"duration must be finite and > 0 [s], got {duration!r}")
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt must be finite and > 0 [s], got {dt!r}")
    n = int(round(duration / dt))
    if n < 1:
        raise ValueError(f"duration {duration} s is shorter than one step dt = {dt} s")

    own_plant = plant is None
    if own_plant:
        params = vehicle_parameters(vehicle)
        params.update(_initial_parameters(initial, cascade.params.hover_omega))
        if fmu_path is None:
            from quadcosim.fmu.build import ensure_fmu

            fmu_path = ensure_fmu()
        plant = Plant(fmu_path, params)
    idx = [OUTPUT_INDEX[name] for name in STATE_NAMES]
    rows = n if record else 1
    t_log = np.empty(rows)
    out_log = np.empty((rows, len(OUTPUT_NAMES)))
    ref_log = np.empty((rows, len(REF_NAMES)))
    cmd_log = np.empty((rows, len(COMMAND_NAMES)))
    clip_log = np.zeros((rows, len(CLIP_NAMES)), dtype=bool)
    cascade.reset()
    t0 = float(getattr(plant, "time", 0.0))
    try:
        for k in range(n):
            t = t0 + k * dt
            y = plant.outputs_view()
            s = y[idx]
            state = VehicleState(t, s[0:3], s[3:6], s[6:9], s[9:12])
            ref = reference_fn(t - t0)
            out = cascade.step(state, ref, dt)
            plant.set_rotor_commands(out.omega)
            row = k if record else 0
            t_log[row] = t - t0
            out_log[row] = y
            ar = out.attitude_ref
            ref_log[row, 0:3] = ref.position
            ref_log[row, 3:6] = ar.euler
            ref_log[row, 6:9] = ar.euler_rates
            c = out.commands
            cmd_log[row, 0:4] = (c.U1, c.U2, c.U3, c.U4)
            cmd_log[row, 4:8] = out.omega
            mo = out.mixer
            clip_log[row] = (mo.thrust_clipped, mo.roll_clipped, mo.pitch_clipped, mo.yaw_clipped)
            plant.step(dt)
    finally:
        if own_plant:
            plant.close()
    return {
        "t": t_log,
        "state": out_log[:, idx],
        "outputs": out_log,
        "output_names": np.array(OUTPUT_NAMES),
        "refs": ref_log,
        "commands": cmd_log,
        "clipped": clip_log,
    }
