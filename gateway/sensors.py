"""Sensor models: what the vehicle's IMU, magnetometer, barometer and GPS read, from the plant's truth.

Every reading is the true value (from the FMU outputs) plus a constant bias plus, when
``noise`` is on, zero-mean Gaussian noise of the given standard deviation drawn from a seeded
:class:`numpy.random.Generator` — so two runs with the same seed read the same noise. Noise is
off by default (the paper's scenarios assume perfect measurements); biases default to zero.

Each sensor updates at its own rate in simulation time (a reading is due when the step's time
stamp enters a new sample period); a sensor frame sets the ``fields_updated`` bits of the
sensors that updated and repeats the last values of the others, as PX4's simulators do.

Models (frames: body FRD, world NED):

* accelerometer: specific force ``acc_x..z`` of the FMU [m/s²];
* gyroscope: body rates ``p q r`` [rad/s];
* magnetometer: ``Rᵀ·B_ned`` [T] with R the body→NED rotation and B_ned the local
  geomagnetic field (default: ≈ WMM values near the default home, Zürich);
* barometer: ISA static pressure at altitude ``home.alt − z`` [Pa], temperature [K], and the
  pressure altitude of the (noisy) pressure [m];
* differential pressure: ``½·ρ·u²`` of the forward body component ``u`` of the airspeed
  ``v − wind`` (zero when flying backwards) [Pa];
* GPS: geodetic position about home [deg, m AMSL] and NED velocity [m/s], each with noise.
"""

from __future__ import annotations

import math

import numpy as np

from quadcosim.core.link import messages
from quadcosim.core.geo import MAG_FIELD_NED, Home, isa_density, isa_pressure, isa_temperature, ned_to_geodetic, pressure_altitude

from quadcosim.core.schema.gateway import SensorConfig  # the models' settings, declared once in the schema

from .plant import OUTPUT_INDEX

Vec3 = tuple[float, float, float]

#: Geomagnetic field near the default home, NED [T] (quadcosim.core.geo.MAG_FIELD_NED).
MAG_FIELD_ZURICH: Vec3 = MAG_FIELD_NED


class _Schedule:
    """Due when the µs time stamp enters a new sample period (deterministic, integer arithmetic)."""

    __slots__ = ("period", "last")

    def __init__(self, rate: float) -> None:
        self.period = max(1, int(round(1e6 / rate)))
        self.last = -1

    def due(self, time_usec: int) -> bool:
        k = time_usec // self.period
        if k != self.last:
            self.last = k
            return True
        return False


_I = OUTPUT_INDEX
_ACC = (_I["acc_x"], _I["acc_y"], _I["acc_z"])
_RATE = (_I["p"], _I["q"], _I["r"])
_QUAT = (_I["qw"], _I["qx"], _I["qy"], _I["qz"])
_POS = (_I["x"], _I["y"], _I["z"])
_VEL = (_I["vx"], _I["vy"], _I["vz"])
_AX, _AY, _AZ = _ACC
_P, _Q, _R = _RATE
_QW, _QX, _QY, _QZ = _QUAT


