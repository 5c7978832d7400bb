"""Navigation: sensor models and the INS-style EKF that replaces GPS underwater.

- :mod:`wievle_ocp.estimation.aiding`: an aiding sensor as one object (figures, sampling,
measurement
  model, what it observes) and the registry of them, ``AIDING_SENSORS``.
- :mod:`wievle_ocp.estimation.sensors`: IMU (``mems``, ``tactical``), depth, DVL, compass and
surface
  GPS specs and seeded models; :class:`~wievle_ocp.estimation.sensors.SensorRig` samples a suite.
- :mod:`wievle_ocp.estimation.error_state`: the filter's 17-component error state.
- :mod:`wievle_ocp.estimation.ekf`: the error-state INS/EKF on filterpy
(:class:`~wievle_ocp.estimation.ekf.InsEkf`).
- :mod:`wievle_ocp.estimation.navigation`: sensors + filter on a true trajectory, per step
  (:class:`~wievle_ocp.estimation.navigation.Navigator`) or in one batch
  (:func:`~wievle_ocp.estimation.navigation.run_navigation`).
- :mod:`wievle_ocp.estimation.config`: the scenario file's ``estimator`` entry.
- the estimator inside the closed-loop harness is :mod:`wievle_ocp.estimator`, outside this
  package, which depends on nothing above :mod:`models`.
"""

from wievle_ocp.estimation.aiding import AIDING_SENSORS, AidingSensor, register
from wievle_ocp.estimation.config import EstimatorConfig, estimator_config
from wievle_ocp.estimation.ekf import FilterTuning, InsEkf, NavState
from wievle_ocp.estimation.navigation import Navigator, NavRun, run_navigation
from wievle_ocp.estimation.sensors import (
    GPS_CONDITIONS,
    IMU_PRESETS,
    SUITES,
    CompassSpec,
    DepthSpec,
    DvlSpec,
    GpsSpec,
    ImuSpec,
    SensorRig,
    SensorSpecs,
)

__all__ = [
    "AIDING_SENSORS",
    "GPS_CONDITIONS",
    "IMU_PRESETS",
    "SUITES",
    "AidingSensor",
    "CompassSpec",
    "DepthSpec",
    "DvlSpec",
    "EstimatorConfig",
    "FilterTuning",
    "GpsSpec",
    "ImuSpec",
    "InsEkf",
    "NavRun",
    "NavState",
    "Navigator",
    "SensorRig",
    "SensorSpecs",
    "estimator_config",
    "register",
    "run_navigation",
]
