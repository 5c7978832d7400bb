"""The estimator inside the closed-loop harness (:func:`wievle_ocp.simulate.simulate`).

With ``estimator = "ekf"`` the harness builds a :class:`HarnessEstimator`: at every IMU
sample instant (the estimator entry's ``imu_hz``, whatever the controller's rate) it runs
the sensors and the EKF on the true states of the last IMU interval
(:class:`wievle_ocp.estimation.navigation.Navigator`), and a controller receives the latest estimate
``x_hat`` instead of the plant state. The run comes back as a :class:`NavSimResult`, a
:class:`~wievle_ocp.results.SimResult` that also carries the estimate, the IMU and aiding
instants, the per-sensor counts and the divergence events (written to ``timeseries.csv`` and
to ``metrics.json``'s section ``"estimator"`` by :mod:`wievle_ocp.run_files`).

This module lives with the harness, not in :mod:`estimation`, so that the estimation
package depends on nothing above the models.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from wievle_ocp.estimation.config import EstimatorConfig
from wievle_ocp.estimation.navigation import Navigator
from wievle_ocp.estimation.sensor_faults import SensorFault
from wievle_ocp.failsafe import NavHealth, SafetyResult
from wievle_ocp.models.dynamics import STATE_NAMES_6DOF
from wievle_ocp.models.params import VehicleParams
from wievle_ocp.results import SimResult


def thrust_rate(result: SimResult) -> np.ndarray:
    """Rate of change of the commanded thrusts |dT_cmd/dt| (n - 1, 4) [N/s].

    The thesis's "erratic thrusters" is a large thrust rate sustained after a GPS glitch;
    its RMS over a window compares runs (``thrust_rate_rms_n_s``).
    """
    return np.abs(np.diff(result.thrust_cmd, axis=0)) / np.diff(result.t)[:, None]


@dataclass(frozen=True, kw_only=True)
class NavSimResult(SafetyResult):
    """A closed-loop run whose controller saw the EKF estimate.

    Attributes
    ----------
    x_hat : (n, 12) array
        Estimate the controller received at each control step (6-DOF order).
    imu_t : (m,) array
        Instants of the IMU samples the filter propagated with [s].
    aiding_t : dict
        Sensor name -> (k,) array of the instants of its measurements [s].
    estimator : dict
        The scenario's estimator entry (kind, imu, suite, gps, seed, ...).
    sensors : dict
        Sensor name -> {"accepted": int, "rejected": int} (suite sensors only).
    divergence : tuple of dict
        Divergence events (t, kind, sensor, factor).
    estimator_time_s : (m,) array
        Wall time of each IMU interval's estimator step (sensors + filter) [s].
    sensor_events : tuple of dict
        Sensor health changes (t, sensor, kind: "non-finite", "frozen", "stale",
        "recovered"; :class:`wievle_ocp.estimation.sensor_faults.SensorMonitor`).
    non_finite : dict
        Sensor -> non-finite readings rejected before the filter.
    sigma : (n, 2) array
        Horizontal and depth position sigma [m] the failsafe saw at each control step
        (:meth:`HarnessEstimator.health`).
    """

    x_hat: np.ndarray
    imu_t: np.ndarray
    aiding_t: dict[str, np.ndarray]
    estimator: dict[str, Any]
    sensors: dict[str, dict[str, int]]
    divergence: tuple[dict[str, Any], ...]
    estimator_time_s: np.ndarray
    sensor_events: tuple[dict[str, Any], ...] = ()
    non_finite: dict[str, int] = field(default_factory=dict)
    sigma: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))

    def columns(self) -> dict[str, np.ndarray]:
        """The SimResult columns plus the estimate (``x_hat``, ``y_hat``, ...) and its
        position sigmas (``sigma_xy_m``, ``sigma_z_m``)."""
        cols = super().columns()
        for i, name in enumerate(STATE_NAMES_6DOF):
            cols[f"{name}_hat"] = self.x_hat[:, i]
        if len(self.sigma) == len(self.t):
            cols["sigma_xy_m"], cols["sigma_z_m"] = self.sigma[:, 0], self.sigma[:, 1]
        return cols


class HarnessEstimator:
    """Sensors + EKF stepped by the harness at the IMU rate.

    Parameters
    ----------
    config : EstimatorConfig
        ``kind`` must be "ekf"; ``imu_hz`` sets the sample interval.
    params : VehicleParams
        The vehicle (for gravity).
    n_samples : int
        Number of IMU intervals in the run.
    x0 : (12,) array
        True initial state.
    faults : sequence of SensorFault, optional
        The scenario's ``[[sensor_fault]]`` entries.

    Attributes
    ----------
    dt : float
        IMU interval [s].
    """

    def __init__(self, config: EstimatorConfig, params: VehicleParams, n_samples: int,
                 x0: np.ndarray, faults: Sequence[SensorFault] = ()) -> None:
        self.config = config
        self.dt = 1.0 / config.imu_hz
        self.navigator = Navigator(config.specs(), self.dt, config.seed,
                                   params.hydrostatics.g_m_s2, x0, faults=faults)
        self._divergence_seen = 0
        self._sigma: list[tuple[float, float]] = []
        self.time_s = np.zeros(n_samples)
        self.imu_t = np.zeros(n_samples)
        self._k = 0
        self._x_prev = np.array(x0, dtype=float)

    def x_hat(self) -> np.ndarray:
        """The current estimate (12,)."""
        return self.navigator.x_hat()

    def health(self) -> NavHealth:
        """The filter's health for the navigation failsafe: position sigmas of the last
        propagated covariance (at most the filter's ``covariance_dt_s`` = 0.2 s old; read, not
        propagated, so that asking does not change the filter), the divergence events since
        the last call and the sensors stale or frozen now."""
        ekf = self.navigator.ekf
        P = ekf.kf.P
        new = ekf.divergence[self._divergence_seen:]
        self._divergence_seen = len(ekf.divergence)
        lost = tuple(name for name, state in self.navigator.monitor.lost.items() if state)
        health = NavHealth(math.sqrt(P[0, 0] + P[1, 1]), math.sqrt(P[2, 2]),
                           tuple(e.sensor for e in new), lost)
        self._sigma.append((health.sigma_xy_m, health.sigma_z_m))
        return health

    def sample(self, t: float, x: np.ndarray) -> None:
        """The IMU sample at time t [s] with the true state x (12,) there: propagate over
        the interval since the last sample and apply the aiding measurements due."""
        tic = time.perf_counter()
        self.navigator.step(self._x_prev, x)
        self.time_s[self._k] = time.perf_counter() - tic
        self.imu_t[self._k] = t
        self._k += 1
        self._x_prev[:] = x

    def result(self, base: SimResult, x_hat: np.ndarray) -> NavSimResult:
        """The run's result with the estimator logs attached (``x_hat``: the estimates
        the controller received, one per control step)."""
        ekf = self.navigator.ekf
        monitor = self.navigator.monitor
        suite = self.config.specs().suite
        return NavSimResult(
            **{f: getattr(base, f) for f in type(base).__dataclass_fields__},
            x_hat=x_hat,
            imu_t=self.imu_t[:self._k].copy(),
            aiding_t={name: np.array(log.t) for name, log in ekf.sensors.items()
                      if name in suite},
            estimator=asdict(self.config),
            sensors={name: {"accepted": log.accepted, "rejected": log.rejected}
                     for name, log in ekf.sensors.items() if name in suite},
            divergence=tuple(asdict(e) for e in ekf.divergence),
            estimator_time_s=self.time_s[:self._k].copy(),
            sensor_events=tuple(asdict(e) for e in monitor.events),
            non_finite=dict(monitor.non_finite),
            sigma=np.array(self._sigma + self._sigma[-1:]).reshape(-1, 2),
        )


def estimator_for(config: EstimatorConfig, params: VehicleParams, duration_s: float,
                  x0: np.ndarray, faults: Sequence[SensorFault] = ()
                  ) -> HarnessEstimator | None:
    """The harness estimator of an estimator entry, or None when the controller sees the
    truth.

    Parameters
    ----------
    config : EstimatorConfig
    params : VehicleParams
        The plant (gravity).
    duration_s : float
        Length of the run [s] (sizes the logs).
    x0 : (12,) array
        True initial state.
    faults : sequence of SensorFault, optional
        Sensor faults (ignored when the controller sees the truth).
    """
    if config.kind == "truth":
        return None
    return HarnessEstimator(config, params, int(round(duration_s * config.imu_hz)) + 1, x0,
                            faults)
