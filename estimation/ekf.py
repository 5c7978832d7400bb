"""INS-style extended Kalman filter of the WIEVLE, on ``filterpy.kalman.ExtendedKalmanFilter``.

Structure (Groves 2013, *Principles of GNSS, Inertial, and Multisensor Integrated Navigation
Systems*, 2nd ed., ch. 14, closed-loop INS/aiding integration; Farrell 2008 ch. 11; Fossen
2021 §13.3 "aided INS")::

    IMU increments --> strapdown mechanisation (nominal p, v, R, biases) at the IMU rate
                   --> error-state covariance propagation (Phi, Q) at <= 5 Hz
    depth / DVL / compass / GPS --> NIS gate --> EKF update of the error state
                   --> inject the error into the nominal state, reset the error to zero

**Error state, not total state.** The attitude error is a 3-vector (a small rotation) while
the attitude lives on SO(3): a total-state filter on Euler angles carries their singularity
at theta = +-90 deg and Jacobians that swing with the attitude, one on a quaternion a
redundant, singular 4 x 4 covariance block. The nominal state is propagated by the exact
nonlinear strapdown equations at the full IMU rate while the error evolves slowly (driven
by biases and noise), so its linearisation is accurate and its covariance may be propagated
at a lower rate than the mechanisation (Groves 2013 §14.2.7) - which is what makes a
20-run Monte Carlo affordable in pure Python. After every update the error is fed back and
reset to zero, so the linearisation point stays on the best estimate (closed-loop
correction, Groves 2013 §14.1.1).

In filterpy terms the filter's ``x`` *is* the error state: zero before every update, ``Hx``
returns the prediction of the nominal state, ``update`` computes the correction (Joseph
form), the correction is injected and ``x`` reset; ``predict`` is called with ``F = Phi``
and ``Q`` accumulated over the IMU samples (with x = 0 it only moves P). filterpy has no
gating, so the innovation, S and NIS of every sensor are computed here first and only the
accepted rows reach ``update``.

**The error definition** (17 states; truth = estimate "plus" error, :meth:`NavState.inject`)::

    dp   (0:3)    p = p_hat + dp                          NED position [m]
    dv   (3:6)    v = E v_hat + dv          (with a DVL)  NED velocity [m/s]
                  v = v_hat + dv            (without)
    dth  (6:9)    R = E R_hat,  E = Exp([dth_x, dth_y, 0]) Rz(dth_z)
                                                          tilt and heading error in {E} [rad]
    dba  (9:12)   ba = ba_hat + R^T dba                   accelerometer bias error in {E} [m/s^2]
    dbg  (12:15)  bg = bg_hat + R^T dbg                   gyro bias error in {E} [rad/s]
    dbd  (15)     depth-sensor offset [m]
    dbc  (16)     compass bias [rad]

With a DVL the velocity error is the right-invariant one of the SE_2(3) "invariant EKF"
(Barrau and Bonnabel, IEEE TAC 62(4), 2017): the velocity is compared after rotating the
estimate by the attitude error. With the additive dv = v - v_hat the DVL Jacobian
``R^T [v_hat x]`` on the attitude depends on the estimate, the underwater unobservable
direction (a common rotation of heading and velocity, absorbed by the compass bias) moves
with every correction, and the EKF gains information it does not have (Huang, Mourikis and
Roumeliotis, IJRR 29(5), 2010): measured on the 10 min survey, the compass-bias NEES grew
to 3.5 times its expected value. With the invariant dv the DVL does not see the attitude
error (H = R_hat^T on dv), depth and GPS see only dp, and the unobservable subspace
{horizontal translation, heading + compass bias} no longer depends on the estimate; the
survey's NEES stays in its band. Without velocity aiding the horizontal velocity estimate
drifts by metres per second, and then it is the invariant form that couples the tilt into
the depth channel through ``[v_hat x]`` (measured: vertical-velocity NEES three times its
value within 5 s at rest); the additive form keeps the vertical channel on its own, so
it is used there (:func:`velocity_aided` chooses). The position error stays additive in
both: a right-invariant position error would make the depth and GPS Jacobians depend on
p_hat (tried: tilt NEES 5-8 within 10 s at the surface). The error-state reset is the
identity (the invariant filter's first-order convention).

**Tilt apart from heading, biases in {E}.** The horizontal specific-force error, which the
DVL holds near zero, is exactly ``(E - I) f_hat_n - dba`` with the biases as defined above
(``f_n = R (f_m - ba) = E R_hat (f_m - ba_hat) - R (ba - ba_hat)``); with f_hat_n ~ -g and
the heading applied before the tilt, E g = Exp(tilt) g, so it is linear in the tilt to
third order and does not involve the heading at all: tilt and accelerometer bias share one
linear constraint, whatever the heading error. With ``E = Exp(dth)`` and a body-frame bias
error, the constraint picks up second-order terms (heading error x bias error, heading
error x tilt error x g, ~1e-3 m/s^2 for the `mems` IMU with the 3 deg unobservable compass
bias) that the EKF cannot represent; measured over 10 min of DVL-aided station keeping
(20 runs), NEES was inside its band 77 % of the time (mean 21.3 against 17) and is 99 %
(mean 17.7) with this definition. To first order E = I + [dth x] and the two definitions
are the same; the bias errors are carried by the body, so over an interval they turn with
R_hat(t) R_hat(t0)^T, and the transition below is the body-frame one in these coordinates.

Error dynamics (flat, non-rotating NED as in the plant; Groves 2013 eq. 14.48 without the
earth-rate and transport-rate terms; g = [0, 0, g] in NED, f_n = R_hat (f_m - ba_hat))::

    invariant dv:   dp' = dv - [v_hat x] dth
                    dv' = [g x] dth - R_hat dba - [v_hat x] R_hat dbg
                          - R_hat n_a - [v_hat x] R_hat n_g
    additive dv:    dp' = dv
                    dv' = -[f_n x] dth - R_hat dba - R_hat n_a
    both:           dth' = -R_hat dbg - R_hat n_g
                    dba' = w_a,  dbg' = w_g,  dbd' = 0,  dbc' = 0

(the bias terms written for body-frame bias errors; :meth:`InsEkf.transition` turns them
into {E}: Phi = S1 Phi_body S0^T with S = diag(I, I, I, R_hat, R_hat, 1, 1) at the ends
of the interval). The depth offset and compass bias are constants the filter carries so
that their uncertainty shows in its covariance (without GPS and motion they are
unobservable and keep their prior, which is the honest answer). The matrix A of these
equations has A^4 = 0, so over a covariance interval T the transition
Phi = I + A T + A^2 T^2/2 + A^3 T^3/6 is exact for constant A; ``int R_hat dt`` and
``int f_n dt`` are summed over the IMU samples, v_hat is taken at the interval's mid-point.
Q = (Phi Q_c Phi^T + Q_c) T / 2 (trapezoidal rule on Groves 2013 eq. 3.44); the IMU noises
are isotropic, so R_hat drops out of Q_c.

**Gating and divergence.** Every measurement is gated on its NIS against the 99 %
chi-square quantile of its dimension (angle innovations wrapped first); rejections are
counted per sensor. A run of rejections of one sensor is taken as the filter's divergence,
not the sensor's, when it is a persistent error (four in a row whose innovations agree with
each other) or sustained (eight in a row of any kind), which a 10 % outlier rate does not
produce with appreciable probability (:class:`FilterTuning`): P is inflated until the
innovation is plausible and the event reported (:class:`DivergenceEvent`); the reading
that ended the run is not applied, the next one is gated on the inflated P. P is kept
symmetric positive definite (Joseph form in filterpy, symmetrised after every epoch,
eigenvalues floored if a Cholesky fails); a non-finite update is discarded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter
from scipy.special import gammaincinv

from wievle_ocp.estimation.aiding import BODY_VELOCITY
from wievle_ocp.estimation.error_state import BA_, BC_, BD_, BG_, N_ERROR, P_, TH_, V_
from wievle_ocp.estimation.geometry import (
    rot_to_euler,
    rot_to_quat,
    tilt_heading_exp,
    tilt_heading_log,
)
from wievle_ocp.estimation.sensors import SensorSpecs
from wievle_ocp.models.rotations import body_to_ned, skew, wrap_angle

_I3 = np.eye(3)


# --------------------------------------------------------------------------- nav state

@dataclass
class NavState:
    """A navigation solution (or the truth expressed the same way).

    Attributes
    ----------
    p, v : (3,) arrays
        NED position [m] and velocity [m/s].
    R : (3, 3) array
        R_b^n.
    ba, bg : (3,) arrays
        Accelerometer [m/s^2] and gyro [rad/s] biases.
    bd, bc : float
        Depth-sensor offset [m] and compass bias [rad].
    invariant_velocity : bool
        How velocity errors about this state are expressed: v = E(dth) v_hat + dv
        (True, right-invariant) or v = v_hat + dv (False, additive); module docstring.
    """

    p: np.ndarray
    v: np.ndarray
    R: np.ndarray
    ba: np.ndarray = field(default_factory=lambda: np.zeros(3))
    bg: np.ndarray = field(default_factory=lambda: np.zeros(3))
    bd: float = 0.0
    bc: float = 0.0
    invariant_velocity: bool = True

    def inject(self, dx: np.ndarray) -> NavState:
        """This state "plus" an error-state vector dx (17,) (module docstring).

        R = E(dth) R_hat with E the tilt-after-heading map (:func:`tilt_heading_exp`),
        v = E v_hat + dv (or v_hat + dv), p = p_hat + dp; the bias errors are NED vectors
        seen through the new attitude: ba = ba_hat + R^T dba, bg = bg_hat + R^T dbg.
        """
        dx = np.asarray(dx, dtype=float).ravel()
        E = tilt_heading_exp(dx[TH_])
        R = E @ self.R
        v = E @ self.v if self.invariant_velocity else self.v
        return NavState(self.p + dx[P_], v + dx[V_], R, self.ba + R.T @ dx[BA_],
                        self.bg + R.T @ dx[BG_], self.bd + dx[BD_], self.bc + dx[BC_],
                        self.invariant_velocity)

    def subtract(self, dx: np.ndarray) -> NavState:
        """The state whose :meth:`inject` of dx gives this one (the exact inverse)."""
        dx = np.asarray(dx, dtype=float).ravel()
        Et = tilt_heading_exp(dx[TH_]).T
        v = self.v - dx[V_]
        Rt = self.R.T
        return NavState(self.p - dx[P_], Et @ v if self.invariant_velocity else v, Et @ self.R,
                        self.ba - Rt @ dx[BA_], self.bg - Rt @ dx[BG_], self.bd - dx[BD_],
                        self.bc - dx[BC_], self.invariant_velocity)

    def minus(self, other: NavState) -> np.ndarray:
        """Error-state vector dx (17,) with ``self = other.inject(dx)`` (other's convention)."""
        dx = np.empty(N_ERROR)
        E = self.R @ other.R.T
        dx[TH_] = tilt_heading_log(E)
        dx[P_] = self.p - other.p
        dx[V_] = self.v - (E @ other.v if other.invariant_velocity else other.v)
        dx[BA_], dx[BG_] = self.R @ (self.ba - other.ba), self.R @ (self.bg - other.bg)
        dx[BD_], dx[BC_] = self.bd - other.bd, self.bc - other.bc
        return dx

    @classmethod
    def from_state12(cls, x: np.ndarray, invariant_velocity: bool = True) -> NavState:
        """From a 6-DOF state [x, y, z, phi, theta, psi, u, v, w, p, q, r] (biases zero)."""
        R = body_to_ned(x[3], x[4], x[5])
        return cls(np.array(x[0:3], dtype=float), R @ np.asarray(x[6:9], dtype=float), R,
                   invariant_velocity=invariant_velocity)


def velocity_aided(specs: SensorSpecs) -> bool:
    """Whether a suite measures a body velocity (the DVL): selects the velocity error form."""
    return any(set(specs.sensor(name).observes) & set(BODY_VELOCITY) for name in specs.suite)


# --------------------------------------------------------------------------- tuning

@dataclass(frozen=True)
class FilterTuning:
    """Choices of the filter that are not sensor figures.

    Attributes
    ----------
    gate_probability : float
        NIS gate: chi-square quantile per measurement dimension (0.99).
    covariance_dt_s : float
        Longest interval between covariance propagations without measurements [s] (it
        may be exceeded by one IMU interval).
    divergence_count : int
        This many consecutive rejections of one sensor *that agree with each other* mean
        the filter, not the sensor, is wrong (its covariance too small for a persistent
        error, e.g. after an initial error in the tail of P0, a long outage, or a step
        in the sensor): the covariance is inflated (fading memory, Simon 2006 §7.4) and
        the event reported. Agree: each rejected innovation's difference from the previous
        rejected one passes the gate on the sum of their covariances,
        (y_k - y_k-1)^T (S_k + S_k-1)^-1 (y_k - y_k-1) <= chi2(gate_probability, m); an
        error the filter carries shows the same innovation at every sample, independent
        outliers do not. A GPS jump or a DVL spike is a single sample. With a fraction
        p = 0.1 of readings outliers of random sign (1-D) or direction (DVL), four in a
        row start at a sample with probability p^4 = 1e-4; they agree with probability
        (1/2)^3 for a 1-D sensor and outlier sizes that do not vary (the worst case:
        1.25e-5 a sample, 0.07 false alarms in a 10 min mission with depth and compass at
        5 Hz), and for the DVL's 3-D directions only when the jumps point the same way to
        within the noise (negligible). Without outliers, false alarms are rarer than a
        run of outliers but not the 1e-8 of four independent 1 % draws: once a
        measurement is rejected, the next innovation still carries the same error.
        Measured in `wievle study ekf`: 2 recoveries in 240 DVL-aided runs, both one
        transit seed where a 3.7-sigma excursion of the vertical velocity error got four
        depth samples rejected; the inflation is conservative.
    sustained_count : int
        This many consecutive rejections of one sensor, whether they agree or not, are a
        divergence too (a filter whose error grows faster than its innovations' spread).
        With 10 % outliers and the gate's 1 % false rejections a reading is rejected with
        probability q = 0.1 + 0.9 x 0.01 = 0.109, and eight in a row start at a sample
        with probability (1 - q) q^8 = 1.8e-8: 1.6e-4 false alarms in a 10 min mission
        with three sensors at 5 Hz. Before these two rules (four rejections of any kind,
        and the reading that ended the run applied through the inflated P), 10 %
        outliers gave a false recovery in 19 of 100 two-minute DVL-aided runs: a 0.5 m/s
        DVL or 1 m depth outlier applied with P inflated 2^16 times put a 40-sigma error
        into the depth / depth-offset split, which nothing observes afterwards, and the
        NEES left its band for the rest of the run.
    recovery_cap_sigmas : float
        A recovery inflates all of P, but no state's standard deviation beyond this many
        times its initial one (or its value before the recovery, if larger); the
        horizontal position is not capped (any error is possible after an outage).
        Without the cap one recovery for a 5 m position error on a filter 100 times too
        sure of itself (P scaled by 1e-4) inflated the attitude to radians, the next
        measurements were then linearised far outside the EKF's validity and P grew
        to 1e94 within 6 s.
    position_z_sigma_m, velocity_sigma_m_s, tilt_sigma_rad, yaw_sigma_rad : float
        Initial 1-sigma errors of the depth, velocity, roll/pitch and yaw (a coarse
        alignment at the surface: levelling on the accelerometers, heading from the
        compass); the horizontal position starts at the GPS noise.
    """

    gate_probability: float = 0.99
    covariance_dt_s: float = 0.2
    divergence_count: int = 4
    sustained_count: int = 8
    recovery_cap_sigmas: float = 10.0
    position_z_sigma_m: float = 0.05
    velocity_sigma_m_s: float = 0.05
    tilt_sigma_rad: float = math.radians(0.5)
    yaw_sigma_rad: float = math.radians(5.0)

    def __post_init__(self) -> None:
        if not 0.0 < self.gate_probability < 1.0:
            raise ValueError(f"gate_probability: must be in (0, 1), got {self.gate_probability}")
        for name in ("divergence_count", "sustained_count"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name}: must be an integer >= 1, got {value!r}")
        for name in ("covariance_dt_s", "recovery_cap_sigmas", "position_z_sigma_m",
                     "velocity_sigma_m_s", "tilt_sigma_rad", "yaw_sigma_rad"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)}")


