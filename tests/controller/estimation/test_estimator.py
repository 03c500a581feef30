"""The HIL_SENSOR/HIL_GPS state estimator: exact cases on synthetic readings, then the real plant.

Synthetic readings are built from a known truth with the sensor models of the gateway
(accelerometer ``Rᵀ·(a − g·e_down)``, magnetometer ``Rᵀ·B``, barometer ``home.alt − z``,
GPS about home), so every expectation is physically checkable.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from quadcosim.core.link import framing, messages
from quadcosim.controller.autopilot.hil_client import state_of_sample
from quadcosim.controller.estimation.estimator import (
    DEFAULT_MAG_FIELD_NED,
    AxisFilter,
    EstimatorConfig,
    StateEstimator,
    attitude_from_vectors,
    rotate,
    rotate_inverse,
)
from quadcosim.core.geo import DEFAULT_HOME, ned_to_geodetic

G = 9.81
B = DEFAULT_MAG_FIELD_NED
DT_US = 4000  # 250 Hz
GPS_EVERY = 25  # 10 Hz


def quat(phi: float, theta: float, psi: float) -> tuple[float, ...]:
    return tuple(messages.euler_to_quaternion(phi, theta, psi).tolist())


def sensor(usec: int, q, a_ned=(0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0), z: float = -5.0, fields=messages.FIELDS_ALL,
           gyro_bias=(0.0, 0.0, 0.0), baro_bias_m: float = 0.0) -> messages.SensorSample:  # fmt: skip
    """The readings of a vehicle at attitude q (body→NED), NED acceleration a_ned, body rates, height z."""
    accel = rotate_inverse(q, (a_ned[0], a_ned[1], a_ned[2] - G))
    mag = rotate_inverse(q, B)
    gyro = tuple(r + b for r, b in zip(rates, gyro_bias))
    return messages.SensorSample(usec, np.array(accel), np.array(gyro), np.array(mag), 1e5, 0.0,
                            DEFAULT_HOME.alt - z + baro_bias_m, 288.0, fields)  # fmt: skip


def gps(usec: int, pos, vel) -> messages.GpsSample:
    lat, lon, alt = ned_to_geodetic(*pos, DEFAULT_HOME)
    return messages.GpsSample(usec, lat, lon, alt, np.array(vel, dtype=float))


def wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def started(q=quat(0, 0, 0), pos=(0.0, 0.0, -5.0), vel=(0.0, 0.0, 0.0), config: EstimatorConfig | None = None) -> StateEstimator:
    """An estimator started on its own from one sensor frame and a GPS fix at t = 0."""
    est = StateEstimator(DEFAULT_HOME, replace(config or EstimatorConfig(), start_samples=1))
    est.update_sensor(sensor(0, q, z=pos[2]))
    est.update_gps(gps(0, pos, vel))
    assert est.initialised
    return est


# -- helpers ---------------------------------------------------------------------------------------


def test_mag_field_is_the_one_the_gateway_simulates():
    from quadcosim.gateway.sensors import SensorConfig

    assert DEFAULT_MAG_FIELD_NED == SensorConfig().mag_field


def test_rotate_is_zyx_body_to_ned():
    # yawed 90° (nose east): body forward is NED east; pitched up 90°: body forward is up (−down)
    assert rotate(quat(0, 0, math.pi / 2), (1.0, 0.0, 0.0)) == pytest.approx((0.0, 1.0, 0.0), abs=1e-15)
    assert rotate(quat(0, math.pi / 2, 0), (1.0, 0.0, 0.0)) == pytest.approx((0.0, 0.0, -1.0), abs=1e-15)
    q = quat(0.3, -0.2, 1.0)
    assert rotate_inverse(q, rotate(q, (0.1, 2.0, -3.0))) == pytest.approx((0.1, 2.0, -3.0), abs=1e-14)


@pytest.mark.parametrize("euler", [(0.0, 0.0, 0.0), (0.2, -0.1, 0.5), (-0.4, 0.3, -2.8), (0.1, 0.05, math.pi - 0.01)])
def test_attitude_from_static_accelerometer_and_magnetometer(euler):
    q = quat(*euler)
    accel = rotate_inverse(q, (0.0, 0.0, -G))
    mag = rotate_inverse(q, B)
    assert attitude_from_vectors(accel, mag, B) == pytest.approx(euler, abs=1e-12)


# -- attitude ----------------------------------------------------------------------------------------


def test_at_rest_level_north_the_estimate_stays_at_the_truth():
    est = started()
    for k in range(1, 2501):  # 10 s
        est.update_sensor(sensor(k * DT_US, quat(0, 0, 0)))
        if k % GPS_EVERY == 0:
            est.update_gps(gps(k * DT_US, (0.0, 0.0, -5.0), (0.0, 0.0, 0.0)))
    truth = (10.0, 0.0, 0.0, -5.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert est.values() == pytest.approx(truth, abs=1e-9)
    assert est.counters["imu"] == 2500 and est.counters["gps"] == 100 and est.counters["mag"] == 2500


@pytest.mark.parametrize("config", [EstimatorConfig(kp_accel=0.0, kp_mag=0.0, ki_bias=0.0), EstimatorConfig()])
def test_constant_yaw_rate_integrates_to_the_analytic_yaw(config):
    r = 0.7  # rad/s about body z, level: ψ(t) = r·t
    est = started(config=config)
    for k in range(1, 1001):  # 4 s, 2.8 rad: past ±π once
        t = k * DT_US * 1e-6
        est.update_sensor(sensor(k * DT_US, quat(0, 0, r * t), rates=(0.0, 0.0, r)))
    v = est.values()
    assert wrap(v[9] - r * 4.0) == pytest.approx(0.0, abs=1e-9)
    assert v[7:9] == pytest.approx((0.0, 0.0), abs=1e-9)
    assert v[12] == pytest.approx(r, abs=1e-12)


def test_tilted_static_accelerometer_pulls_the_estimate_to_the_tilt():
    truth = (math.radians(10.0), math.radians(-5.0), math.radians(30.0))
    est = StateEstimator(config=EstimatorConfig(ki_bias=0.0))
    est.reset((0.0, 0.0, 0.0, -5.0, 0, 0, 0, 0.0, 0.0, truth[2], 0, 0, 0))  # believes it is level
    q = quat(*truth)
    for k in range(1, 250 * 30 + 1):  # 30 s at kp_accel = 0.5 /s: the error shrinks by e^-15
        est.update_sensor(sensor(k * DT_US, q))
    assert est.values()[7:10] == pytest.approx(truth, abs=1e-5)


def test_heading_error_is_corrected_by_the_magnetometer_only_about_the_vertical():
    est = StateEstimator(config=EstimatorConfig(ki_bias=0.0))
    est.reset((0.0, 0.0, 0.0, -5.0, 0, 0, 0, 0.0, 0.0, math.radians(20.0), 0, 0, 0))  # heading 20° off
    for k in range(1, 250 * 30 + 1):
        est.update_sensor(sensor(k * DT_US, quat(0, 0, 0)))
        if k == 50:  # early on: the correction must not tilt the estimate
            assert max(abs(v) for v in est.values()[7:9]) < 1e-9
    assert est.values()[7:10] == pytest.approx((0.0, 0.0, 0.0), abs=1e-5)


def test_gyro_bias_is_estimated_and_removed_from_the_rates():
    bias = (0.01, -0.02, 0.015)  # rad/s
    est = started()
    for k in range(1, 250 * 200 + 1):  # 200 s: the slow pole of the PI loop is ≈ ki/kp = 0.04 /s
        est.update_sensor(sensor(k * DT_US, quat(0, 0, 0), gyro_bias=bias))
    v = est.values()
    assert est.gyro_bias == pytest.approx(bias, abs=2e-5)
    assert v[10:13] == pytest.approx((0.0, 0.0, 0.0), abs=2e-5)
    assert max(abs(a) for a in v[7:10]) < math.radians(0.05)  # the steady attitude error goes too


def _pitch_profile(t: float, theta_end: float) -> tuple[float, float]:
    """Pitch θ [rad] and its rate [rad/s]: level until 1 s, a smooth (cosine) turn to
    ``theta_end`` over 0.5 s, then held."""
    if t <= 1.0:
        return 0.0, 0.0
    if t < 1.5:
        s = math.pi * (t - 1.0) / 0.5
        return theta_end * 0.5 * (1.0 - math.cos(s)), theta_end * 0.5 * math.sin(s) * math.pi / 0.5
    return theta_end, 0.0


def _accelerating_run(config: EstimatorConfig, theta_end: float = -math.atan2(2.0, G), seconds: float = 8.0,
                      start_error: float = 0.0) -> tuple[float, float]:  # fmt: skip
    """(largest, final) pitch error [rad] of a vehicle that tilts from hover and accelerates north.

    The thrust holds the height, so the acceleration is ``a_n = −g·tan θ`` and the accelerometer
    reads the thrust alone, along body z. The truth is integrated with 16 Simpson sub-steps per
    sample; the estimator starts ``start_error`` off in pitch.
    """
    est = StateEstimator(config=config)
    est.reset((0.0, 0.0, 0.0, -5.0, 0, 0, 0, 0.0, start_error, 0.0, 0, 0, 0))
    x = vx = 0.0
    worst = 0.0
    dt = DT_US * 1e-6
    for k in range(1, int(250 * seconds) + 1):
        t0 = (k - 1) * dt
        n = 16
        h = dt / n
        for j in range(n):  # Simpson on the acceleration over each sub-step
            ta = t0 + j * h
            acc = [-G * math.tan(_pitch_profile(ta + c * h, theta_end)[0]) for c in (0.0, 0.5, 1.0)]
            x += vx * h + h * h * (acc[0] + 2 * acc[1]) / 6.0
            vx += h * (acc[0] + 4 * acc[1] + acc[2]) / 6.0
        usec = k * DT_US
        theta, rate = _pitch_profile(usec * 1e-6, theta_end)
        a_n = -G * math.tan(theta)
        est.update_sensor(sensor(usec, quat(0.0, theta, 0.0), a_ned=(a_n, 0.0, 0.0), rates=(0.0, rate, 0.0)))
        if k % GPS_EVERY == 0:
            est.update_gps(gps(usec, (x, 0.0, -5.0), (vx, 0.0, 0.0)))
        err = abs(est.values()[8] - theta)
        if usec * 1e-6 > 0.5:  # past the initial error's first decay
            worst = max(worst, err)
    return worst, err


def test_tilt_stays_right_when_the_vehicle_tilts_and_accelerates():
    worst, final = _accelerating_run(EstimatorConfig())
    assert worst < math.radians(0.05) and final < math.radians(0.01)
    # a plain Mahony filter pulls the tilt toward level: its accelerometer reads thrust only
    _, final_plain = _accelerating_run(EstimatorConfig(accel_reference=False))
    assert final_plain > math.radians(5.0)


def test_tilt_error_is_corrected_while_accelerating():
    # (no bias integrator: it would take up part of the initial error and give it back slowly)
    _, final = _accelerating_run(EstimatorConfig(ki_bias=0.0), start_error=math.radians(3.0), seconds=20.0)
    assert final < math.radians(0.01)


# -- translation -------------------------------------------------------------------------------------


def _track(config: EstimatorConfig, v_start, seconds: int):
    """(position error, velocity error) [m, m/s] after following a constant-velocity GPS track."""
    vel = (1.5, -0.8, -0.3)  # m/s NED (climbing)
    p0 = (2.0, 3.0, -5.0)
    est = started(pos=p0, vel=v_start, config=config)
    for k in range(1, 250 * seconds + 1):
        usec = k * DT_US
        t = usec * 1e-6
        pos = tuple(p0[i] + vel[i] * t for i in range(3))
        est.update_sensor(sensor(usec, quat(0, 0, 0), z=pos[2]))
        if k % GPS_EVERY == 0:
            est.update_gps(gps(usec, pos, vel))
    v = est.values()
    assert v[0] == pytest.approx(seconds)
    truth = np.array(p0) + seconds * np.array(vel)
    return np.abs(np.array(v[1:4]) - truth).max(), np.abs(np.array(v[4:7]) - vel).max()


def test_translational_filter_tracks_a_constant_velocity_track_with_zero_steady_error():
    # the translational filter alone (attitude held exact): it starts believing it hovers;
    # the position error decays with a time constant of ≈ 6 s toward zero
    pure = EstimatorConfig(kp_accel=0.0, kp_mag=0.0, ki_bias=0.0)
    pos_err, vel_err = _track(pure, (0.0, 0.0, 0.0), 60)
    assert pos_err < 1e-5 and vel_err < 1e-6
    # the whole estimator, started on the first fix (which gives the velocity): exact throughout
    pos_err, vel_err = _track(EstimatorConfig(), (1.5, -0.8, -0.3), 20)
    assert pos_err < 1e-8 and vel_err < 1e-8


def test_axis_filter_update_is_the_kalman_update():
    f = AxisFilter(1.0, 0.5, 2.0, 1.0)
    f.P12 = 0.3
    P = np.array([[4.0, 0.3], [0.3, 1.0]])
    f.update_position(2.0, 0.25)
    H = np.array([[1.0, 0.0]])
    K = P @ H.T / (H @ P @ H.T + 0.25)
    x = np.array([1.0, 0.5]) + (K * (2.0 - 1.0)).ravel()
    P2 = (np.eye(2) - K @ H) @ P
    assert (f.p, f.v) == pytest.approx(tuple(x), abs=1e-14)
    assert (f.P11, f.P12, f.P22) == pytest.approx((P2[0, 0], P2[0, 1], P2[1, 1]), abs=1e-14)


def test_barometer_offset_is_learnt_against_gps_altitude():
    est = started(config=EstimatorConfig(baro_offset_tau=5.0))
    for k in range(1, 250 * 60 + 1):  # the barometer reads 2 m high for a minute
        est.update_sensor(sensor(k * DT_US, quat(0, 0, 0), baro_bias_m=2.0))
        if k % GPS_EVERY == 0:
            est.update_gps(gps(k * DT_US, (0.0, 0.0, -5.0), (0.0, 0.0, 0.0)))
    assert est.baro_offset == pytest.approx(-2.0, abs=0.01)
    assert est.values()[3] == pytest.approx(-5.0, abs=0.01)


def test_baro_is_fused_only_when_its_bits_say_it_is_new():
    est = started()
    imu_only = messages.FIELDS_ACCEL | messages.FIELDS_GYRO
    for k in range(1, 101):
        est.update_sensor(sensor(k * DT_US, quat(0, 0, 0), fields=imu_only | (messages.FIELDS_BARO if k % 5 == 0 else 0)))
    assert est.counters["baro"] == 20 and est.counters["mag"] == 0 and est.counters["imu"] == 100


# -- bad input -------------------------------------------------------------------------------------


def test_non_finite_readings_are_skipped_and_counted():
    est = started()
    nan = float("nan")
    good = sensor(DT_US, quat(0, 0, 0))
    bad_imu = messages.SensorSample(2 * DT_US, np.array([nan, 0, -G]), np.zeros(3), good.mag, 1e5, 0.0, 493.0, 288.0)
    bad_mag = messages.SensorSample(2 * DT_US, good.accel, np.zeros(3), np.array([0.0, math.inf, 0.0]), 1e5, 0.0, 493.0, 288.0)
    bad_baro = messages.SensorSample(3 * DT_US, good.accel, np.zeros(3), good.mag, 1e5, 0.0, nan, 288.0)
    est.update_sensor(good)
    est.update_sensor(bad_imu)
    est.update_sensor(bad_mag)
    est.update_sensor(bad_baro)
    est.update_gps(messages.GpsSample(4 * DT_US, nan, DEFAULT_HOME.lon, 493.0, np.zeros(3)))
    est.update_gps(messages.GpsSample(5 * DT_US, DEFAULT_HOME.lat, DEFAULT_HOME.lon, 493.0, np.zeros(3), fix_type=1))
    c = est.counters
    assert (c["nonfinite_imu"], c["nonfinite_mag"], c["nonfinite_baro"], c["nonfinite_gps"], c["no_fix"]) == (1, 1, 1, 1, 1)
    v = est.values()
    assert all(math.isfinite(x) for x in v)
    assert v[1:10] == pytest.approx((0, 0, -5.0, 0, 0, 0, 0, 0, 0), abs=1e-9)


def test_repeated_frames_are_not_fused_twice():
    est = started()
    s = sensor(DT_US, quat(0, 0, 0))
    est.update_sensor(s)
    est.update_sensor(s)
    assert est.counters["imu"] == 1 and est.counters["stale"] == 1


def test_bad_fields_are_refused_naming_the_field():
    est = started()
    s = sensor(DT_US, quat(0, 0, 0))
    bad = messages.SensorSample(s.time_usec, np.zeros(2), s.gyro, s.mag, 1e5, 0.0, 493.0, 288.0)
    with pytest.raises(ValueError, match="accel"):
        est.update_sensor(bad)
    with pytest.raises(ValueError, match="velocity"):
        est.update_gps(messages.GpsSample(0, DEFAULT_HOME.lat, DEFAULT_HOME.lon, 493.0, "fast"))
    with pytest.raises(ValueError, match="kp_accel"):
        EstimatorConfig(kp_accel=-1.0)
    with pytest.raises(ValueError, match="gps_h_std"):
        EstimatorConfig(gps_h_std=0.0)
    with pytest.raises(ValueError, match="baro_std"):
        EstimatorConfig(baro_std=float("nan"))
    with pytest.raises(ValueError, match="13 finite"):
        est.reset((0.0,) * 12)
    with pytest.raises(ValueError, match="mag_field_ned"):
        StateEstimator(mag_field_ned=(0.0, 0.0, 4e-5))


def test_start_waits_for_the_readings_it_averages():
    rng = np.random.default_rng(3)
    truth = (0.05, -0.03, 1.0)
    q = quat(*truth)
    est = StateEstimator()  # start_samples = 25
    for k in range(0, 26):
        s = sensor(k * DT_US, q)
        noisy = messages.SensorSample(s.time_usec, s.accel + rng.normal(0, 0.05, 3), s.gyro, s.mag + rng.normal(0, 5e-7, 3),
                                 s.abs_pressure, 0.0, s.pressure_alt, 288.0)  # fmt: skip
        est.update_sensor(noisy)
        if k % GPS_EVERY == 0:
            est.update_gps(gps(k * DT_US, (1.0, 2.0, -7.0), (0.0, 0.0, 0.0)))
            assert est.initialised == (k >= 25)
    v = est.values()  # right at the start (t = 0.1 s)
    assert v[7:10] == pytest.approx(truth, abs=math.radians(0.5))
    assert v[1:4] == pytest.approx((1.0, 2.0, -5.0), abs=1e-9)  # height from the barometer (z = −5), not the fix


def test_values_before_start_say_what_is_missing():
    est = StateEstimator()
    est.update_gps(gps(0, (0.0, 0.0, -5.0), (0.0, 0.0, 0.0)))  # no accelerometer yet: cannot start
    assert not est.initialised
    with pytest.raises(RuntimeError, match="HIL_GPS"):
        est.values()


# -- the real plant ---------------------------------------------------------------------------------


def _fly_real_plant(seconds: float = 14.0):
    """Fly the real FMU through a gateway ``VehicleSim`` (in process, sensor noise on) and run the
    estimator on its decoded HIL_SENSOR / HIL_GPS frames; a small PD autopilot on the
    HIL_STATE_QUATERNION truth holds the height and flies an attitude schedule: pitch −10° then
    +10° (north and back), roll +10° then −10° (east and back), level, then a 90° turn.

    Returns arrays (one row per step) of truth and estimate as 13-float states, and the raw GPS
    positions with the truth at their time.
    """
    from quadcosim.controller.laws.mixer import mix
    from quadcosim.controller.laws.params import NominalParams
    from quadcosim.fmu.build import ensure_fmu
    from quadcosim.gateway.config import config_from_mapping
    from quadcosim.gateway.vehicle import VehicleSim

    raw = {
        "gateway": {"seed": 7},
        "vehicle": [{"instance": 0, "name": "v0", "initial": {"position": [0.0, 0.0, -5.0]}, "sensors": {"noise": True}}],
    }
    config = config_from_mapping(raw)
    sim = VehicleSim(config.vehicles[0], config, ensure_fmu())
    home = config.home.geo()  # the geodesy's Home of the config's [home]
    params = NominalParams()
    encoder = framing.Encoder(1, messages.AUTOPILOT_COMPONENT_ID)
    parser = framing.FrameParser(accept_sysid=1)
    est = StateEstimator(home)

    def attitude_reference(t: float) -> tuple[float, float, float]:
        d = math.radians(10.0)
        theta = -d if 2.0 <= t < 4.0 else d if 4.0 <= t < 6.0 else 0.0
        phi = d if 6.0 <= t < 8.0 else -d if 8.0 <= t < 10.0 else 0.0
        psi = math.radians(90.0) * min(1.0, max(0.0, (t - 10.0) / 3.0))
        return phi, theta, psi

    truth_rows, est_rows, gps_pairs = [], [], []
    try:
        for _ in range(int(round(seconds / sim.dt))):
            truth = gps_fix = None
            for frame in parser.feed(sim.sensor_frames()):
                if frame.msgid == messages.MSG_HIL_SENSOR:
                    est.update_sensor(messages.decode_hil_sensor(frame.payload))
                elif frame.msgid == messages.MSG_HIL_GPS:
                    gps_fix = messages.decode_hil_gps(frame.payload)
                    est.update_gps(gps_fix)
                elif frame.msgid == messages.MSG_HIL_STATE_QUATERNION:
                    truth = messages.decode_hil_state_quaternion(frame.payload, home)
            assert truth is not None
            s = state_of_sample(truth).values()
            if gps_fix is not None:
                gps_pairs.append((gps_fix.position_ned(home), np.array(s[1:4])))
            if est.initialised:
                truth_rows.append(s)
                est_rows.append(est.values())
            # PD autopilot on the truth (the estimate is only observed)
            phi, theta, psi, p, q, r = s[7:13]
            phi_d, theta_d, psi_d = attitude_reference(s[0])
            az = -4.0 * (s[3] + 5.0) - 3.0 * s[6]
            u1 = params.m * (params.g - az) / (math.cos(phi) * math.cos(theta))
            u2 = params.Ixx * (36.0 * (phi_d - phi) - 12.0 * p) / params.l
            u3 = params.Iyy * (36.0 * (theta_d - theta) - 12.0 * q) / params.l
            u4 = params.Izz * (9.0 * wrap(psi_d - psi) - 6.0 * r)
            omega = mix(u1, u2, u3, u4, params).omega
            sim.receive(messages.encode_hil_actuator_controls(encoder, truth.time_usec, (omega / params.omega_max).tolist()))
            sim.step()
    finally:
        sim.close()
    return np.array(truth_rows), np.array(est_rows), gps_pairs, est


def test_estimate_follows_the_real_plant_through_manoeuvres_with_noisy_sensors():
    truth, estimate, gps_pairs, est = _fly_real_plant()
    assert len(truth) > 3000 and np.array_equal(truth[:, 0], estimate[:, 0])
    # the flight really manoeuvres: ≥ 9° of tilt, ≥ 1.5 m/s, a 90° turn
    assert np.degrees(np.abs(truth[:, 7:9]).max()) > 9.0
    assert np.abs(truth[:, 4:6]).max() > 1.5 and np.degrees(truth[-1, 9]) > 80.0
    err = estimate - truth
    err[:, 9] = np.arctan2(np.sin(err[:, 9]), np.cos(err[:, 9]))
    settled = truth[:, 0] >= 2.0  # after the start-up (first fix: ±0.3 m horizontal)

    def worst(cols: slice, rows=slice(None)) -> np.ndarray:
        return np.abs(err[rows, cols]).max(axis=0)

    att, pos, vel, rates = np.degrees(worst(slice(7, 10))), worst(slice(1, 4)), worst(slice(4, 7)), worst(slice(10, 13))
    att_s, pos_s, vel_s = np.degrees(worst(slice(7, 10), settled)), worst(slice(1, 4), settled), worst(slice(4, 7), settled)
    est_h_rms = math.sqrt(np.mean(err[:, 1] ** 2 + err[:, 2] ** 2))
    gps_h_rms = math.sqrt(np.mean([(g[0] - t[0]) ** 2 + (g[1] - t[1]) ** 2 for g, t in gps_pairs]))
    report = (f"max |error| (whole flight / after 2 s): attitude {att.round(3)} / {att_s.round(3)} deg, "
              f"position {pos.round(3)} / {pos_s.round(3)} m, velocity {vel.round(3)} / {vel_s.round(3)} m/s, "
              f"rates {rates.round(4)} rad/s; horizontal RMS estimate {est_h_rms:.3f} m vs raw GPS {gps_h_rms:.3f} m")  # fmt: skip
    print(report)
    assert att.max() < 2.0 and pos.max() < 1.0 and vel.max() < 0.3, report
    assert att_s.max() < 0.5 and pos_s.max() < 0.25 and vel_s.max() < 0.12, report
    assert rates.max() < 0.03, report  # the gyro's own noise: 0.005 rad/s per sample
    assert est_h_rms < 0.5 * gps_h_rms, report
    c = est.counters
    assert c["gps"] > 130 and c["baro"] > 690 and c["nonfinite_imu"] == 0 and c["stale"] == 0
