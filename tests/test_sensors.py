"""Sensor models: statistics against their specs, seeding, availability, validation."""

import math
from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np
import pytest

from wievle_ocp.estimation.aiding import AIDING_SENSORS, register
from wievle_ocp.estimation.sensor_faults import SensorFaultError, sensor_faults
from wievle_ocp.estimation.sensors import (
    DEG,
    GPS_CONDITIONS,
    IMU_PRESETS,
    DepthSpec,
    DvlSpec,
    GpsSpec,
    ImuSpec,
    SensorRig,
    SensorSpecs,
    true_increments,
)
from wievle_ocp.models.validation import InputError

DT, G = 0.01, 9.81


def static_states(n: int, z: float = 5.0) -> np.ndarray:
    x = np.zeros((n + 1, 12))
    x[:, 2] = z
    return x


def test_datasheet_figures_of_the_presets():
    mems, tactical = IMU_PRESETS["mems"], IMU_PRESETS["tactical"]
    assert mems.gyro_noise_density == pytest.approx(4e-3 * DEG)          # 4 mdps/sqrt(Hz)
    assert mems.accel_noise_density == pytest.approx(100e-6 * 9.80665)   # 100 ug/sqrt(Hz)
    assert tactical.gyro_bias_instability == pytest.approx(0.8 * DEG / 3600)
    assert tactical.gyro_noise_density * 60 == pytest.approx(0.09 * DEG)  # 0.09 deg/sqrt(h)
    assert tactical.gyro_bias_instability < mems.gyro_bias_instability / 10


def test_imu_noise_and_bias_statistics_match_the_spec():
    spec = replace(IMU_PRESETS["mems"], gyro_turn_on_bias=0.0, accel_turn_on_bias=0.0)
    n = 20000
    rig = SensorRig(SensorSpecs(imu=spec, suite=()), DT, 3, G)
    batch = rig.sample(static_states(n), 0)
    dtheta, dvel = true_increments(static_states(n), DT, G)
    noise = batch.dtheta - dtheta - batch.bias_gyro * DT
    assert np.std(noise) == pytest.approx(spec.gyro_noise_density * math.sqrt(DT), rel=0.03)
    noise_a = batch.dvel - dvel - batch.bias_accel * DT
    assert np.std(noise_a) == pytest.approx(spec.accel_noise_density * math.sqrt(DT), rel=0.03)
    # Random walk: Var(b(T) - b(0)) = K^2 T, over 200 s, pooled over 3 axes x 20 seeds.
    ends = []
    for seed in range(20):
        r = SensorRig(SensorSpecs(imu=spec, suite=()), DT, seed, G)
        b = r.sample(static_states(n), 0).bias_gyro
        ends.append(b[-1] - b[0])
    var = np.var(np.concatenate(ends))
    assert var == pytest.approx(spec.gyro_bias_walk**2 * n * DT, rel=0.35)


def test_turn_on_bias_is_drawn_per_seed():
    spec = IMU_PRESETS["mems"]
    biases = np.array([SensorRig(SensorSpecs(imu=spec), DT, s, G).imu.bias_gyro
                       for s in range(200)])
    assert np.std(biases) == pytest.approx(spec.gyro_turn_on_bias, rel=0.1)
    assert abs(np.mean(biases)) < 0.2 * spec.gyro_turn_on_bias


def test_same_seed_same_measurements_and_common_random_numbers():
    x = static_states(500)
    a = SensorRig(SensorSpecs.preset("mems", "imu"), DT, 7, G).sample(x, 0)
    b = SensorRig(SensorSpecs.preset("mems", "imu+depth+compass+dvl"), DT, 7, G).sample(x, 0)
    c = SensorRig(SensorSpecs.preset("mems", "imu"), DT, 8, G).sample(x, 0)
    assert np.array_equal(a.dtheta, b.dtheta)       # the suite does not change the IMU noise
    assert not np.array_equal(a.dtheta, c.dtheta)
    assert set(b.aiding) == {"depth", "compass", "dvl", "gps"}


def test_stepwise_sampling_equals_batch_sampling():
    x = static_states(300)
    x[:, 0] = np.linspace(0.0, 3.0, 301)
    specs = SensorSpecs.preset("mems", "imu+depth+compass+dvl", "flicker")
    batch = SensorRig(specs, DT, 1, G).sample(x, 0)
    rig = SensorRig(specs, DT, 1, G)
    steps = [rig.sample(x[k:k + 2], k) for k in range(300)]
    assert np.allclose(np.vstack([s.dtheta for s in steps]), batch.dtheta)
    for name, (idx, values) in batch.aiding.items():
        step_idx = np.concatenate([s.aiding[name][0] for s in steps])
        step_values = np.vstack([s.aiding[name][1] for s in steps])
        assert np.array_equal(step_idx, idx) and np.allclose(step_values, values)


def test_depth_is_quantised_with_a_constant_offset():
    spec = DepthSpec(noise_m=0.0)
    rig = SensorRig(SensorSpecs(imu=IMU_PRESETS["mems"], suite=("depth",)).with_sensor(spec),
                    DT, 0, G)
    idx, z = rig.sample(static_states(1000, z=3.0), 0).aiding["depth"]
    assert len(idx) == 1000 // 20                      # 5 Hz on the 100 Hz clock
    assert np.allclose(z / 0.002, np.round(z / 0.002))
    assert np.ptp(z) == 0.0                            # no noise: the offset is constant
    assert abs(z[0] - 3.0 - rig.sensors["depth"].offset) <= 0.001