DEFAULT_TUNING = FilterTuning()


def chi2_quantile(probability: float, dof: int) -> float:
    """Quantile of the chi-square distribution: 2 P^-1(dof / 2, probability)."""
    return float(2.0 * gammaincinv(0.5 * dof, probability))


def initial_covariance(specs: SensorSpecs, tuning: FilterTuning = DEFAULT_TUNING
                       ) -> np.ndarray:
    """Diagonal P0 (17, 17): alignment errors (tuning) and the sensors' turn-on errors."""
    floor = 1e-12
    imu = specs.imu
    sig = np.array(
        [specs.gps.noise_m] * 2 + [tuning.position_z_sigma_m]
        + [tuning.velocity_sigma_m_s] * 3
        + [tuning.tilt_sigma_rad] * 2 + [tuning.yaw_sigma_rad]
        + [imu.accel_turn_on_bias] * 3 + [imu.gyro_turn_on_bias] * 3
        + [specs.depth.offset_m, specs.compass.bias_rad])
    return np.diag(np.maximum(sig**2, floor))


# --------------------------------------------------------------------------- filter

@dataclass(frozen=True)
class DivergenceEvent:
    """A detected divergence and what was done about it.

    Attributes
    ----------
    t : float
        Time [s].
    kind : {"rejection-run", "non-finite"}
        A run of rejections (``FilterTuning.divergence_count`` that agree, or
        ``sustained_count`` of any kind; the covariance was inflated), or an update
        that gave a non-finite correction or covariance (it was discarded and the prior
        covariance restored, inflated).
    sensor : str
        The sensor, or "update".
    factor : float
        Factor the covariance was multiplied by.
    """

    t: float
    kind: str
    sensor: str
    factor: float


