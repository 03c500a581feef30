"""State estimator on ``HIL_SENSOR`` / ``HIL_GPS``: the 13-float state without ground truth.

Two filters, each small and run on plain floats (it runs every 4 ms for every vehicle):

* **Attitude** — a quaternion complementary filter after Mahony, Hamel & Pflimlin (2008):
  the gyro (minus an estimated bias) is integrated exactly (quaternion exponential), and a
  correction rate turns the estimate toward the gravity direction seen by the accelerometer
  and toward the magnetic north seen by the magnetometer. A quadrotor's accelerometer reads
  the *specific force* ``f = Rᵀ·(a − g·e_down)``, which is gravity alone only when ``a = 0``:
  its thrust is along body z whatever the tilt, so an uncorrected filter would pull the tilt
  to level whenever the vehicle accelerates. The expected reading uses the NED acceleration
  ``a`` estimated by the translational filter — the IMU's own ``R̂·f + g·e_down`` plus the
  low-passed part of it that the GPS velocity corrections say it misses — so the tilt stays
  right during manoeuvres and is corrected by GPS velocity when it is wrong (without GPS the
  reference falls back to gravity alone). The magnetometer corrects heading only
  (its error is projected on the vertical), so magnetic disturbances cannot tilt the estimate.
* **Translation** — a linear Kalman filter per NED axis on (position, velocity): predicted at
  every IMU sample with the NED acceleration ``R·f + g·e_down``, corrected by GPS position and
  velocity (10 Hz) and, for z, by the barometric altitude (50 Hz) minus a slowly learnt
  barometer offset against GPS altitude.

Body rates are the gyro minus the estimated bias.

Frames and units: world NED [m, m/s, m/s²], body FRD, quaternion body→NED (w, x, y, z), ZYX
Euler angles (φ, θ, ψ) [rad], body rates (p, q, r) [rad/s], time [s] (µs on the wire).

Assumptions and limits: flat earth about ``home``, a known local magnetic field (no
declination or hard/soft-iron estimation), white sensor noise with the standard deviations of
:class:`EstimatorConfig`, GPS and IMU samples time-aligned (the simulator stamps them with the
step they describe). Compared with PX4's EKF2 it has no delayed-measurement fusion (no output
predictor: a late GPS fix is fused as if it were current), no cross-covariance between
attitude and translation (two loosely coupled filters instead of one 24-state EKF), no
accelerometer-bias, wind or magnetometer-bias states, no innovation-consistency gating of
outliers, and no terrain/range-finder or optical-flow aiding.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np

from quadcosim.core.link import messages
from quadcosim.core.geo import DEFAULT_HOME, MAG_FIELD_NED, Home, geodetic_to_ned

#: Local geomagnetic field near the default home, NED [T]: the world's (the gateway's
#: magnetometer reads the same), see quadcosim.core.geo.MAG_FIELD_NED.
DEFAULT_MAG_FIELD_NED: tuple[float, float, float] = MAG_FIELD_NED

_IMU_FIELDS = messages.FIELDS_ACCEL | messages.FIELDS_GYRO
_BARO_ALT_FIELD = 0x800  # HIL_SENSOR.fields_updated bit of pressure_alt

Quat = tuple[float, float, float, float]
Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class EstimatorConfig:
    """Gains and noise figures of :class:`StateEstimator` (SI units).

    The defaults fit the gateway's default sensor noise (``gateway.sensors.SensorConfig``).

    Attributes
    ----------
    gravity : float
        g [m/s²], +z NED (the plant's 9.81).
    kp_accel : float
        Gain [rad/s] of the tilt correction per unit of (normalised) vector error: the tilt
        error decays with a time constant of about 1/kp_accel. Low, because the gyro is good
        over seconds and the accelerometer's reference is only as good as the acceleration
        estimate during manoeuvres.
    kp_mag : float
        Gain [rad/s] of the heading correction (same meaning, heading only).
    ki_bias : float
        Gain [rad/s² per unit error] of the gyro-bias integrator (0 = no bias estimate).
    gyro_bias_limit : float
        Bound [rad/s] on each component of the bias estimate (anti-windup).
    min_specific_force : float
        Below this specific force [m/s²] (free fall, motors off in the air) the accelerometer
        tells nothing of the tilt and its correction is skipped.
    accel_reference : bool
        Correct the accelerometer's expected reading with the estimated NED acceleration
        (off: assume the accelerometer sees gravity alone, as a plain Mahony filter does).
    accel_reference_tau : float
        Time constant [s] of the low-pass on the NED acceleration estimate (it is a
        difference of GPS-rate velocities, so noisy: a longer time smooths, a shorter lags less).
    accel_process_std : float
        Process noise of the translational filter [m/s²], white acceleration error: the
        accelerometer noise plus what a tilt error of ~1° does to ``R·f``.
    gps_h_std, gps_v_std : float
        GPS horizontal / vertical position noise [m].
    gps_vel_std : float
        GPS velocity noise [m/s].
    baro_std : float
        Barometric altitude noise [m] (1 Pa ≈ 0.085 m near sea level).
    baro_offset_tau : float
        Time constant [s] over which the barometer's offset against GPS altitude is learnt
        (0 = trust the barometer's absolute altitude).
    gps_timeout : float
        Without a GPS fix for this long [s] the accelerometer's reference falls back to
        gravity alone (the acceleration correction needs GPS).
    start_samples : int
        Accelerometer samples averaged (with the magnetometer samples of the same time) for the
        starting attitude before the first GPS fix can start the estimator; the vehicle must
        be at rest meanwhile (25 samples = 0.1 s at 250 Hz, noise down fivefold).
    max_dt : float
        A gap [s] between IMU samples longer than this is counted in ``counters["gaps"]``
        (it is still integrated: there is no better value to use).
    """

    gravity: float = 9.81
    kp_accel: float = 0.5
    kp_mag: float = 0.5
    ki_bias: float = 0.02
    gyro_bias_limit: float = 0.1
    min_specific_force: float = 2.0
    accel_reference: bool = True
    accel_reference_tau: float = 0.2
    accel_process_std: float = 0.5
    gps_h_std: float = 0.3
    gps_v_std: float = 0.5
    gps_vel_std: float = 0.05
    baro_std: float = 0.1
    baro_offset_tau: float = 20.0
    gps_timeout: float = 0.5
    start_samples: int = 25
    max_dt: float = 0.1

    def __post_init__(self) -> None:
        positive = {"gravity", "gps_h_std", "gps_v_std", "gps_vel_std", "baro_std", "accel_process_std", "max_dt", "gps_timeout"}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "start_samples":
                if not (isinstance(value, int) and value >= 1):
                    raise ValueError(f"EstimatorConfig.start_samples must be an integer ≥ 1, got {value!r}")
                continue
            if f.name == "accel_reference":
                if not isinstance(value, bool):
                    raise ValueError(f"EstimatorConfig.accel_reference must be a bool, got {value!r}")
                continue
            if not (isinstance(value, (int, float)) and math.isfinite(value)):
                raise ValueError(f"EstimatorConfig.{f.name} must be a finite number, got {value!r}")
            if f.name in positive and value <= 0.0:
                raise ValueError(f"EstimatorConfig.{f.name} must be > 0, got {value!r}")
            if value < 0.0:
                raise ValueError(f"EstimatorConfig.{f.name} must be ≥ 0, got {value!r}")


# -- quaternion helpers (plain floats; q body→NED, scalar first) -----------------------------------


def rotate(q: Quat, v: Vec3) -> Vec3:
    """R(q)·v: a body FRD vector in NED."""
    w, x, y, z = q
    a, b, c = v
    return (
        (1 - 2 * (y * y + z * z)) * a + 2 * (x * y - w * z) * b + 2 * (x * z + w * y) * c,
        2 * (x * y + w * z) * a + (1 - 2 * (x * x + z * z)) * b + 2 * (y * z - w * x) * c,
        2 * (x * z - w * y) * a + 2 * (y * z + w * x) * b + (1 - 2 * (x * x + y * y)) * c,
    )


def rotate_inverse(q: Quat, v: Vec3) -> Vec3:
    """R(q)ᵀ·v: a NED vector in body FRD."""
    w, x, y, z = q
    return rotate((w, -x, -y, -z), v)


def integrate(q: Quat, w: Vec3, dt: float) -> Quat:
    """q ⊗ exp(½·ω·dt), normalised: exact for a body rate ω [rad/s] constant over dt [s]."""
    wx, wy, wz = w
    rate = math.sqrt(wx * wx + wy * wy + wz * wz)
    half = 0.5 * rate * dt
    if half < 1e-12:
        c, s = 1.0, 0.5 * dt
    else:
        c, s = math.cos(half), math.sin(half) / rate
    bw, bx, by, bz = c, wx * s, wy * s, wz * s
    qw, qx, qy, qz = q
    nw = qw * bw - qx * bx - qy * by - qz * bz
    nx = qw * bx + qx * bw + qy * bz - qz * by
    ny = qw * by - qx * bz + qy * bw + qz * bx
    nz = qw * bz + qx * by - qy * bx + qz * bw
    n = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    return (nw * n, nx * n, ny * n, nz * n)


def _cross(a: Vec3, b: Vec3) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _norm(a: Vec3) -> float:
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


def attitude_from_vectors(accel: Vec3, mag: Vec3, mag_field_ned: Vec3) -> tuple[float, float, float]:
    """(φ, θ, ψ) [rad] of a vehicle at rest from its accelerometer and magnetometer.

    At rest ``f = Rᵀ·(−g·e_down) = g·(sθ, −sφ·cθ, −cφ·cθ)``, so φ = atan2(−f_y, −f_z) and
    θ = atan2(f_x, √(f_y² + f_z²)). The magnetometer, levelled by that tilt, reads the
    horizontal field turned by −ψ: ψ = atan2(B_e, B_n) − atan2(m_l,y, m_l,x).

    Parameters
    ----------
    accel : (3,)
        Specific force, body FRD [m/s²].
    mag : (3,)
        Magnetic field, body FRD [T] (any unit: only directions matter).
    mag_field_ned : (3,)
        The local field, NED (same unit as ``mag``).
    """
    fx, fy, fz = accel
    phi = math.atan2(-fy, -fz)
    theta = math.atan2(fx, math.hypot(fy, fz))
    # level the body reading: m_level = Ry(θ)·Rx(φ)·m_body
    cp, sp, ct, st = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
    mx, my, mz = mag
    my_r = cp * my - sp * mz
    mz_r = sp * my + cp * mz
    mlx = ct * mx + st * mz_r
    mly = my_r
    psi = math.atan2(mag_field_ned[1], mag_field_ned[0]) - math.atan2(mly, mlx)
    return phi, theta, math.atan2(math.sin(psi), math.cos(psi))


# -- the translational filter of one axis --------------------------------------------------------------


class AxisFilter:
    """Kalman filter of one NED axis on (position [m], velocity [m/s]), input acceleration [m/s²].

    Closed-form 2×2 algebra on floats. Process model: constant acceleration input over a step,
    white acceleration error of spectral density ``q`` = σ_a² (discretised as the standard
    piecewise-constant white-acceleration model). Measurements are scalar and fused one after
    the other (equal to a joint update for independent noises).
    """

    __slots__ = ("p", "v", "P11", "P12", "P22", "dv")

    def __init__(self, p: float, v: float, p_std: float, v_std: float) -> None:
        self.p, self.v = p, v
        self.P11, self.P12, self.P22 = p_std * p_std, 0.0, v_std * v_std
        #: velocity change [m/s] the measurements made since it was last zeroed (what the
        #: predictions missed)
        self.dv = 0.0

    def predict(self, a: float, dt: float, accel_var: float) -> None:
        """Advance by dt [s] under acceleration a [m/s²], acceleration error variance accel_var [m²/s⁴]."""
        self.p += (self.v + 0.5 * a * dt) * dt
        self.v += a * dt
        dt2 = dt * dt
        P11, P12, P22 = self.P11, self.P12, self.P22
        self.P11 = P11 + 2.0 * dt * P12 + dt2 * P22 + accel_var * dt2 * dt2 * 0.25
        self.P12 = P12 + dt * P22 + accel_var * dt2 * dt * 0.5
        self.P22 = P22 + accel_var * dt2

    def update_position(self, z: float, var: float) -> None:
        """Fuse a position measurement z [m] of variance var [m²]."""
        s = self.P11 + var
        k1, k2 = self.P11 / s, self.P12 / s
        e = z - self.p
        self.p += k1 * e
        self.v += k2 * e
        self.dv += k2 * e
        P11, P12 = self.P11, self.P12
        self.P11 = (1.0 - k1) * P11
        self.P12 = (1.0 - k1) * P12
        self.P22 -= k2 * P12

    def update_velocity(self, z: float, var: float) -> None:
        """Fuse a velocity measurement z [m/s] of variance var [m²/s²]."""
        s = self.P22 + var
        k1, k2 = self.P12 / s, self.P22 / s
        e = z - self.v
        self.p += k1 * e
        self.v += k2 * e
        self.dv += k2 * e
        P12, P22 = self.P12, self.P22
        self.P11 -= k1 * P12
        self.P12 = (1.0 - k2) * P12
        self.P22 = (1.0 - k2) * P22


# -- the estimator ------------------------------------------------------------------------------------


def _vec3(sample: object, name: str) -> Vec3:
    """The attribute ``name`` of a sample as three floats; ValueError naming it if not three numbers."""
    value = getattr(sample, name)
    try:
        a, b, c = (float(v) for v in value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{type(sample).__name__}.{name} must be three numbers, got {value!r}") from exc
    return a, b, c


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


class StateEstimator:
    """Attitude (complementary filter) and translation (Kalman filter per axis) from HIL sensors.

    Feed every ``HIL_SENSOR`` to :meth:`update_sensor` and every ``HIL_GPS`` to
    :meth:`update_gps`, in time order (a GPS fix after the sensor frame of the same step);
    read :meth:`values`. The estimator starts itself at the first GPS fix after
    ``config.start_samples`` accelerometer readings and one magnetometer reading (their mean
    gives the attitude: the vehicle must not accelerate meanwhile; the barometer gives the
    height), or at once from a known state with :meth:`reset`.

    Parameters
    ----------
    home : Home
        Geodetic origin of NED (the run's home).
    config : EstimatorConfig
        Gains and noise figures.
    mag_field_ned : (3,)
        The local geomagnetic field, NED [T] (its direction is what matters).

    Attributes
    ----------
    counters : dict of str to int
        ``imu``, ``mag``, ``baro``, ``gps`` fused samples; ``nonfinite_imu``, ``nonfinite_mag``,
        ``nonfinite_baro``, ``nonfinite_gps`` readings skipped for a NaN/inf; ``no_fix`` GPS
        samples without a 3D fix; ``stale`` samples not newer than the last of their kind;
        ``gaps`` IMU intervals longer than ``config.max_dt``; ``accel_skipped`` IMU samples whose
        specific force was too small to carry the tilt.
    gyro_bias : tuple of 3 float
        Estimated gyro bias, body FRD [rad/s].
    """

    def __init__(
        self,
        home: Home = DEFAULT_HOME,
        config: EstimatorConfig | None = None,
        mag_field_ned: Sequence[float] = DEFAULT_MAG_FIELD_NED,
    ) -> None:
        if not isinstance(home, Home):
            raise ValueError(f"home must be a quadcosim.core.geo.Home, got {home!r}")
        self.home = home
        self.config = EstimatorConfig() if config is None else config
        if not isinstance(self.config, EstimatorConfig):
            raise ValueError(f"config must be an EstimatorConfig, got {config!r}")
        try:
            bn, be, bd = (float(v) for v in mag_field_ned)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"mag_field_ned must be three numbers [T] NED, got {mag_field_ned!r}") from exc
        if not _finite(bn, be, bd) or math.hypot(bn, be) <= 0.0:
            raise ValueError(f"mag_field_ned must be finite with a horizontal component, got {mag_field_ned!r}")
        self.mag_field_ned: Vec3 = (bn, be, bd)
        self._mag_h_norm = math.hypot(bn, be)
        self.counters: dict[str, int] = dict(
            imu=0, mag=0, baro=0, gps=0, nonfinite_imu=0, nonfinite_mag=0, nonfinite_baro=0, nonfinite_gps=0,
            no_fix=0, stale=0, gaps=0, accel_skipped=0,
        )  # fmt: skip
        self.initialised = False
        self.q: Quat = (1.0, 0.0, 0.0, 0.0)
        self.gyro_bias: Vec3 = (0.0, 0.0, 0.0)
        self.axes: tuple[AxisFilter, AxisFilter, AxisFilter] | None = None
        self.t = 0.0
        self._rates: Vec3 = (0.0, 0.0, 0.0)
        self._accel_correction: Vec3 = (0.0, 0.0, 0.0)  # low-passed a − (R̂·f + g·e_down), NED [m/s²]
        self._prev_gyro: Vec3 | None = None  # the previous IMU sample's gyro and NED acceleration
        self._prev_accel_ned: Vec3 | None = None
        self._imu_usec = -1
        self._mag_usec = -1
        self._baro_usec = -1
        self._gps_usec = -1
        self._last_mag: Vec3 | None = None
        # sums and counts of the accelerometer and magnetometer readings before the start
        self._accel_sum, self._mag_sum, self._accel_n, self._mag_n = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], 0, 0
        self._baro_z: float | None = None  # latest raw barometric z = home.alt − pressure_alt [m]
        self.baro_offset = 0.0  # learnt z_baro − z_true [m]

    # -- starting --------------------------------------------------------------------------------

    def reset(self, values: Sequence[float], position_std: float = 0.01, velocity_std: float = 0.01) -> None:
        """Start from a known state of 13 floats ``(t, x, y, z, vx, vy, vz, φ, θ, ψ, p, q, r)``.

        ``position_std`` [m] and ``velocity_std`` [m/s] are its uncertainty. The gyro bias
        estimate restarts at zero.

        Raises
        ------
        ValueError
            If ``values`` is not 13 finite numbers.
        """
        try:
            s = [float(v) for v in values]
        except (TypeError, ValueError) as exc:
            raise ValueError(f"values must be 13 numbers (t, x, y, z, vx, vy, vz, φ, θ, ψ, p, q, r), got {values!r}") from exc
        if len(s) != 13 or not _finite(*s):
            raise ValueError(f"values must be 13 finite numbers (t, x, y, z, vx, vy, vz, φ, θ, ψ, p, q, r), got {values!r}")
        w, x, y, z = messages.euler_to_quaternion(s[7], s[8], s[9]).tolist()
        self._start(s[0], (s[1], s[2], s[3]), (s[4], s[5], s[6]), (w, x, y, z), (position_std,) * 3, velocity_std)
        self._rates = (s[10], s[11], s[12])

    def _start(self, t: float, pos: Vec3, vel: Vec3, q: Quat, p_std: Vec3, v_std: float) -> None:
        self.t = t
        self.q = q
        self.gyro_bias = (0.0, 0.0, 0.0)
        self.axes = tuple(AxisFilter(pos[k], vel[k], p_std[k], v_std) for k in range(3))  # type: ignore[assignment]
        self._accel_correction = (0.0, 0.0, 0.0)
        self._prev_gyro = None
        self._prev_accel_ned = None
        usec = int(round(t * 1e6))
        self._imu_usec = self._mag_usec = usec
        self._gps_usec = -1
        self.initialised = True

    def _start_from_fix(self, t: float, pos: Vec3, vel: Vec3) -> None:
        accel = tuple(v / self._accel_n for v in self._accel_sum)
        mag = tuple(v / self._mag_n for v in self._mag_sum)
        phi, theta, psi = attitude_from_vectors(accel, mag, self.mag_field_ned)
        w, x, y, z = messages.euler_to_quaternion(phi, theta, psi).tolist()
        cfg = self.config
        if self._baro_z is not None:  # the barometer knows the height better than one GPS fix
            pos = (pos[0], pos[1], self._baro_z)
            z_std = cfg.baro_std
        else:
            z_std = cfg.gps_v_std
        self._start(t, pos, vel, (w, x, y, z), (cfg.gps_h_std, cfg.gps_h_std, z_std), cfg.gps_vel_std)

    # -- sensors -----------------------------------------------------------------------------------

    def update_sensor(self, sample: messages.SensorSample) -> None:
        """Fuse one ``HIL_SENSOR`` sample: IMU step (when its accel/gyro bits are set), magnetometer
        (when new) and barometer (when new). Non-finite readings are skipped and counted.

        Raises
        ------
        ValueError
            If a field has the wrong shape or type (the field is named).
        """
        usec = int(sample.time_usec)
        fields_updated = int(sample.fields_updated)
        accel, gyro, mag = _vec3(sample, "accel"), _vec3(sample, "gyro"), _vec3(sample, "mag")
        pressure_alt = float(sample.pressure_alt)
        c = self.counters
        mag_new = bool(fields_updated & messages.FIELDS_MAG) and usec > self._mag_usec
        if fields_updated & messages.FIELDS_MAG:
            if not _finite(*mag):
                c["nonfinite_mag"] += 1
                mag_new = False
            elif mag_new:
                self._last_mag = mag
                if not self.initialised:
                    self._mag_n += 1
                    for k in range(3):
                        self._mag_sum[k] += mag[k]
        if fields_updated & _IMU_FIELDS:
            if not _finite(*accel, *gyro):
                c["nonfinite_imu"] += 1
            elif usec <= self._imu_usec:
                c["stale"] += 1
            else:
                if not self.initialised:
                    self._accel_n += 1
                    for k in range(3):
                        self._accel_sum[k] += accel[k]
                if self.initialised:
                    self._imu_step(usec, accel, gyro, mag_new)
                self._imu_usec = usec
        if mag_new:
            self._mag_usec = usec
            c["mag"] += self.initialised
        if fields_updated & _BARO_ALT_FIELD:
            if not math.isfinite(pressure_alt):
                c["nonfinite_baro"] += 1
            elif usec > self._baro_usec:
                self._baro_usec = usec
                self._baro_z = self.home.alt - pressure_alt
                if self.initialised:
                    self.axes[2].update_position(self._baro_z - self.baro_offset, self.config.baro_std**2)
                    c["baro"] += 1

    def _imu_step(self, usec: int, accel: Vec3, gyro: Vec3, mag_new: bool) -> None:
        """Attitude prediction and correction, then the translational prediction, over the
        interval since the last IMU sample.

        Readings are instantaneous values at their time stamp, so the gyro and the NED
        acceleration are integrated with the trapezoidal rule (mean of the previous and this
        sample), second-order accurate where the newest sample alone lags by half a step.
        The gyro is integrated first and the corrections are computed on the propagated
        attitude, so that they compare readings and estimate at the same instant (computing
        them on the previous attitude would leave a heading lag of r·dt at a steady yaw rate).
        """
        cfg = self.config
        dt = (usec - self._imu_usec) * 1e-6
        if dt > cfg.max_dt:
            self.counters["gaps"] += 1
        bx, by, bz = self.gyro_bias
        g0 = self._prev_gyro or gyro
        self._prev_gyro = gyro
        wx, wy, wz = 0.5 * (g0[0] + gyro[0]) - bx, 0.5 * (g0[1] + gyro[1]) - by, 0.5 * (g0[2] + gyro[2]) - bz
        q = integrate(self.q, (wx, wy, wz), dt)
        self.q = q
        e_acc = self._tilt_error(accel)
        e_mag = self._heading_error(self._last_mag) if mag_new else (0.0, 0.0, 0.0)
        # the heading correction acts over the magnetometer's own interval, so kp_mag means the
        # same whatever the magnetometer rate
        mag_dt = (usec - self._mag_usec) * 1e-6 if mag_new else 0.0
        ka, km = cfg.kp_accel * dt, cfg.kp_mag * mag_dt
        self.q = integrate(q, (ka * e_acc[0] + km * e_mag[0], ka * e_acc[1] + km * e_mag[1], ka * e_acc[2] + km * e_mag[2]), 1.0)
        if cfg.ki_bias > 0.0:
            lim, ki = cfg.gyro_bias_limit, cfg.ki_bias
            bx = min(lim, max(-lim, bx - ki * (e_acc[0] * dt + e_mag[0] * mag_dt)))
            by = min(lim, max(-lim, by - ki * (e_acc[1] * dt + e_mag[1] * mag_dt)))
            bz = min(lim, max(-lim, bz - ki * (e_acc[2] * dt + e_mag[2] * mag_dt)))
            self.gyro_bias = (bx, by, bz)
        self._rates = (gyro[0] - bx, gyro[1] - by, gyro[2] - bz)
        an, ae, ad = rotate(self.q, accel)
        ad += cfg.gravity
        a0 = self._prev_accel_ned or (an, ae, ad)
        self._prev_accel_ned = (an, ae, ad)
        var = cfg.accel_process_std**2
        x, y, z = self.axes
        x.predict(0.5 * (a0[0] + an), dt, var)
        y.predict(0.5 * (a0[1] + ae), dt, var)
        z.predict(0.5 * (a0[2] + ad), dt, var)
        self.t = usec * 1e-6
        self.counters["imu"] += 1

    def _tilt_error(self, accel: Vec3) -> Vec3:
        """Body vector error (measured × expected, normalised) of the accelerometer direction.

        Expected reading: ``Rᵀ·(a − g·e_down)`` with ``a = R̂·f + g·e_down + c`` the estimated
        NED acceleration, ``c`` what the GPS says the IMU prediction misses; that is
        ``f + R̂ᵀ·c``. Without the reference (``accel_reference`` off, or no GPS fused for
        ``gps_timeout``) ``a = 0``: the vehicle is taken to be not accelerating on average,
        as PX4's EKF2 does with its zero-velocity fusion when it has no aiding. Adding
        ``kp·e`` to the body rate turns the expected direction toward the measured one.
        """
        cfg = self.config
        if cfg.accel_reference and self._gps_usec >= 0 and self._imu_usec - self._gps_usec <= cfg.gps_timeout * 1e6:
            c = rotate_inverse(self.q, self._accel_correction)
            expected = (accel[0] + c[0], accel[1] + c[1], accel[2] + c[2])
        else:
            expected = rotate_inverse(self.q, (0.0, 0.0, -cfg.gravity))
        n_m, n_e = _norm(accel), _norm(expected)
        if n_m < cfg.min_specific_force or n_e < cfg.min_specific_force:
            self.counters["accel_skipped"] += 1
            return (0.0, 0.0, 0.0)
        ex, ey, ez = _cross(accel, expected)
        s = 1.0 / (n_m * n_e)
        return (ex * s, ey * s, ez * s)

    def _heading_error(self, mag: Vec3) -> Vec3:
        """Body rotation-rate direction that corrects heading only, scaled by sin(heading error).

        The measured field in NED, ``R·m``, is compared with the known field in the horizontal
        plane: the down component of ``B_h × (R·m)_h`` over their lengths is sin δ, δ the
        heading error (positive: estimate turned clockwise seen from above); the correction is
        a rotation of −δ about world down, ``−sin δ · Rᵀ·e_down`` in body axes.
        """
        mn, me, _ = rotate(self.q, mag)
        h = math.hypot(mn, me)
        if h <= 0.0:
            return (0.0, 0.0, 0.0)
        bn, be, _ = self.mag_field_ned
        sin_err = (bn * me - be * mn) / (self._mag_h_norm * h)
        dx, dy, dz = rotate_inverse(self.q, (0.0, 0.0, 1.0))
        return (-sin_err * dx, -sin_err * dy, -sin_err * dz)

    def update_gps(self, sample: messages.GpsSample) -> None:
        """Fuse one ``HIL_GPS`` fix (position and velocity), or start the estimator on the first one.

        A fix without a 3D fix or with a non-finite value is skipped and counted.

        Raises
        ------
        ValueError
            If ``velocity`` is not three numbers or lat/lon/alt are not numbers.
        """
        usec = int(sample.time_usec)
        vel = _vec3(sample, "velocity")
        try:
            lat, lon, alt = float(sample.lat), float(sample.lon), float(sample.alt)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"GpsSample lat/lon/alt must be numbers, got {sample.lat!r}, {sample.lon!r}, {sample.alt!r}") from exc
        c = self.counters
        if not _finite(lat, lon, alt, *vel):
            c["nonfinite_gps"] += 1
            return
        if int(sample.fix_type) < 3:
            c["no_fix"] += 1
            return
        if usec <= self._gps_usec:
            c["stale"] += 1
            return
        pos = geodetic_to_ned(lat, lon, alt, self.home)
        if not self.initialised:
            if self._accel_n < self.config.start_samples or self._mag_n == 0:
                return  # not enough readings yet to take the attitude from
            self._start_from_fix(usec * 1e-6, pos, vel)
            self._gps_usec = usec
            return
        cfg = self.config
        h_var, v_var, vel_var = cfg.gps_h_std**2, cfg.gps_v_std**2, cfg.gps_vel_std**2
        for k, axis in enumerate(self.axes):
            axis.update_position(pos[k], v_var if k == 2 else h_var)
            axis.update_velocity(vel[k], vel_var)
        self._learn_baro_offset(usec, pos[2])
        self._learn_acceleration(usec)
        self._gps_usec = usec
        self.t = max(self.t, usec * 1e-6)
        c["gps"] += 1

    def _learn_baro_offset(self, usec: int, gps_z: float) -> None:
        """Low-pass the barometer's offset against GPS altitude (time constant ``baro_offset_tau``)."""
        tau = self.config.baro_offset_tau
        if tau <= 0.0 or self._baro_z is None or self._gps_usec < 0:
            return
        dt = (usec - self._gps_usec) * 1e-6
        self.baro_offset += dt / (tau + dt) * ((self._baro_z - gps_z) - self.baro_offset)

    def _learn_acceleration(self, usec: int) -> None:
        """Low-pass the NED acceleration the IMU prediction misses: the velocity corrections
        the measurements made since the last fix, over its interval.

        The filter's velocity is predicted with ``R̂·f + g·e_down`` and anchored to GPS; a tilt
        error δ makes the prediction wrong by about g·δ, and the corrections then average
        ``a − (R̂·f + g·e_down)``. Added to the IMU's own NED acceleration this gives the true
        acceleration *without lag* when the attitude is right (the correction is then zero
        during any manoeuvre), and it carries the tilt error when it is not.
        """
        dv = (self.axes[0].dv, self.axes[1].dv, self.axes[2].dv)
        for axis in self.axes:
            axis.dv = 0.0
        if self._gps_usec < 0:
            return
        dt = (usec - self._gps_usec) * 1e-6
        alpha = dt / (self.config.accel_reference_tau + dt)
        c = self._accel_correction
        self._accel_correction = (c[0] + alpha * (dv[0] / dt - c[0]), c[1] + alpha * (dv[1] / dt - c[1]), c[2] + alpha * (dv[2] / dt - c[2]))

    # -- output ------------------------------------------------------------------------------------

    def values(self) -> tuple[float, ...]:
        """The estimate as 13 floats ``(t [s], x, y, z [m NED], vx, vy, vz [m/s NED], φ, θ, ψ [rad],
        p, q, r [rad/s])``, the form of ``VehicleState.values`` and ``autopilot.state_values``.

        Raises
        ------
        RuntimeError
            Before the estimator has started (no GPS fix with accelerometer and magnetometer
            readings yet, and no :meth:`reset`).
        """
        if not self.initialised:
            raise RuntimeError(
                "the estimator has not started: feed HIL_SENSOR samples and a 3D HIL_GPS fix, or call reset(values)"
            )
        x, y, z = self.axes
        phi, theta, psi = messages.euler_of_quaternion(*self.q)
        p, q, r = self._rates
        return (self.t, x.p, y.p, z.p, x.v, y.v, z.v, phi, theta, psi, p, q, r)

    @property
    def acceleration_correction(self) -> np.ndarray:
        """The low-passed NED acceleration [m/s²] the IMU prediction misses (GPS-observed)."""
        return np.array(self._accel_correction)
