"""Plant wrapper, geodesy, config, sensors and disturbances: exact, physically checkable expectations."""

from __future__ import annotations

import math

import fmpy
import numpy as np
import pytest

from quadcosim.core import geo

from quadcosim.core.link import messages
from quadcosim.gateway.config import ConfigError, DisturbanceEvent, WindConfig, config_from_mapping, dump_config, load_config
from quadcosim.gateway.disturbances import DisturbanceSchedule, WindModel
from quadcosim.gateway.plant import OUTPUT_NAMES, Plant, PlantError
from quadcosim.gateway.sensors import SensorConfig, SensorModel

NO_DRAG = {"Cx": 0.0, "Cy": 0.0, "Cz": 0.0}


def test_output_names_are_the_fmu_outputs_in_order(fmu_path):
    md = fmpy.read_model_description(str(fmu_path))
    assert tuple(v.name for v in md.modelVariables if v.causality == "output") == OUTPUT_NAMES


def test_free_fall_follows_half_g_t_squared(fmu_path):
    with Plant(fmu_path, {"z0": -20.0, **NO_DRAG}) as p:
        for _ in range(250):
            p.step(0.004)
        assert p.time == pytest.approx(1.0)
        assert p.output("z") == pytest.approx(-20.0 + 0.5 * 9.81 * 1.0**2, abs=1e-9)
        assert p.output("vz") == pytest.approx(9.81, abs=1e-9)
        assert p.output("acc_z") == pytest.approx(0.0, abs=1e-9)  # free fall: the accelerometer reads nothing


def test_external_force_accelerates_the_mass(fmu_path):
    with Plant(fmu_path, {"z0": -20.0, **NO_DRAG}) as p:
        p.set_disturbance((1.06, 0.0, 0.0), (0.0, 0.0, 0.0))  # 2 m/s² on 0.53 kg
        for _ in range(125):
            p.step(0.004)
        assert p.output("vx") == pytest.approx(2.0 * 0.5, rel=1e-9)
        assert p.output("x") == pytest.approx(0.5 * 2.0 * 0.25, rel=1e-9)


def test_state_save_and_restore_replays_exactly(fmu_path):
    with Plant(fmu_path, {"z0": -5.0}) as p:
        p.set_rotor_commands([210.0, 200.0, 205.0, 195.0])
        saved = p.get_state()
        for _ in range(50):
            p.step(0.004)
        first = p.outputs()
        p.set_state(saved)
        for _ in range(50):
            p.step(0.004)
        np.testing.assert_array_equal(p.outputs(), first)


def test_bad_inputs_are_refused_with_their_names(fmu_path):
    with pytest.raises(ValueError, match="unknown plant parameter 'mass'"):
        Plant(fmu_path, {"mass": 1.0})
    with pytest.raises(ValueError, match="'m' must be finite"):
        Plant(fmu_path, {"m": math.nan})
    with Plant(fmu_path) as p:
        with pytest.raises(ValueError, match="rotor commands must be finite"):
            p.set_rotor_commands([1.0, math.nan, 1.0, 1.0])
        with pytest.raises(PlantError, match="fmi2DoStep returned Error.*communicationStepSize"):
            p.step(-1.0)


def test_geodetic_round_trip_and_scale():
    x, y, z = 1234.5, -678.9, -42.0
    lat, lon, alt = geo.ned_to_geodetic(x, y, z)
    assert alt == 488.0 + 42.0
    np.testing.assert_allclose(geo.geodetic_to_ned(lat, lon, alt), (x, y, z), atol=1e-9)
    # one arc-minute of latitude is close to a nautical mile (1852 m) at mid-latitudes
    assert geo.geodetic_to_ned(geo.DEFAULT_HOME.lat + 1 / 60, geo.DEFAULT_HOME.lon, 488.0)[0] == pytest.approx(1852.0, rel=0.005)


def test_isa_atmosphere_values():
    assert geo.isa_pressure(0.0) == pytest.approx(101325.0)
    assert geo.isa_pressure(1000.0) == pytest.approx(89874.6, abs=0.5)
    assert geo.isa_temperature(1000.0) == pytest.approx(281.65)
    assert geo.pressure_altitude(geo.isa_pressure(488.0)) == pytest.approx(488.0, abs=1e-9)
    assert geo.isa_density(0.0) == pytest.approx(1.225)


