"""Sensors and the EKF on a true trajectory: per step (in the harness) or in one batch.

:class:`Navigator` runs inside the closed-loop harness: after every plant step it samples
the sensors on the two true states around the interval, propagates the filter and applies
the aiding measurements that fall due, so a controller at t_k sees the estimate given all
measurements up to t_k. :func:`run_navigation` does the same on a whole pre-computed
trajectory with the sensors sampled in one vectorised call, for Monte Carlo studies; with the
same seed both give the same measurements (each sensor error has its own random stream).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from wievle_ocp.estimation.ekf import (
    DEFAULT_TUNING,
    N_ERROR,
    DivergenceEvent,
    FilterTuning,
    InsEkf,
    NavState,
    initial_covariance,
    velocity_aided,
)
from wievle_ocp.estimation.sensor_faults import SensorFault, SensorFaultInjector, SensorMonitor
from wievle_ocp.estimation.sensors import SensorRig, SensorSpecs
from wievle_ocp.models.rotations import body_to_ned


def initial_nav(x0: np.ndarray, P0: np.ndarray, rng: np.random.Generator,
                invariant_velocity: bool) -> NavState:
    """Initial estimate: the true state x0 (12,) minus an error drawn from P0's position,
    velocity and attitude blocks, in the filter's error convention (biases start at
    zero; the sensors draw the true ones)."""
    e = np.zeros(N_ERROR)
    e[0:9] = np.sqrt(np.diag(P0)[0:9]) * rng.standard_normal(9)
    return NavState.from_state12(x0, invariant_velocity).subtract(e)


class Navigator:
    """The sensors and the filter of one run, stepped with the harness.

    Parameters
    ----------
    specs : SensorSpecs
        The sensors as they are.
    dt : float
        IMU interval = control interval [s].
    seed : int
    g : float
        Gravity [m/s^2].
    x0 : (12,) array
        True initial state.
    filter_specs : SensorSpecs, optional
        The figures the filter is tuned for (default: ``specs``).
    perturb_initial : bool
        Start from x0 minus an error drawn from P0 (True), or from x0 exactly.
    tuning : FilterTuning, optional
    faults : sequence of SensorFault, optional
        Sensor faults injected into the aiding measurements
        (:mod:`wievle_ocp.estimation.sensor_faults`).

    Attributes
    ----------
    monitor : SensorMonitor
        What was screened out before the filter: non-finite readings (counted), frozen and
        stale sensors (events).
    """

    def __init__(self, specs: SensorSpecs, dt: float, seed: int, g: float, x0: np.ndarray,
                 filter_specs: SensorSpecs | None = None, perturb_initial: bool = True,
                 tuning: FilterTuning = DEFAULT_TUNING,
                 faults: Sequence[SensorFault] = ()) -> None:
        self.rig = SensorRig(specs, dt, seed, g)
        self.injector = SensorFaultInjector(faults, dt, seed) if faults else None
        self.monitor = SensorMonitor(specs)
        fspecs = filter_specs or specs
        P0 = initial_covariance(fspecs, tuning)
        invariant = velocity_aided(fspecs)
        nav0 = (initial_nav(x0, P0, self.rig.init_rng, invariant) if perturb_initial
                else NavState.from_state12(x0, invariant))
        self.ekf = InsEkf(fspecs, nav0, dt, g, tuning)
        self.dt = dt
        self.k = 0
        self._pair = np.empty((2, 12))

    def step(self, x_prev: np.ndarray, x_next: np.ndarray) -> None:
        """Advance over one interval between the true states x_prev and x_next (12,)."""
        self._pair[0], self._pair[1] = x_prev, x_next
        batch = self.rig.sample(self._pair, self.k)
        self.ekf.propagate(batch.dtheta[0].tolist(), batch.dvel[0].tolist())
        self.k += 1
        aiding = batch.aiding if self.injector is None else self.injector.apply(batch.aiding)
        t = self.k * self.dt
        observations = {name: values[0] for name, (idx, values) in aiding.items() if len(idx)}
        if observations:
            observations = self.monitor.screen(t, observations)
        self.monitor.check(t)
        if observations:
            self.ekf.correct(t, observations)

    def x_hat(self) -> np.ndarray:
        """Current estimate as a 6-DOF state (12,)."""
        return self.ekf.state12()


@dataclass(frozen=True)
class NavRun:
    """Logs of one navigation run, sampled every ``log_every`` IMU samples.

    Attributes
    ----------
    t : (L,) array
        Log times [s].
    error : (L, 17) array
        Truth minus estimate in the error-state convention of :mod:`wievle_ocp.estimation.ekf`.
    sigma : (L, 17) array
        Square roots of the diagonal of P.
    nees : (L,) array
        e^T P^-1 e (17 degrees of freedom when consistent).
    sensors : dict
        Sensor name -> {"accepted", "rejected", "t", "nis", "ok"} (arrays).
    divergence : tuple of DivergenceEvent
    repairs : int
        Covariance eigenvalue repairs.
    screened : dict
        With sensor faults: ``non_finite`` (sensor -> readings rejected before the filter)
        and ``events`` (:class:`~wievle_ocp.estimation.sensor_faults.SensorEvent`); else empty.
    """

    t: np.ndarray
    error: np.ndarray
    sigma: np.ndarray
    nees: np.ndarray
    sensors: dict[str, dict]
    divergence: tuple[DivergenceEvent, ...]
    repairs: int
    screened: dict = field(default_factory=dict)


def run_navigation(states: np.ndarray, dt: float, specs: SensorSpecs, seed: int, g: float,
                   log_every: int = 100, filter_specs: SensorSpecs | None = None,
                   perturb_initial: bool = True, tuning: FilterTuning = DEFAULT_TUNING,
                   faults: Sequence[SensorFault] = ()) -> NavRun:
    """Sensors and filter over a whole true trajectory.

    Parameters
    ----------
    states : (n + 1, 12) array
        True 6-DOF states at the IMU sample times (e.g. a harness run's ``x``).
    dt : float
        IMU interval [s].
    specs, seed, g, filter_specs, perturb_initial, tuning, faults
        As for :class:`Navigator`; with faults, the readings are screened by a
        :class:`~wievle_ocp.estimation.sensor_faults.SensorMonitor` (its counts in
        ``NavRun.screened``).
    log_every : int
        Log every this many IMU samples (100: 1 Hz at 100 Hz).

    Returns
    -------
    NavRun
    """
    rig = SensorRig(specs, dt, seed, g)
    batch = rig.sample(states, 0)
    aiding = batch.aiding
    monitor = None
    if faults:
        aiding = SensorFaultInjector(faults, dt, seed).apply(aiding)
        monitor = SensorMonitor(specs)
    fspecs = filter_specs or specs
    P0 = initial_covariance(fspecs, tuning)
    invariant = velocity_aided(fspecs)
    nav0 = (initial_nav(states[0], P0, rig.init_rng, invariant) if perturb_initial
            else NavState.from_state12(states[0], invariant))
    ekf = InsEkf(fspecs, nav0, dt, g, tuning)

    events: dict[int, dict[str, np.ndarray]] = {}
    for name, (idx, values) in aiding.items():
        for k, value in zip(idx.tolist(), values, strict=True):
            events.setdefault(k, {})[name] = value

    n = len(states) - 1
    log_k = np.arange(0, n + 1, log_every)
    R_true = body_to_ned(states[log_k, 3], states[log_k, 4], states[log_k, 5])
    v_true = np.einsum("nij,nj->ni", R_true, states[log_k, 6:9])
    bias_g = np.vstack([batch.bias_gyro, rig.imu.bias_gyro])
    bias_a = np.vstack([batch.bias_accel, rig.imu.bias_accel])
    error = np.empty((len(log_k), N_ERROR))
    sigma = np.empty((len(log_k), N_ERROR))
    nees = np.empty(len(log_k))

    def log(i: int, k: int) -> None:
        truth = NavState(states[k, 0:3], v_true[i], R_true[i], bias_a[k], bias_g[k],
                         rig.sensors["depth"].offset, rig.sensors["compass"].bias)
        P = ekf.P
        e = truth.minus(ekf.nav)
        error[i] = e
        sigma[i] = np.sqrt(np.diag(P))
        nees[i] = e @ np.linalg.solve(P, e)

    log(0, 0)
    dtheta, dvel = batch.dtheta.tolist(), batch.dvel.tolist()
    propagate, correct = ekf.propagate, ekf.correct
    i = 1
    for k in range(n):
        propagate(dtheta[k], dvel[k])
        j = k + 1
        observations = events.get(j)
        if monitor is not None:
            if observations is not None:
                observations = monitor.screen(j * dt, observations) or None
            monitor.check(j * dt)
        if observations is not None:
            correct(j * dt, observations)
        if j % log_every == 0:
            log(i, j)
            i += 1
    sensors = {name: {"accepted": s.accepted, "rejected": s.rejected, "t": np.array(s.t),
                      "nis": np.array(s.nis), "ok": np.array(s.ok, dtype=bool)}
               for name, s in ekf.sensors.items()}
    screened = {} if monitor is None else {"non_finite": dict(monitor.non_finite),
                                           "events": tuple(monitor.events)}
    return NavRun(log_k * dt, error, sigma, nees, sensors, tuple(ekf.divergence), ekf.repairs,
                  screened)
