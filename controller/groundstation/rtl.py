"""Return mode (AUTO.RTL) of a multicopter, as PX4's direct return: climb, return, descend, wait, land.

Phases (PX4 ``RtlDirect``, multicopter; local NED [m], heights above the destination [m]):

``CLIMB``
    Below the return height: straight up to it where the vehicle is.
``RETURN``
    Over the destination at the return height; the heading follows ``MPC_YAW_MODE``.
``DESCEND``
    Down to ``min(RTL_DESCEND_ALT, return height)`` over the destination. Skipped, as PX4 does
    for a multicopter, when ``RTL_LAND_DELAY`` is 0: the vehicle lands at once from the return height.
``LOITER``
    Hold there for ``RTL_LAND_DELAY`` seconds (simulation time); negative: stay until told more.
``LAND``
    Down to the destination; the mode logic detects the touch-down.

The return height (PX4 ``RTL::calculate_return_alt_from_cone_half_angle``): ``RTL_RETURN_ALT``;
with ``RTL_CONE_ANG`` > 0 and the vehicle within ``RTL_MIN_DIST`` of the destination, no higher
than the cone's ``distance / tan(angle)``; within the acceptance radius ``2 · distance``; outside
it at least twice the acceptance radius; never below the present height (it never descends to
return). The destination is home (``RTL_TYPE`` 0 without rally points: the vehicle does not fly
rally points).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from quadcosim.controller.groundstation.flight_settings import FlightSettings

#: Vertical distance to a phase's height at which it is reached [m] (PX4's NAV_MC_ALT_RAD, tightened
#: to this project's few-metre flights).
ALT_ACCEPTANCE = 0.3


class RtlPhase(Enum):
    CLIMB = "climb"
    RETURN = "return"
    DESCEND = "descend"
    LOITER = "loiter"
    LAND = "land"


def return_height(distance: float, height: float, settings: FlightSettings, acceptance: float) -> float:
    """Height above the destination [m] to return at.

    Parameters
    ----------
    distance : horizontal distance to the destination [m]
    height : the vehicle's height above the destination now [m]
    settings : RTL_RETURN_ALT, RTL_CONE_ANG, RTL_MIN_DIST
    acceptance : horizontal acceptance radius of the destination [m]
    """
    if settings.rtl_cone_ang <= 0:
        return max(height, settings.rtl_return_alt)
    ret = settings.rtl_return_alt
    if distance <= acceptance:
        ret = 2.0 * distance
    else:
        if distance <= settings.rtl_min_dist:
            half_angle = math.radians(min(max(float(settings.rtl_cone_ang), 1.0), 89.0))
            ret = min(distance / math.tan(half_angle), ret)
        ret = max(ret, 2.0 * acceptance)
    return max(ret, height)


@dataclass
class ReturnToLaunch:
    """One return to ``destination`` (NED [m], its ``z`` the ground there).

    Call :meth:`update` every control step; read :attr:`phase` and :attr:`target`. The heading
    is the mode logic's: ``MPC_YAW_MODE`` while climbing and returning, the destination's yaw
    (home's heading) from the descent on, as PX4 with weather-vaning off.
    """

    destination: np.ndarray
    settings: FlightSettings
    acceptance: float
    phase: RtlPhase = RtlPhase.CLIMB
    height: float = 0.0
    target: np.ndarray | None = None
    _since: float | None = None

    @classmethod
    def start(cls, destination: np.ndarray, position: np.ndarray, settings: FlightSettings,
              acceptance: float) -> "ReturnToLaunch":  # fmt: skip
        """Begin the return from ``position`` (NED [m])."""
        dest = np.asarray(destination, dtype=float).reshape(3).copy()
        pos = np.asarray(position, dtype=float).reshape(3)
        distance = float(np.hypot(*(pos[:2] - dest[:2])))
        now = dest[2] - pos[2]
        rtl = cls(dest, settings, acceptance)
        rtl.height = return_height(distance, now, settings, acceptance)
        if now < rtl.height - ALT_ACCEPTANCE:
            rtl.phase, rtl.target = RtlPhase.CLIMB, np.array([pos[0], pos[1], dest[2] - rtl.height])
        else:
            rtl.height = max(rtl.height, now)
            rtl._go_return()
        return rtl

    @property
    def loiter_height(self) -> float:
        """Height above the destination the descent ends at [m]."""
        return min(self.settings.rtl_descend_alt, self.height)

    @property
    def over_destination(self) -> bool:
        """From the descent on: the heading is the destination's."""
        return self.phase in (RtlPhase.DESCEND, RtlPhase.LOITER, RtlPhase.LAND)

    def _go_return(self) -> None:
        self.phase = RtlPhase.RETURN
        self.target = np.array([self.destination[0], self.destination[1], self.destination[2] - self.height])

    def _go_land(self) -> None:
        self.phase = RtlPhase.LAND
        self.target = self.destination.copy()

    def update(self, t: float, position: np.ndarray) -> RtlPhase:
        """Advance the phases at simulation time ``t`` [s] with the vehicle at ``position`` (NED [m])."""
        pos = np.asarray(position, dtype=float).reshape(3)
        if self.phase is RtlPhase.CLIMB:
            if abs(pos[2] - self.target[2]) < ALT_ACCEPTANCE:
                self._go_return()
        elif self.phase is RtlPhase.RETURN:
            if np.hypot(*(pos[:2] - self.destination[:2])) < self.acceptance:
                if self.settings.rtl_land_delay == 0.0:
                    self._go_land()  # a multicopter lands straight away when it need not wait
                else:
                    self.phase = RtlPhase.DESCEND
                    self.target = np.array([self.destination[0], self.destination[1],
                                            self.destination[2] - self.loiter_height])
        elif self.phase is RtlPhase.DESCEND:
            if abs(pos[2] - self.target[2]) < ALT_ACCEPTANCE:
                self.phase, self._since = RtlPhase.LOITER, t
        elif self.phase is RtlPhase.LOITER:
            delay = self.settings.rtl_land_delay
            if delay >= 0 and t - self._since >= delay:
                self._go_land()
        return self.phase