@dataclass
class SensorLog:
    """Per-sensor bookkeeping: accepted and rejected counts and every NIS.

    Attributes
    ----------
    accepted, rejected : int
    non_finite : int
        Measurements refused for a NaN or infinite value (not gated, not logged as a NIS,
        not counted towards a divergence).
    t, nis : lists of float
        Time [s] and NIS of every measurement (accepted or not).
    ok : list of bool
        Whether each measurement passed the gate (or was accepted after a recovery).
    """

    accepted: int = 0
    rejected: int = 0
    non_finite: int = 0
    t: list[float] = field(default_factory=list)
    nis: list[float] = field(default_factory=list)
    ok: list[bool] = field(default_factory=list)


def _quat_exp(rx: float, ry: float, rz: float) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z) of the rotation vector r [rad]."""
    a2 = rx * rx + ry * ry + rz * rz
    if a2 < 1e-12:
        w, s = 1.0 - a2 / 8.0, 0.5 - a2 / 48.0
    else:
        a = math.sqrt(a2)
        w, s = math.cos(0.5 * a), math.sin(0.5 * a) / a
    return w, s * rx, s * ry, s * rz


def _quat_mul(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float, float]:
    """Hamilton product a b (R(a b) = R(a) R(b))."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def _quat_rotate(q: tuple[float, ...], v: tuple[float, ...]) -> tuple[float, float, float]:
    """R(q) v: v + 2 w (u x v) + 2 u x (u x v), u the vector part."""
    w, x, y, z = q
    vx, vy, vz = v
    tx, ty, tz = 2.0 * (y * vz - z * vy), 2.0 * (z * vx - x * vz), 2.0 * (x * vy - y * vx)
    return (vx + w * tx + y * tz - z * ty, vy + w * ty + z * tx - x * tz,
            vz + w * tz + x * ty - y * tx)