def test_sensors_at_rest_read_gravity_field_and_pressure():
    cfg = SensorConfig()
    model = SensorModel(cfg, geo.DEFAULT_HOME, np.random.default_rng(0))
    out = [0.0] * len(OUTPUT_NAMES)
    idx = {n: i for i, n in enumerate(OUTPUT_NAMES)}
    out[idx["acc_z"]] = -9.81
    q = messages.euler_to_quaternion(0.0, 0.0, math.pi / 2)  # facing east
    for k, n in enumerate(("qw", "qx", "qy", "qz")):
        out[idx[n]] = q[k]
    out[idx["z"]] = -12.0
    values, fields = model.sensor_values(0, out)
    assert fields == messages.FIELDS_ALL
    assert values[:6] == [0.0, 0.0, -9.81, 0.0, 0.0, 0.0]
    bn, be, bd = cfg.mag_field
    # facing east, body x points east and body y south
    np.testing.assert_allclose(values[6:9], [be, -bn, bd], atol=1e-15)
    assert values[9] == pytest.approx(geo.isa_pressure(500.0))
    assert values[11] == pytest.approx(500.0)
    # next step 4 ms later: IMU due again, magnetometer (100 Hz) and barometer (50 Hz) not yet
    assert model.sensor_values(4000, out)[1] == messages.FIELDS_ACCEL | messages.FIELDS_GYRO


def test_sensor_noise_is_seeded_and_has_the_configured_spread():
    cfg = SensorConfig(noise=True, accel_std=0.1)
    reads = []
    for _ in range(2):
        m = SensorModel(cfg, geo.DEFAULT_HOME, np.random.default_rng(7))
        out = [0.0] * len(OUTPUT_NAMES)
        reads.append([m.sensor_values(4000 * k, out)[0][0] for k in range(4000)])
    assert reads[0] == reads[1]
    assert np.std(reads[0]) == pytest.approx(0.1, rel=0.05)


def test_impulse_is_applied_exactly_whatever_the_step_alignment():
    ev = DisturbanceEvent(kind="impulse", time=0.0101, duration=0.0005, force=(10.0, 0.0, -4.0))
    sched = DisturbanceSchedule([ev])
    total = sum(sched.over_step(k * 0.004, 0.004)[0][0] * 0.004 for k in range(10))
    assert total == pytest.approx(10.0 * 0.0005, rel=1e-12)
    step = DisturbanceSchedule([DisturbanceEvent(kind="step", time=1.0, duration=math.inf, torque=(0.0, 0.1, 0.0))])
    assert step.over_step(0.996, 0.004)[1] == (0.0, 0.0, 0.0)
    assert step.over_step(5.0, 0.004)[1] == (0.0, 0.1, 0.0)


def test_gusts_are_seeded_with_the_configured_spread_and_correlation():
    w = WindModel(WindConfig(velocity=(3.0, 0.0, 0.0), gust_std=0.5, gust_tau=0.2), 0.004, np.random.default_rng(1))
    xs = []
    for _ in range(50000):
        xs.append(w.value[0])
        w.advance()
    xs = np.array(xs)
    assert xs.mean() == pytest.approx(3.0, abs=0.1)
    assert xs.std() == pytest.approx(0.5, rel=0.1)
    lag = int(0.2 / 0.004)
    r = np.corrcoef(xs[:-lag], xs[lag:])[0, 1]
    assert r == pytest.approx(math.exp(-1.0), abs=0.1)


def test_config_round_trips_and_errors_name_the_field(tmp_path):
    raw = {
        "gateway": {"mode": "realtime", "speed": 2.0, "end_time": 3.0},
        "vehicle": [{"instance": 2, "name": "leader", "plant": {"m": 0.6}, "initial": {"position": [1.0, 2.0, -3.0]},
                     "disturbance": [{"kind": "step", "time": 1.0, "force": [0.0, 1.0, 0.0]}]}],
    }  # fmt: skip
    cfg = config_from_mapping(raw)
    assert cfg.vehicles[0].sysid == 3 and cfg.vehicles[0].port(cfg.port_offset) == 4562
    path = tmp_path / "gw.toml"
    path.write_text(dump_config(cfg))
    assert load_config(path) == cfg
    with pytest.raises(ConfigError) as exc:
        config_from_mapping({"gateway": {"mode": "fast", "dt": -1.0, "bogus": 1},
                             "vehicle": [{"instance": 0, "initial": {"position": [0, 0, 5]}}, {"instance": 0}]})  # fmt: skip
    text = str(exc.value)
    for needle in ("gateway.mode: 'fast' is not allowed; allowed: lockstep, realtime", "gateway.dt:",
                   "gateway.bogus: unknown key", "vehicle[0].initial.position: z = 5 m is below the ground",
                   "vehicle[1].instance: 0 is also used by vehicle[0]"):  # fmt: skip
        assert needle in text
