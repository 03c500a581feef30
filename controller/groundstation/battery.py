"""A simple battery drained by rotor power, behind ``BATTERY_STATUS``.

Model (all on simulation time, since the energy is the plant's):

- shaft power of the rotors from their drag torque, P_shaft = Σ_j Q_j·Ω_j = d·Σ_j Ω_j³ [W]
  (the same ``d`` as the plant's yaw-moment coefficient, DESIGN.md's mixer);
- electrical power P = P_shaft / η + P_avionics, with η the motor-and-ESC efficiency;
- open-circuit voltage linear in the state of charge s between the empty and full cell
  voltages, V_oc = n·(v_empty + s·(v_full − v_empty)); a series resistance R gives the
  terminal voltage V = V_oc − R·I, where the current I solves P = (V_oc − R·I)·I;
- ṡ = −I / C.

At the OS4 vehicle's hover (Ω ≈ 204 rad/s) the rotors take ≈ 25 W of shaft power, ≈ 40 W
from the battery: the default 2.2 A·h 3-cell pack lasts ≈ 35 min.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quadcosim.controller.groundstation.vehicle_api import BatteryState


@dataclass(frozen=True, slots=True)
class BatteryParams:
    """Battery and power-train parameters.

    Attributes
    ----------
    cells : series cells
    capacity : charge when full [A·h]
    v_full, v_empty : open-circuit cell voltage full and empty [V]
    resistance : pack series resistance [Ω]
    efficiency : motor and ESC efficiency, shaft power over electrical power (0, 1]
    avionics_power : constant draw of everything but the motors [W]
    d : rotor drag-torque coefficient, Q = d·Ω² [N·m·s²]
    """

    cells: int = 3
    capacity: float = 2.2
    v_full: float = 4.2
    v_empty: float = 3.5
    resistance: float = 0.05
    efficiency: float = 0.65
    avionics_power: float = 2.0
    d: float = 7.5e-7

    def __post_init__(self) -> None:
        checks = (
            ("cells", self.cells >= 1, "at least 1"),
            ("capacity", self.capacity > 0, "> 0 A·h"),
            ("v_empty", 0 < self.v_empty < self.v_full, "0 < v_empty < v_full [V]"),
            ("resistance", self.resistance >= 0, ">= 0 Ω"),
            ("efficiency", 0 < self.efficiency <= 1, "in (0, 1]"),
            ("avionics_power", self.avionics_power >= 0, ">= 0 W"),
            ("d", self.d >= 0, ">= 0 N·m·s²"),
        )
        for name, ok, allowed in checks:
            if not ok:
                raise ValueError(f"BatteryParams.{name} = {getattr(self, name)!r}: must be {allowed}")


def electrical_power(rotor_speeds: np.ndarray, params: BatteryParams) -> float:
    """Power drawn from the battery [W] at rotor speeds Ω1..Ω4 [rad/s]."""
    omega = np.abs(np.asarray(rotor_speeds, dtype=float))
    shaft = params.d * float(np.sum(omega**3))
    return shaft / params.efficiency + params.avionics_power


def terminal_current(power: float, v_oc: float, resistance: float) -> float:
    """Current [A] that delivers ``power`` [W] from a source V_oc [V] behind ``resistance`` [Ω].

    The smaller root of R·I² − V_oc·I + P = 0; beyond the source's maximum power V_oc²/4R the
    current saturates at V_oc/2R.
    """
    if resistance == 0:
        return power / v_oc
    disc = v_oc * v_oc - 4.0 * resistance * power
    if disc <= 0:
        return v_oc / (2.0 * resistance)
    return (v_oc - math.sqrt(disc)) / (2.0 * resistance)


class Battery:
    """The battery of one vehicle, advanced on simulation time by :meth:`update`."""

    def __init__(self, params: BatteryParams | None = None, charge: float = 1.0) -> None:
        if not 0.0 <= charge <= 1.0:
            raise ValueError(f"Battery charge = {charge!r}: must be a state of charge in [0, 1]")
        self.params = params or BatteryParams()
        self._soc = charge
        self._consumed = 0.0
        self._energy = 0.0
        self._t: float | None = None
        self._state = self._make_state(0.0)

    def _v_oc(self) -> float:
        p = self.params
        return p.cells * (p.v_empty + self._soc * (p.v_full - p.v_empty))

    def _make_state(self, current: float) -> BatteryState:
        p = self.params
        charge_left = self._soc * p.capacity * 3600.0
        return BatteryState(
            voltage=max(self._v_oc() - p.resistance * current, 0.0),
            current=current,
            consumed=self._consumed,
            energy=self._energy,
            remaining=self._soc,
            time_remaining=charge_left / current if current > 0 else float("inf"),
            cells=p.cells,
        )

    @property
    def state(self) -> BatteryState:
        """The battery after the last update."""
        return self._state

    def update(self, t_sim: float, rotor_speeds: np.ndarray) -> BatteryState:
        """Drain the battery from the last update to ``t_sim`` [s] at rotor speeds [rad/s].

        The power is held over the interval (the link is updated every control step, a few
        milliseconds). A step back in time restarts the integration without draining.
        """
        p = self.params
        power = electrical_power(rotor_speeds, p)
        current = terminal_current(power, self._v_oc(), p.resistance) if self._soc > 0 else 0.0
        if self._t is not None and t_sim > self._t:
            dt = t_sim - self._t
            drawn = min(current * dt / 3600.0, self._soc * p.capacity)
            self._soc = max(self._soc - drawn / p.capacity, 0.0)
            self._consumed += drawn
            self._energy += (self._v_oc() - p.resistance * current) * current * dt
        self._t = t_sim
        self._state = self._make_state(current)
        return self._state