def _quat_matrix(q: tuple[float, ...]) -> np.ndarray:
    """R(q) (3, 3) of one unit quaternion (w, x, y, z) (Groves 2013 eq. 2.34), unvectorised."""
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


@dataclass
class _RejectionRun:
    """The current run of rejections of one sensor: its length, how many of its last
    rejections agree with each other, and the last rejected innovation and its S."""

    length: int = 0
    agreeing: int = 0
    y: np.ndarray | None = None
    S: np.ndarray | None = None

    def reset(self) -> None:
        """No run (after an accepted reading or a recovery)."""
        self.length = self.agreeing = 0
        self.y = self.S = None


def _block_diag(blocks: list[np.ndarray]) -> np.ndarray:
    """Block-diagonal matrix of square blocks."""
    n = sum(len(b) for b in blocks)
    out = np.zeros((n, n))
    i = 0
    for b in blocks:
        out[i:i + len(b), i:i + len(b)] = b
        i += len(b)
    return out


class InsEkf:
    """Error-state INS/EKF (module docstring) on filterpy's ExtendedKalmanFilter.

    Parameters
    ----------
    specs : SensorSpecs
        The sensor figures the filter is tuned for (Q from the IMU, R from the aiding
        sensors, P0 from the turn-on errors).
    nav0 : NavState
        Initial estimate (biases normally zero).
    dt : float
        IMU sample interval [s].
    g : float
        Gravity [m/s^2].
    tuning : FilterTuning, optional
    invariant_velocity : bool, optional
        Velocity error form (module docstring); default :func:`velocity_aided`: the
        right-invariant form with a DVL, the additive one without.

    Attributes
    ----------
    kf : filterpy.kalman.ExtendedKalmanFilter
        Its ``x`` is the error state (zero between updates), ``P`` the covariance.
    aiding : dict
        Sensor name -> its :class:`~wievle_ocp.estimation.aiding.AidingSensor` (``specs.aiding``):
        the measurement model, noise and dimension the filter gates and fuses it with.
    sensors : dict of SensorLog
        Accepted / rejected counts and NIS per sensor.
    divergence : list of DivergenceEvent
    repairs : int
        Times the covariance was not positive definite and its eigenvalues were floored.
    t : float
        Time of the nominal state [s] (dt per :meth:`propagate`).
    """

    def __init__(self, specs: SensorSpecs, nav0: NavState, dt: float, g: float,
                 tuning: FilterTuning = DEFAULT_TUNING,
                 invariant_velocity: bool | None = None) -> None:
        if not dt > 0.0:
            raise ValueError(f"dt: must be > 0 s, got {dt}")
        self.dt, self.g, self.tuning = dt, g, tuning
        self.invariant_velocity = (velocity_aided(specs) if invariant_velocity is None
                                   else invariant_velocity)
        self.kf = ExtendedKalmanFilter(dim_x=N_ERROR, dim_z=1)
        self.kf.x = np.zeros((N_ERROR, 1))
        self.kf.P = initial_covariance(specs, tuning)
        self._variance_cap = tuning.recovery_cap_sigmas**2 * np.diag(self.kf.P)
        self._variance_cap[0:2] = np.inf
        self.aiding = {s.name: s for s in specs.aiding}
        self.R_meas = {name: s.noise_covariance() for name, s in self.aiding.items()}
        self._gate = {m: chi2_quantile(tuning.gate_probability, m)
                      for m in sorted({s.dim for s in specs.aiding})}
        imu = specs.imu
        self._accel_psd = imu.accel_noise_density**2
        self._gyro_psd = imu.gyro_noise_density**2
        self._skew_g = skew(np.array([0.0, 0.0, g]))
        self._qc_base = np.zeros((N_ERROR, N_ERROR))
        self._qc_base[V_, V_] = self._accel_psd * _I3
        self._qc_base[TH_, TH_] = self._gyro_psd * _I3
        self._qc_base[BA_, BA_] = imu.accel_bias_walk**2 * _I3
        self._qc_base[BG_, BG_] = imu.gyro_bias_walk**2 * _I3
        self.sensors = {name: SensorLog() for name in self.aiding}
        self.divergence: list[DivergenceEvent] = []
        self.repairs = 0
        self._runs = {name: _RejectionRun() for name in self.aiding}
        self.t = 0.0
        self._omega = (0.0, 0.0, 0.0)
        self._acc_t = 0.0
        self.set_nav(nav0)

    # ----------------------------------------------------------------- nominal state
    def set_nav(self, nav: NavState) -> None:
        """Replace the nominal state (the covariance is kept, propagated to now first)."""
        self._propagate_covariance()
        self._q = tuple(rot_to_quat(nav.R).tolist())
        self._p = tuple(float(c) for c in nav.p)
        self._v = tuple(float(c) for c in nav.v)
        self._ba = tuple(float(c) for c in nav.ba)
        self._bg = tuple(float(c) for c in nav.bg)
        self._bd, self._bc = float(nav.bd), float(nav.bc)
        self._reset_accumulators()     # the next interval starts at this attitude

    @property
    def nav(self) -> NavState:
        """The current nominal state (a copy)."""
        R = _quat_matrix(self._q)
        return NavState(np.array(self._p), np.array(self._v), R, np.array(self._ba),
                        np.array(self._bg), self._bd, self._bc, self.invariant_velocity)

    def _inject(self, dx: list[float]) -> None:
        """Fold an error-state correction into the nominal state (= NavState.inject)."""
        tw, tx, ty, _ = _quat_exp(dx[6], dx[7], 0.0)
        half = 0.5 * dx[8]
        E = _quat_mul((tw, tx, ty, 0.0), (math.cos(half), 0.0, 0.0, math.sin(half)))
        q = _quat_mul(E, self._q)
        norm = 1.0 / math.sqrt(sum(c * c for c in q))
        self._q = tuple(c * norm for c in q)
        vx, vy, vz = _quat_rotate(E, self._v) if self.invariant_velocity else self._v
        self._v = (vx + dx[3], vy + dx[4], vz + dx[5])
        px, py, pz = self._p
        self._p = (px + dx[0], py + dx[1], pz + dx[2])
        # NED bias errors to the body frame through the corrected attitude: R^T d = q* d q.
        w, x, y, z = self._q
        conj = (w, -x, -y, -z)
        self._ba = tuple(b + d for b, d in zip(self._ba, _quat_rotate(conj, dx[9:12]),
                                                strict=True))
        self._bg = tuple(b + d for b, d in zip(self._bg, _quat_rotate(conj, dx[12:15]),
                                                strict=True))
        self._bd += dx[BD_]
        self._bc += dx[BC_]
        self._v0 = self._v
        self._q0 = self._q

    @property
    def P(self) -> np.ndarray:
        """Error covariance (17, 17), propagated to the current time."""
        self._propagate_covariance()
        return self.kf.P

    def state12(self) -> np.ndarray:
        """Estimate as a 6-DOF state [x, y, z, phi, theta, psi, u, v, w, p, q, r] (12,).

        Body velocity R^T v; body rates are the last bias-corrected gyro increment / dt.
        """
        nav = self.nav
        return np.concatenate([nav.p, rot_to_euler(nav.R), nav.R.T @ nav.v, self._omega])

    # ----------------------------------------------------------------- prediction
    def _reset_accumulators(self) -> None:
        self._v0 = self._v      # nominal velocity and attitude at the start of the interval
        self._q0 = self._q
        self._acc_t = 0.0
        self._acc_R = [0.0] * 9   # sum of R_mid dt
        self._acc_f = [0.0] * 3   # sum of R_mid (dvel - ba dt): the NED specific-force increment

    def propagate(self, dtheta: list[float], dvel: list[float]) -> None:
        """Strapdown mechanisation over one IMU interval (Groves 2013 §5.5, flat earth).

        q_mid = q Exp(w / 2), q+ = q_mid Exp(w / 2) with w = dtheta - bg dt;
        v+ = v + R(q_mid) (dvel - ba dt) + g dt; p+ = p + (v + v+) dt / 2.

        Parameters
        ----------
        dtheta, dvel : sequences of 3 floats
            Measured increments [rad, m/s].
        """
        dt = self.dt
        bgx, bgy, bgz = self._bg
        bax, bay, baz = self._ba
        wx, wy, wz = dtheta[0] - bgx * dt, dtheta[1] - bgy * dt, dtheta[2] - bgz * dt
        ax, ay, az = dvel[0] - bax * dt, dvel[1] - bay * dt, dvel[2] - baz * dt
        # e = quaternion of the half rotation w / 2: (cos(|w| / 4), sin(|w| / 4) w / |w|).
        ew, ex, ey, ez = _quat_exp(0.5 * wx, 0.5 * wy, 0.5 * wz)
        qw, qx, qy, qz = self._q
        mw = qw * ew - qx * ex - qy * ey - qz * ez
        mx = qw * ex + qx * ew + qy * ez - qz * ey
        my = qw * ey - qx * ez + qy * ew + qz * ex
        mz = qw * ez + qx * ey - qy * ex + qz * ew
        nw = mw * ew - mx * ex - my * ey - mz * ez
        nx = mw * ex + mx * ew + my * ez - mz * ey
        ny = mw * ey - mx * ez + my * ew + mz * ex
        nz = mw * ez + mx * ey - my * ex + mz * ew
        norm = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
        self._q = (nw * norm, nx * norm, ny * norm, nz * norm)
        r00, r01, r02 = (1 - 2 * (my * my + mz * mz), 2 * (mx * my - mw * mz),
                         2 * (mx * mz + mw * my))
        r10, r11, r12 = (2 * (mx * my + mw * mz), 1 - 2 * (mx * mx + mz * mz),
                         2 * (my * mz - mw * mx))
        r20, r21, r22 = (2 * (mx * mz - mw * my), 2 * (my * mz + mw * mx),
                         1 - 2 * (mx * mx + my * my))
        fx = r00 * ax + r01 * ay + r02 * az
        fy = r10 * ax + r11 * ay + r12 * az
        fz = r20 * ax + r21 * ay + r22 * az
        vx0, vy0, vz0 = self._v
        vx, vy, vz = vx0 + fx, vy0 + fy, vz0 + fz + self.g * dt
        px, py, pz = self._p
        h = 0.5 * dt
        self._p = (px + (vx0 + vx) * h, py + (vy0 + vy) * h, pz + (vz0 + vz) * h)
        self._v = (vx, vy, vz)
        self._omega = (wx / dt, wy / dt, wz / dt)
        acc = self._acc_f
        acc[0] += fx
        acc[1] += fy
        acc[2] += fz
        acc = self._acc_R
        acc[0] += r00 * dt
        acc[1] += r01 * dt
        acc[2] += r02 * dt
        acc[3] += r10 * dt
        acc[4] += r11 * dt
        acc[5] += r12 * dt
        acc[6] += r20 * dt
        acc[7] += r21 * dt
        acc[8] += r22 * dt
        self._acc_t += dt
        self.t += dt
        # Measurements due now flush the covariance themselves (:meth:`correct`); without
        # any, propagate it once the interval exceeds covariance_dt_s.
        if self._acc_t > self.tuning.covariance_dt_s + 0.5 * dt:
            self._propagate_covariance()
            self._condition()

    def transition(self) -> tuple[np.ndarray, np.ndarray]:
        """Phi and Q (17, 17) of the samples accumulated since the last propagation.

        Error dynamics in the module docstring. ``C = int R_hat dt`` and, for the additive
        form, ``F = [int f_n dt x]`` are summed over the IMU samples; the invariant form's
        v_hat is taken at the interval's mid-point (the mean of its ends). The bias columns
        and rows are then turned into {E} with R_hat at the two ends of the interval.
        """
        T = self._acc_t
        C = np.array(self._acc_R).reshape(3, 3)
        Phi = np.eye(N_ERROR)
        Qc = self._qc_base.copy()
        Phi[P_, V_] = T * _I3
        Phi[P_, BA_] = -0.5 * T * C
        Phi[V_, BA_] = -C
        Phi[TH_, BG_] = -C
        if self.invariant_velocity:
            vx, vy, vz = ((a + b) * 0.5 for a, b in zip(self._v0, self._v, strict=True))
            Sv = np.array([[0.0, -vz, vy], [vz, 0.0, -vx], [-vy, vx, 0.0]])
            g = self.g
            SgC = np.zeros((3, 3))              # [g x] C, [g x] = g [[0,-1,0],[1,0,0],0]
            SgC[0], SgC[1] = -g * C[1], g * C[0]
            Phi[P_, TH_] = -T * Sv + 0.5 * T * T * self._skew_g
            Phi[P_, BG_] = -T * T / 6.0 * SgC
            Phi[V_, TH_] = T * self._skew_g
            Phi[V_, BG_] = -(Sv @ C) - 0.5 * T * SgC
            # -R_hat n_g drives dth, and -[v x] R_hat n_g the invariant dv.
            Qc[V_, V_] += self._gyro_psd * (Sv @ Sv.T)
            Qc[V_, TH_] = self._gyro_psd * Sv
            Qc[TH_, V_] = -self._gyro_psd * Sv
        else:
            fx, fy, fz = self._acc_f
            F = np.array([[0.0, -fz, fy], [fz, 0.0, -fx], [-fy, fx, 0.0]])
            FC = F @ C
            Phi[P_, TH_] = -0.5 * T * F
            Phi[P_, BG_] = T / 6.0 * FC
            Phi[V_, TH_] = -F
            Phi[V_, BG_] = 0.5 * FC
        # The bias errors are NED vectors carried by the body: at t they are
        # R_hat(t) R_hat(t0)^T times their value at t0 (S1 Phi_body S0^T, S = diag(.., R, R, ..)).
        R0, R1 = _quat_matrix(self._q0), _quat_matrix(self._q)
        for sl in (BA_, BG_):
            Phi[:, sl] = Phi[:, sl] @ R0.T
            Phi[sl, sl] = R1 @ R0.T
        Q = Phi @ Qc @ Phi.T
        Q += Qc
        Q *= 0.5 * T
        return Phi, Q

    def _propagate_covariance(self) -> None:
        if self._acc_t <= 0.0:
            return
        self.kf.F, self.kf.Q = self.transition()
        self.kf.predict()
        self._reset_accumulators()

    def _condition(self) -> None:
        """Keep P symmetric positive definite: symmetrise; floor the eigenvalues if needed."""
        P = self.kf.P
        P = 0.5 * (P + P.T)
        try:
            np.linalg.cholesky(P)
        except np.linalg.LinAlgError:
            eigval, eigvec = np.linalg.eigh(P)
            floor = 1e-12 * max(1.0, float(np.max(np.abs(eigval))))
            P = (eigvec * np.maximum(eigval, floor)) @ eigvec.T
            self.repairs += 1
        self.kf.P = P

    # ----------------------------------------------------------------- update
    def innovation(self, name: str, z: np.ndarray, nav: NavState | None = None
                   ) -> tuple[np.ndarray, np.ndarray, float]:
        """Innovation y (wrapped for angles), its covariance S and the NIS of one measurement,
        on the current covariance: what :meth:`correct` gates the measurement on.

        Parameters
        ----------
        name : str
            An aiding sensor of the specs ("depth", "compass", "dvl", "gps", ...).
        z : array
            The measurement.
        nav : NavState, optional
            Nominal state to predict from (default: the current one).
        """
        h, H = self.aiding[name].h(self.nav if nav is None else nav)
        return self._innovation(name, z, h, H @ self.P @ H.T)

    def _innovation(self, name: str, z: np.ndarray, h: np.ndarray, HPH: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, float]:
        """y = z - h (angles wrapped), S = H P H^T + R and NIS = y^T S^-1 y (Bar-Shalom
        2001 §5.4.2): the one computation behind :meth:`innovation` and the gate."""
        y = np.asarray(z, dtype=float).ravel() - h
        if self.aiding[name].angle:
            y = wrap_angle(y)
        S = HPH + self.R_meas[name]
        if len(y) == 1:
            y0 = float(y[0])
            return y, S, y0 * y0 / float(S[0, 0])
        return y, S, float(y @ np.linalg.solve(S, y))

    def correct(self, t: float, observations: dict[str, np.ndarray]) -> dict[str, bool]:
        """Gate and apply the measurements taken at time t.

        Each measurement is gated on its own NIS against the chi-square quantile of its
        dimension (innovations of angles wrapped first), all on the same prior; the
        accepted ones go through one filterpy ``update`` (independent sensors, so this equals
        sequential updates), the correction is injected into the nominal state and the
        error state reset. A run of rejections (:meth:`_divergent`) triggers a recovery
        (:class:`DivergenceEvent`).

        Parameters
        ----------
        t : float
            Time [s] (for the logs).
        observations : dict
            Sensor name -> measurement (its ``dim`` values: depth 1, compass 1, DVL 3,
            GPS 2).

        Returns
        -------
        dict
            Sensor name -> accepted (False for a rejected one, also the one that triggers
            a recovery; False for a non-finite measurement, which is refused
            before the gate and counted in ``SensorLog.non_finite``: absorbed, or counted as
            gate rejections, four NaN in a row would trigger a recovery that inflates P).
        """
        self._propagate_covariance()
        nav = self.nav
        refused = {name for name, z in observations.items()
                   if not np.all(np.isfinite(np.asarray(z, dtype=float)))}
        for name in refused:
            self.sensors[name].non_finite += 1
        observations = {name: z for name, z in observations.items() if name not in refused}
        if not observations:
            self._condition()
            return dict.fromkeys(refused, False)
        predicted = {name: self.aiding[name].h(nav) for name in observations}
        H_all = np.vstack([H for _, H in predicted.values()])
        S_all = H_all @ self.kf.P @ H_all.T
        accepted: dict[str, bool] = {}
        rows: list[int] = []
        z_acc, h_acc, r_acc, angle = [], [], [], []
        i = 0
        for name, (h, _) in predicted.items():
            m = len(h)
            y, S, nis = self._innovation(name, observations[name], h, S_all[i:i + m, i:i + m])
            ok = nis <= self._gate[m]
            log = self.sensors[name]
            log.t.append(t)
            log.nis.append(nis)
            run = self._runs[name]
            if ok:
                log.accepted += 1
                run.reset()
            else:
                log.rejected += 1
                if self._divergent(name, run, y, S):
                    self._recover(t, name, y, H_all[i:i + m])
            log.ok.append(ok)
            accepted[name] = ok
            if ok:
                rows.extend(range(i, i + m))
                z_acc.append(h + y)            # so that the residual z - h is y
                h_acc.append(h)
                r_acc.append(self.R_meas[name])
                angle += [self.aiding[name].angle] * m
            i += m
        if rows:
            self._update(t, np.concatenate(z_acc), np.concatenate(h_acc), H_all[rows],
                         _block_diag(r_acc), np.array(angle))
        self._condition()
        return accepted | dict.fromkeys(refused, False)

    def _divergent(self, name: str, run: _RejectionRun, y: np.ndarray, S: np.ndarray) -> bool:
        """Count one rejection of a sensor (innovation y, covariance S) in its run; whether
        the run is now a divergence (``FilterTuning.divergence_count`` in a row that agree,
        or ``sustained_count`` in a row of any kind); the run then starts again."""
        agree = False
        if run.y is not None:
            d = y - run.y
            if self.aiding[name].angle:
                d = wrap_angle(d)
            agree = float(d @ np.linalg.solve(S + run.S, d)) <= self._gate[len(y)]
        run.agreeing = run.agreeing + 1 if agree else 1
        run.length += 1
        run.y, run.S = y, S
        tuning = self.tuning
        if run.agreeing >= tuning.divergence_count or run.length >= tuning.sustained_count:
            run.reset()
            return True
        return False

    def _recover(self, t: float, name: str, y: np.ndarray, H: np.ndarray) -> None:
        """Inflate P after a run of rejections so that the innovation is plausible again.

        P is scaled by the smallest power of 2 that brings the NIS down to its expected
        value (the dimension m), comfortably inside the gate: a fading-memory step
        (Simon 2006 §7.4). All of P, because the error that built up is usually in states
        the sensor does not see directly (a velocity or a bias behind a depth innovation).
        It lets the filter re-acquire instead of rejecting the sensor for ever - the
        failure the thesis saw on the Pixhawk. The reading that ended the run is not
        applied: the run says the filter is wrong, not that this reading is right (it may
        be the last of a run of outliers, and applied through P inflated 2^16 times it
        puts its whole error into states nothing observes afterwards); the next reading
        is gated on the inflated P.
        """
        m = len(y)
        HPH = H @ self.kf.P @ H.T
        factor = 1.0
        for _ in range(60):
            factor *= 2.0
            S = factor * HPH + self.R_meas[name]
            if float(y @ np.linalg.solve(S, y)) <= m:
                break
        self.kf.P = self._inflate(factor)
        self.divergence.append(DivergenceEvent(t, "rejection-run", name, factor))

    def _inflate(self, factor: float) -> np.ndarray:
        """factor x P with each variance capped (``recovery_cap_sigmas``); P stays PSD.

        P -> D (factor P) D with D diagonal, so correlations are kept; D_ii = 1 unless
        factor P_ii exceeds max(cap_i, P_ii), which it is then brought down to.
        """
        P = self.kf.P
        var = np.diag(P)
        target = np.minimum(factor * var, np.maximum(self._variance_cap, var))
        scale = np.sqrt(np.divide(target, factor * var, out=np.ones_like(var),
                                  where=var > 0.0))
        return factor * P * scale[:, None] * scale[None, :]

    def _update(self, t: float, z: np.ndarray, h: np.ndarray, H: np.ndarray, R: np.ndarray,
                angle: np.ndarray) -> None:
        """filterpy update with the accepted rows, then inject and reset the error state."""
        def residual(a: np.ndarray, b: np.ndarray) -> np.ndarray:
            y = a - b
            y[angle] = wrap_angle(y[angle])
            return y

        P_prior = self.kf.P.copy()
        self.kf.update(z[:, None], HJacobian=lambda _x: H, Hx=lambda _x: h[:, None], R=R,
                       residual=residual)
        dx = self.kf.x.ravel()
        self.kf.x = np.zeros((N_ERROR, 1))
        if not (np.all(np.isfinite(dx)) and np.all(np.isfinite(self.kf.P))):
            self.kf.P = P_prior
            self.kf.P = self._inflate(10.0)
            self.divergence.append(DivergenceEvent(t, "non-finite", "update", 10.0))
            return
        self._inject(dx.tolist())