def test_dvl_dropouts_and_altitude_window():
    specs = SensorSpecs(imu=IMU_PRESETS["mems"], suite=("dvl",),
                        seabed_depth_m=15.0).with_sensor(DvlSpec(dropout_prob=0.2))
    idx, _ = SensorRig(specs, DT, 0, G).sample(static_states(50000), 0).aiding["dvl"]
    assert len(idx) / (50000 / 20) == pytest.approx(0.8, abs=0.03)
    shallow_bed = replace(specs, seabed_depth_m=5.02)  # 2 cm altitude < 5 cm minimum
    assert len(SensorRig(shallow_bed, DT, 0, G).sample(static_states(100), 0)
               .aiding["dvl"][0]) == 0


def test_gps_only_at_the_surface():
    x = static_states(1000, z=0.1)
    x[500:, 2] = 0.5
    specs = SensorSpecs.preset("mems", "imu")
    idx, _ = SensorRig(specs, DT, 0, G).sample(x, 0).aiding["gps"]
    assert len(idx) > 0 and idx.max() < 500


def test_gps_flicker_on_fraction_and_outliers():
    spec = replace(GPS_CONDITIONS["flicker"], dropout_prob=0.0, noise_m=0.0, outlier_prob=0.05)
    specs = SensorSpecs(imu=IMU_PRESETS["mems"], suite=("gps",)).with_sensor(spec)
    n = 200000
    x = static_states(n, z=0.1)
    idx, xy = SensorRig(specs, DT, 0, G).sample(x, 0).aiding["gps"]
    on_fraction = len(idx) / (n / 20)
    assert on_fraction == pytest.approx(spec.flicker_on_s / (spec.flicker_on_s
                                                             + spec.flicker_off_s), abs=0.05)
    jumped = np.hypot(xy[:, 0], xy[:, 1]) > 1.0
    assert np.mean(jumped) == pytest.approx(0.05, abs=0.01)
    assert np.allclose(np.hypot(xy[jumped, 0], xy[jumped, 1]), spec.outlier_m)


@pytest.mark.parametrize("spec, field", [
    (lambda: replace(IMU_PRESETS["mems"], gyro_noise_density=-1.0), "gyro_noise_density"),
    (lambda: DepthSpec(noise_m=-0.1), "noise_m"),
    (lambda: DvlSpec(noise_m_s=float("nan")), "noise_m_s"),
    (lambda: DvlSpec(dropout_prob=1.5), "dropout_prob"),
    (lambda: GpsSpec(flicker_on_s=2.0), "flicker_on_s"),
    (lambda: ImuSpec("x", 0, 0, 0, 0.0, 0, 0, 0, 1.0), "gyro_bias_time_s"),
    (lambda: SensorSpecs.preset("navy"), "imu"),
    (lambda: SensorSpecs.preset("mems", "imu+sonar"), "suite"),
    (lambda: SensorSpecs.preset("mems", gps="jammed"), "gps"),
])
def test_bad_specs_raise_value_error_naming_the_field(spec, field):
    with pytest.raises(ValueError, match=field):
        spec()


@dataclass(frozen=True)
class SecondDepthSpec(DepthSpec):
    """A second pressure sensor, defined only here: the depth sensor's model under
    another name, at 10 Hz."""

    rate_hz: float = 10.0
    name: ClassVar[str] = "depth2"


def test_a_registered_sensor_gets_its_own_stream_and_names_in_scenarios():
    """Registered, a second depth sensor is sampled at its own rate with an offset of its
    own (its own random stream, after the shipped ones: theirs do not change), a scenario's
    sensor fault may name it, and a taken name is refused."""
    x = static_states(1000, z=3.0)
    before = SensorRig(SensorSpecs.preset("mems"), DT, 2, G)
    register(SecondDepthSpec())
    try:
        specs = replace(SensorSpecs.preset("mems"), suite=("depth", "depth2"))
        rig = SensorRig(specs, DT, 2, G)
        aiding = rig.sample(x, 0).aiding
        assert len(aiding["depth2"][0]) == 1000 // 10 and len(aiding["depth"][0]) == 1000 // 20
        assert rig.sensors["depth2"].offset != rig.sensors["depth"].offset
        assert rig.sensors["depth"].offset == before.sensors["depth"].offset
        assert rig.init_rng.standard_normal() == before.init_rng.standard_normal()
        assert np.ptp(aiding["depth2"][1] - 3.0 - rig.sensors["depth2"].offset) < 0.05
        (fault,) = sensor_faults([{"sensor": "depth2", "kind": "dropout", "at": 1.0}], 10.0)
        assert fault.sensor == "depth2"
        with pytest.raises(InputError, match="'depth2' is taken"):
            register(SecondDepthSpec())
    finally:
        del AIDING_SENSORS["depth2"]
    with pytest.raises(SensorFaultError, match="depth2"):
        sensor_faults([{"sensor": "depth2", "kind": "dropout", "at": 1.0}], 10.0)
    with pytest.raises(InputError, match="'imu' is taken"):
        register(ImuNamedSpec())
    assert "imu" not in AIDING_SENSORS


class ImuNamedSpec(SecondDepthSpec):
    name: ClassVar[str] = "imu"
