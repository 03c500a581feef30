"""The plant's outputs as the gateway's per-step frames: which output goes in which field.

The framing and the message packers are the kernel's (:mod:`quadcosim.core.link.framing`,
:mod:`quadcosim.core.link.messages`), shared with the autopilot side; what is the gateway's
own is the mapping from the FMU's output list (SI, :data:`quadcosim.gateway.plant.OUTPUT_NAMES`)
to ``HIL_STATE_QUATERNION`` and ``ODOMETRY`` fields. (``HIL_SENSOR`` needs none: the sensor models give its 13
values in the message's order, for :func:`quadcosim.core.link.messages.encode_hil_sensor_values`.)
"""

from __future__ import annotations

from collections.abc import Sequence

from quadcosim.core.geo import FlatEarth, Home
from quadcosim.core.link.fast import Encoder, encode_hil_state_fields, encode_odometry_fields

from .plant import OUTPUT_INDEX

_I = OUTPUT_INDEX
#: The first 19 plant outputs, in the order FrameEncoder.state unpacks them.
_OUT_HEAD = ("x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r", "qw", "qx", "qy", "qz", "acc_x", "acc_y", "acc_z")
if tuple(sorted(_I, key=_I.get))[:19] != _OUT_HEAD:
    raise ImportError(f"plant outputs are not in the order FrameEncoder.state expects: {_OUT_HEAD}")


class FrameEncoder:
    """Encodes one vehicle's ``HIL_STATE_QUATERNION`` and ``ODOMETRY`` frames from the plant's outputs.

    Parameters
    ----------
    encoder : quadcosim.core.link.framing.Encoder
        The vehicle's simulator-side encoder (its ``seq`` advances per frame, so these frames
        and the vehicle's other frames interleave in sequence).
    home : Home
        Geodetic origin of NED (position → lat/lon/alt).
    """

    __slots__ = ("enc", "geo")

    def __init__(self, encoder: Encoder, home: Home) -> None:
        self.enc = encoder
        self.geo = FlatEarth(home)

    def state(self, time_usec: int, out: Sequence[float]) -> bytes:
        """``HIL_STATE_QUATERNION`` (ground truth, airspeeds 0) from the plant's output list (SI)."""
        # one unpacking instead of sixteen look-ups (the order is checked at import, see _OUT_HEAD)
        x, y, z, vn, ve, vd, _phi, _theta, _psi, p, q, r, qw, qx, qy, qz, ax, ay, az = out[:19]
        return encode_hil_state_fields(
            self.enc, self.geo, time_usec, qw, qx, qy, qz, p, q, r, x, y, z, vn, ve, vd, 0.0, 0.0, ax, ay, az
        )

    def odometry(self, time_usec: int, out: Sequence[float]) -> bytes:
        """``ODOMETRY`` (the exact state in float32) from the plant's output list (SI)."""
        x, y, z, vn, ve, vd, _phi, _theta, _psi, p, q, r, qw, qx, qy, qz = out[:16]
        return encode_odometry_fields(self.enc, time_usec, x, y, z, qw, qx, qy, qz, vn, ve, vd, p, q, r)
