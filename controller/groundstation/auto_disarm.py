"""Pre-flight auto-disarm, as PX4's ``COM_DISARM_PRFLT``: armed on the ground too long → disarm.

A vehicle armed and left on the ground (landed state ``ON_GROUND``, no take-off begun) for
``timeout`` seconds is disarmed, so that a forgotten arm does not leave spinning rotors.
The time is the vehicle's simulation time (its boot clock, as PX4 counts it in lockstep):
this is a vehicle behaviour, not a ground-station link timeout, so it runs as fast as the
simulation. ``timeout`` <= 0 turns it off. PX4's default is 10 s. As in PX4 it applies only
before the first take-off after arming: a vehicle that has flown and landed is disarmed by
``COM_DISARM_LAND`` instead (:mod:`.commanded`).
"""

from __future__ import annotations

from dataclasses import dataclass

from quadcosim.controller.groundstation.vehicle_api import LandedState

DEFAULT_TIMEOUT = 10.0


@dataclass
class AutoDisarm:
    """Idle-on-the-ground watch of one vehicle (simulation time, seconds)."""

    timeout: float = DEFAULT_TIMEOUT
    idle_since: float | None = None
    flown: bool = False

    def check(self, t: float, armed: bool, landed_state: int) -> bool:
        """True once when the vehicle has been armed and idle on the ground for ``timeout`` [s] at time ``t``.

        A vehicle that takes off, is disarmed, or whose timer is off restarts the count; one that
        has taken off since it was armed is not counted until it is disarmed.
        """
        if not armed:
            self.flown = False
        elif landed_state != LandedState.ON_GROUND:
            self.flown = True
        if self.timeout <= 0 or not armed or landed_state != LandedState.ON_GROUND or self.flown:
            self.idle_since = None
            return False
        if self.idle_since is None or t < self.idle_since:
            self.idle_since = t
            return False
        if t - self.idle_since >= self.timeout:
            self.idle_since = None
            return True
        return False