class SensorModel:
    """Turns plant outputs into sensor readings for one vehicle.

    Parameters
    ----------
    config : SensorConfig
    home : Home
        Geodetic origin (GPS, barometer altitude).
    rng : numpy.random.Generator
        Noise source (used only when ``config.noise``).
    """

    def __init__(self, config: SensorConfig, home: Home, rng: np.random.Generator) -> None:
        self.config = config
        self.home = home
        self.rng = rng
        self._imu = _Schedule(config.imu_rate)
        self._mag = _Schedule(config.mag_rate)
        self._baro = _Schedule(config.baro_rate)
        self._gps = _Schedule(config.gps_rate)
        self._last = [0.0] * 13  # accel 3, gyro 3, mag 3, abs p, diff p, p alt, temperature

    def sensor_values(self, time_usec: int, out: list[float] | np.ndarray, wind: Vec3 = (0.0, 0.0, 0.0)) -> tuple[list[float], int]:
        """HIL_SENSOR content in SI for the step stamped ``time_usec`` [µs].

        Parameters
        ----------
        out : list of float or ndarray
            Plant outputs in :data:`quadcosim.gateway.plant.OUTPUT_NAMES` order (a list of
            Python floats is used as it is; any other sequence is converted to one).
        wind : (3,)
            Wind velocity NED [m/s] now (for the differential pressure).

        Returns
        -------
        values : list of 13 float
            accel (3) [m/s²], gyro (3) [rad/s], mag (3) [T] body FRD, abs_pressure [Pa],
            diff_pressure [Pa], pressure_alt [m], temperature [K].
        fields_updated : int
            ``HIL_SENSOR.fields_updated`` bits of the readings that are new.
        """
        cfg = self.config
        v = self._last
        fields = 0
        noise = cfg.noise
        if type(out) is not list:
            out = [float(x) for x in out]  # the gateway passes a list of floats already
        if self._imu.due(time_usec):
            fields |= messages.FIELDS_ACCEL | messages.FIELDS_GYRO
            ab, gb = cfg.accel_bias, cfg.gyro_bias
            v[0] = out[_AX] + ab[0]
            v[1] = out[_AY] + ab[1]
            v[2] = out[_AZ] + ab[2]
            v[3] = out[_P] + gb[0]
            v[4] = out[_Q] + gb[1]
            v[5] = out[_R] + gb[2]
            if noise:
                n = self.rng.standard_normal(6)
                for k in range(3):
                    v[k] += cfg.accel_std * n[k]
                    v[3 + k] += cfg.gyro_std * n[3 + k]
        if self._mag.due(time_usec):
            fields |= messages.FIELDS_MAG
            bn, be, bd = cfg.mag_field
            qw, qx, qy, qz = out[_QW], out[_QX], out[_QY], out[_QZ]
            # B_body = Rᵀ·B_ned, R the body→NED rotation of q (rows of Rᵀ are R's columns).
            v[6] = (1 - 2 * (qy * qy + qz * qz)) * bn + 2 * (qx * qy + qw * qz) * be + 2 * (qx * qz - qw * qy) * bd
            v[7] = 2 * (qx * qy - qw * qz) * bn + (1 - 2 * (qx * qx + qz * qz)) * be + 2 * (qy * qz + qw * qx) * bd
            v[8] = 2 * (qx * qz + qw * qy) * bn + 2 * (qy * qz - qw * qx) * be + (1 - 2 * (qx * qx + qy * qy)) * bd
            mb = cfg.mag_bias
            for k in range(3):
                v[6 + k] += mb[k]
            if noise:
                n = self.rng.standard_normal(3)
                for k in range(3):
                    v[6 + k] += cfg.mag_std * n[k]
        if self._baro.due(time_usec):
            fields |= messages.FIELDS_BARO | messages.FIELDS_DIFF_PRESSURE
            alt = self.home.alt - out[_POS[2]]
            p = isa_pressure(alt) + cfg.baro_bias
            if noise:
                p += cfg.baro_std * float(self.rng.standard_normal())
            v[9] = p
            v[11] = pressure_altitude(p)
            v[12] = isa_temperature(alt)
            qw, qx, qy, qz = out[_QW], out[_QX], out[_QY], out[_QZ]
            ax = out[_VEL[0]] - wind[0]
            ay = out[_VEL[1]] - wind[1]
            az = out[_VEL[2]] - wind[2]
            # forward body component of the airspeed: first column of R dotted with v_air
            u = (1 - 2 * (qy * qy + qz * qz)) * ax + 2 * (qx * qy + qw * qz) * ay + 2 * (qx * qz - qw * qy) * az
            v[10] = 0.5 * isa_density(alt) * u * u if u > 0.0 else 0.0
        return v, fields

    def gps(self, time_usec: int, out: np.ndarray) -> messages.GpsSample | None:
        """HIL_GPS content for this step, or None when no GPS reading is due."""
        if not self._gps.due(time_usec):
            return None
        cfg = self.config
        x, y, z = (float(out[i]) for i in _POS)
        vn, ve, vd = (float(out[i]) for i in _VEL)
        if cfg.noise:
            n = self.rng.standard_normal(6)
            x += cfg.gps_h_std * n[0]
            y += cfg.gps_h_std * n[1]
            z += cfg.gps_v_std * n[2]
            vn += cfg.gps_vel_std * n[3]
            ve += cfg.gps_vel_std * n[4]
            vd += cfg.gps_vel_std * n[5]
        lat, lon, alt = ned_to_geodetic(x, y, z, self.home)
        speed = math.hypot(vn, ve)
        cog = math.atan2(ve, vn) % (2 * math.pi) if speed > 0.05 else float("nan")
        return messages.GpsSample(
            time_usec=time_usec,
            lat=lat,
            lon=lon,
            alt=alt,
            velocity=(vn, ve, vd),
            eph=cfg.gps_eph,
            epv=cfg.gps_epv,
            fix_type=3,
            satellites_visible=int(cfg.gps_satellites),
            cog=cog,
        )
