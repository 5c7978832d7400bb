"""Sensor models of the WIEVLE navigation suite: IMU, depth, DVL, compass and surface GPS.

Every sensor is a frozen ``*Spec`` dataclass (what the datasheet says, SI units) and a
small stateful class that turns true states into measurements with randomness from its own
:class:`numpy.random.SeedSequence` child. The aiding sensors' specs are
:class:`~wievle_ocp.estimation.aiding.AidingSensor` objects: each also holds its measurement model
for the filter (``h``), what it observes and its noise, and is registered in
:data:`~wievle_ocp.estimation.aiding.AIDING_SENSORS`, which :class:`SensorRig`, the filter and the
studies iterate over. :class:`SensorRig` owns one of each and samples them on the IMU
clock, so the same seed gives the same IMU noise whichever aiding sensors a suite uses
(common random numbers: suites are compared on the same noise).

The IMU is an *integrating* IMU: per sample interval it reports the angle increment
``dtheta`` [rad] and the velocity increment ``dvel`` [m/s] (the ADIS16495's delta-angle /
delta-velocity outputs; the ICM-20602's 1 kHz samples averaged over the interval by the
autopilot's FIFO read). The true increments are built from consecutive true states so that
the strapdown mechanisation of :mod:`wievle_ocp.estimation.ekf` reproduces the true attitude and
velocity exactly when the sensors are ideal::

    dtheta = Log(R_k^T R_k+1)                          (body-frame rotation increment)
    dvel   = R_mid^T (v_k+1 - v_k - g dt),  R_mid = R_k Exp(dtheta / 2)

with v the NED velocity and g = [0, 0, g] (Groves 2013 eqs. 5.48-5.54 with the earth rate
and transport rate omitted: the plant is a flat, non-rotating NED frame, so a tactical gyro
here never sees the 15 deg/h earth rate a real one would). The coning/sculling terms this
midpoint form ignores are of order |omega| |dvel| dt, below 1e-6 m/s per sample for the
WIEVLE's < 1 rad/s rates.

Error models (per axis, independent; IEEE Std 952 terms):

- white noise of density N: ``N sqrt(dt)`` on each increment (N is the angle / velocity
  random walk, ARW [rad/sqrt(s)] = [rad/s/sqrt(Hz)], VRW [m/s/sqrt(s)]);
- bias = turn-on bias (drawn once per run) + a random walk whose rate ``K = B / sqrt(tau)``
  reaches the datasheet bias instability B after the correlation time tau. A random walk is
  what the filter can model exactly; it over-bounds the flicker floor of a real sensor at
  long times, so the figures here are, if anything, pessimistic for the bias drift.

Sources: ICM-20602 data sheet (TDK InvenSense DS-000176): gyro noise 4 mdps/sqrt(Hz), accel
noise 100 ug/sqrt(Hz). ADIS16495-1 data sheet (Analog Devices): gyro in-run bias stability
0.8 deg/h, ARW 0.09 deg/sqrt(h), accelerometer in-run bias stability 3.2 ug and VRW
0.008 m/s/sqrt(h) (the data sheet's typical headline figures; no copy of the data sheet
could be consulted offline to re-check them, so treat the `tactical` preset as "an
ADIS16495-class IMU" until they are checked against the current revision).
Blue Robotics Bar30 (MS5837-30BA): 0.2 mbar = 2 mm resolution. Water Linked DVL-A50
documentation (waterlinked.github.io/docs/dvl/dvl-a50, docs.waterlinked.com
"range mode"): 0.05-50 m altitude, 5-6 Hz at 1.5-14 m altitude, +-0.1 cm/s long-term
accuracy. Compass: ASSUMED, no data sheet (see CompassSpec). Values marked ASSUMED are not
from a datasheet; the reason follows each.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar

import numpy as np

from wievle_ocp.estimation.aiding import AIDING_SENSORS, AidingSensor, register
from wievle_ocp.estimation.error_state import BC_, BD_, N_ERROR, TH_, V_
from wievle_ocp.estimation.geometry import rot_exp, rot_log
from wievle_ocp.models.rotations import body_to_ned, skew, wrap_angle
from wievle_ocp.models.validation import Fields, InputError

DEG = math.pi / 180.0
DEG_PER_H = DEG / 3600.0
G0 = 9.80665                 # standard gravity, for the mg / ug datasheet units
MG = 1e-3 * G0
UG = 1e-6 * G0


class SensorSpecError(InputError):
    """A sensor spec or suite is invalid; the message names the spec and the field."""


def _check(spec: Any) -> Fields:
    return Fields(type(spec).__name__, SensorSpecError)


def _check_nonnegative(spec: Any, names: tuple[str, ...]) -> None:
    for name in names:
        _check(spec).number(getattr(spec, name), name, non_negative=True)


def _check_positive(spec: Any, names: tuple[str, ...]) -> None:
    for name in names:
        _check(spec).number(getattr(spec, name), name, positive=True)


# --------------------------------------------------------------------------- specs

@dataclass(frozen=True)
class ImuSpec:
    """Gyro and accelerometer error figures (1 sigma, per axis).

    Attributes
    ----------
    name : str
    gyro_noise_density : float
        Angle random walk [rad/s/sqrt(Hz)].
    gyro_turn_on_bias : float
        Bias left at switch-on after the calibration the system does [rad/s].
    gyro_bias_instability : float
        In-run bias stability B [rad/s].
    gyro_bias_time_s : float
        Correlation time tau over which the bias wanders by B [s].
    accel_noise_density : float
        Velocity random walk [m/s^2/sqrt(Hz)].
    accel_turn_on_bias, accel_bias_instability : float
        As for the gyro [m/s^2].
    accel_bias_time_s : float
        [s].
    source : str
        Where the figures come from.
    """

    name: str
    gyro_noise_density: float
    gyro_turn_on_bias: float
    gyro_bias_instability: float
    gyro_bias_time_s: float
    accel_noise_density: float
    accel_turn_on_bias: float
    accel_bias_instability: float
    accel_bias_time_s: float
    source: str = ""

    def __post_init__(self) -> None:
        _check_nonnegative(self, ("gyro_noise_density", "gyro_turn_on_bias",
                                  "gyro_bias_instability", "accel_noise_density",
                                  "accel_turn_on_bias", "accel_bias_instability"))
        _check_positive(self, ("gyro_bias_time_s", "accel_bias_time_s"))

    @property
    def gyro_bias_walk(self) -> float:
        """Rate random walk K = B / sqrt(tau) of the gyro bias [rad/s/sqrt(s)]."""
        return self.gyro_bias_instability / math.sqrt(self.gyro_bias_time_s)

    @property
    def accel_bias_walk(self) -> float:
        """Random walk of the accelerometer bias [m/s^2/sqrt(s)]."""
        return self.accel_bias_instability / math.sqrt(self.accel_bias_time_s)

    def ideal(self) -> ImuSpec:
        """The same IMU with every error zero (for noise-free checks)."""
        return replace(self, gyro_noise_density=0.0, gyro_turn_on_bias=0.0,
                       gyro_bias_instability=0.0, accel_noise_density=0.0,
                       accel_turn_on_bias=0.0, accel_bias_instability=0.0)


@dataclass(frozen=True)
class DepthSpec(AidingSensor):
    """Pressure depth sensor: z + offset + noise, quantised (the filter carries the offset,
    error state ``dbd``).

    Attributes
    ----------
    rate_hz : float
    noise_m : float
        White noise, 1 sigma [m].
    resolution_m : float
        Output quantisation step [m]; 0 for none.
    offset_m : float
        1 sigma of the constant offset left after taring at the surface [m].
    """

    rate_hz: float = 5.0
    noise_m: float = 0.002         # ASSUMED: the MS5837's 0.2 mbar RMS at its finest setting
    resolution_m: float = 0.002    # Bar30: 0.2 mbar = 2 mm of water
    offset_m: float = 0.02         # ASSUMED: tare error + ~1 hPa of weather over a dive

    def __post_init__(self) -> None:
        _check_positive(self, ("rate_hz",))
        _check_nonnegative(self, ("noise_m", "resolution_m", "offset_m"))

    @property
    def variance(self) -> float:
        """Measurement variance the filter uses: noise^2 + resolution^2 / 12 [m^2]."""
        return self.noise_m**2 + self.resolution_m**2 / 12.0

    name: ClassVar[str] = "depth"
    dim: ClassVar[int] = 1
    observes: ClassVar[tuple[int, ...]] = (2,)          # z

    def ideal(self) -> DepthSpec:
        """No noise, no quantisation, no offset."""
        return replace(self, noise_m=0.0, resolution_m=0.0, offset_m=0.0)

    def noise_covariance(self) -> np.ndarray:
        """[[variance]]."""
        return np.array([[self.variance]])

    @property
    def noisy(self) -> bool:
        """noise_m > 0."""
        return self.noise_m > 0.0

    def sampler(self, seed: np.random.SeedSequence) -> DepthSensor:
        """A :class:`DepthSensor` (draws this run's offset)."""
        return DepthSensor(self, seed)

    def h(self, nav: Any) -> tuple[np.ndarray, np.ndarray]:
        """Depth z + offset [m] and its Jacobian (1, 17) with respect to the error state."""
        H = np.zeros((1, N_ERROR))
        H[0, 2] = H[0, BD_] = 1.0
        return np.array([nav.p[2] + nav.bd]), H


@dataclass(frozen=True)
class DvlSpec(AidingSensor):
    """Doppler velocity log, bottom track, body-frame velocity over ground.

    Mounted at the centre and aligned with {B} (lever arm and misalignment calibrated
    out); its scale-factor error and the A50's +-1 mm/s long-term bias are not simulated
    (over a 10 min survey the bias alone would add at most 0.6 m).

    Attributes
    ----------
    rate_hz : float
    noise_m_s : float
        White noise per axis, 1 sigma [m/s].
    dropout_prob : float
        Probability that a ping gives no velocity (lost bottom lock).
    min_altitude_m, max_altitude_m : float
        Valid altitude above the seabed [m].
    """

    rate_hz: float = 5.0           # A50 range mode 2 (1.5-14 m altitude): 5-6 Hz
    noise_m_s: float = 0.01        # ASSUMED: 1 cm/s per ping (the 0.1 cm/s is long-term)
    dropout_prob: float = 0.05     # ASSUMED
    min_altitude_m: float = 0.05   # A50
    max_altitude_m: float = 50.0   # A50

    def __post_init__(self) -> None:
        _check_positive(self, ("rate_hz", "max_altitude_m"))
        _check_nonnegative(self, ("noise_m_s", "dropout_prob", "min_altitude_m"))
        if self.dropout_prob > 1.0:
            raise _check(self).fail("dropout_prob", f"must be <= 1, got {self.dropout_prob}")
        if self.min_altitude_m >= self.max_altitude_m:
            raise _check(self).fail("min_altitude_m", "must be below max_altitude_m")

    name: ClassVar[str] = "dvl"
    dim: ClassVar[int] = 3
    observes: ClassVar[tuple[int, ...]] = (6, 7, 8)    # u, v, w

    def ideal(self) -> DvlSpec:
        """No noise, no dropouts."""
        return replace(self, noise_m_s=0.0, dropout_prob=0.0)

    def noise_covariance(self) -> np.ndarray:
        """noise^2 I (3, 3)."""
        return self.noise_m_s ** 2 * np.eye(3)

    @property
    def noisy(self) -> bool:
        """noise_m_s > 0."""
        return self.noise_m_s > 0.0

    def sampler(self, seed: np.random.SeedSequence) -> Dvl:
        """A :class:`Dvl`."""
        return Dvl(self, seed)

    def h(self, nav: Any) -> tuple[np.ndarray, np.ndarray]:
        """Body velocity R^T v [m/s] and its Jacobian (3, 17).

        Invariant velocity error (E the attitude-error rotation, R = E R_hat):
        R^T v = R_hat^T E^T (E v_hat + dv) = R_hat^T v_hat + R_hat^T E^T dv, so the DVL does
        not see the attitude error at all (H = R^T on dv). Additive: H = [R^T on dv,
        R^T [v x] on dth].
        """
        H = np.zeros((3, N_ERROR))
        Rt = nav.R.T
        H[:, V_] = Rt
        if not nav.invariant_velocity:
            H[:, TH_] = Rt @ skew(nav.v)
        return Rt @ nav.v, H


@dataclass(frozen=True)
class CompassSpec(AidingSensor):
    """Magnetic heading (tilt-compensated), as the Euler yaw psi plus errors (the filter
    carries the bias, error state ``dbc``).

    Attributes
    ----------
    rate_hz : float
    noise_rad : float
        White noise, 1 sigma [rad].
    bias_rad : float
        1 sigma of the constant bias (residual hard/soft iron, thruster fields) [rad].
    """

    rate_hz: float = 5.0
    # ASSUMED, no data sheet: a magnetic compass inside an ROV, next to thrusters and
    # batteries, taken as 2-5 deg, split into white noise and a constant bias
    # (sqrt(2^2 + 3^2) = 3.6 deg in all).
    noise_rad: float = 2.0 * DEG
    bias_rad: float = 3.0 * DEG

    def __post_init__(self) -> None:
        _check_positive(self, ("rate_hz",))
        _check_nonnegative(self, ("noise_rad", "bias_rad"))

    name: ClassVar[str] = "compass"
    dim: ClassVar[int] = 1
    observes: ClassVar[tuple[int, ...]] = (5,)          # psi
    angle: ClassVar[bool] = True

    def ideal(self) -> CompassSpec:
        """No noise, no bias."""
        return replace(self, noise_rad=0.0, bias_rad=0.0)

    def noise_covariance(self) -> np.ndarray:
        """[[noise^2]]."""
        return np.array([[self.noise_rad ** 2]])

    @property
    def noisy(self) -> bool:
        """noise_rad > 0."""
        return self.noise_rad > 0.0

    def sampler(self, seed: np.random.SeedSequence) -> Compass:
        """A :class:`Compass` (draws this run's bias)."""
        return Compass(self, seed)

    def h(self, nav: Any) -> tuple[np.ndarray, np.ndarray]:
        """Heading psi + bias [rad] and its Jacobian (1, 17).

        psi = atan2(R21, R11); with R = (I + [dth x]) R_hat,
        d psi / d dth = [-R11 R31, -R21 R31, R11^2 + R21^2] / (R11^2 + R21^2).
        """
        R = nav.R
        d = R[0, 0] ** 2 + R[1, 0] ** 2
        H = np.zeros((1, N_ERROR))
        H[0, 6] = -R[0, 0] * R[2, 0] / d
        H[0, 7] = -R[1, 0] * R[2, 0] / d
        H[0, 8] = 1.0
        H[0, BC_] = 1.0
        return np.array([wrap_angle(math.atan2(R[1, 0], R[0, 0]) + nav.bc)]), H


@dataclass(frozen=True)
class GpsSpec(AidingSensor):
    """Horizontal GPS fixes, available only while the antenna is out of the water.

    The white noise is the fix-to-fix scatter. The receiver's slowly varying error
    (a u-blox M8 quotes 2.5 m CEP) is common to every fix of a dive and is not simulated:
    positions are relative to the GPS datum.

    Attributes
    ----------
    rate_hz : float
    noise_m : float
        White noise per horizontal axis, 1 sigma [m].
    max_depth_m : float
        Fixes only while the vehicle's centre is shallower than this [m].
    dropout_prob : float
        Probability that a fix is missing.
    flicker_on_s, flicker_off_s : float
        Mean durations of the on and off periods of a two-state Markov (Gilbert-Elliott)
        flicker; 0 disables the flicker.
    flicker_start_s : float
        Time from which the flicker, dropouts and outliers act [s].
    outlier_prob : float
        Probability that a fix jumps by ``outlier_m`` in a random direction.
    outlier_m : float
    """

    rate_hz: float = 5.0
    noise_m: float = 1.0           # ASSUMED: M8-class fix scatter, conservatively
    max_depth_m: float = 0.2       # antenna on top of the 0.15 m radius sphere
    dropout_prob: float = 0.0
    flicker_on_s: float = 0.0
    flicker_off_s: float = 0.0
    flicker_start_s: float = 0.0
    outlier_prob: float = 0.0
    outlier_m: float = 50.0

    def __post_init__(self) -> None:
        _check_positive(self, ("rate_hz",))
        _check_nonnegative(self, ("noise_m", "max_depth_m", "dropout_prob", "flicker_on_s",
                                  "flicker_off_s", "flicker_start_s", "outlier_prob",
                                  "outlier_m"))
        for name in ("dropout_prob", "outlier_prob"):
            if getattr(self, name) > 1.0:
                raise _check(self).fail(name, f"must be <= 1, got {getattr(self, name)}")
        if (self.flicker_on_s > 0.0) != (self.flicker_off_s > 0.0):
            raise _check(self).fail("flicker_on_s", "flicker needs both flicker_on_s and "
                                    "flicker_off_s > 0 (or both 0)")

    name: ClassVar[str] = "gps"
    dim: ClassVar[int] = 2
    observes: ClassVar[tuple[int, ...]] = (0, 1)        # x, y
    surface_only: ClassVar[bool] = True

    def ideal(self) -> GpsSpec:
        """No noise, dropouts, flicker or outliers."""
        return replace(self, noise_m=0.0, dropout_prob=0.0, flicker_on_s=0.0,
                       flicker_off_s=0.0, outlier_prob=0.0)

    def noise_covariance(self) -> np.ndarray:
        """noise^2 I (2, 2)."""
        return self.noise_m ** 2 * np.eye(2)

    @property
    def noisy(self) -> bool:
        """noise_m > 0."""
        return self.noise_m > 0.0

    def sampler(self, seed: np.random.SeedSequence) -> Gps:
        """A :class:`Gps`."""
        return Gps(self, seed)

    def h(self, nav: Any) -> tuple[np.ndarray, np.ndarray]:
        """Horizontal position [x, y] [m] and its Jacobian (2, 17)."""
        H = np.zeros((2, N_ERROR))
        H[0, 0] = H[1, 1] = 1.0
        return nav.p[0:2].copy(), H


# --------------------------------------------------------------------------- presets

IMU_PRESETS: dict[str, ImuSpec] = {
    "mems": ImuSpec(
        name="mems",
        gyro_noise_density=4e-3 * DEG,           # ICM-20602: 4 mdps/sqrt(Hz)
        # ASSUMED: residual after the autopilot's gyro calibration once the water has
        # cooled the board (the data sheet's initial ZRO tolerance is +-1 deg/s).
        gyro_turn_on_bias=0.05 * DEG,
        gyro_bias_instability=10.0 * DEG_PER_H,  # ASSUMED: consumer MEMS gyro class
        gyro_bias_time_s=100.0,                  # ASSUMED
        accel_noise_density=100.0 * UG,          # ICM-20602: 100 ug/sqrt(Hz)
        accel_turn_on_bias=3.0 * MG,             # ASSUMED: after a 6-position calibration
        accel_bias_instability=50.0 * UG,        # ASSUMED: consumer MEMS accelerometer
        accel_bias_time_s=100.0,                 # ASSUMED
        source="ICM-20602 data sheet (TDK InvenSense DS-000176) noise densities; "
               "biases ASSUMED for a calibrated Pixhawk-class board",
    ),
    "tactical": ImuSpec(
        name="tactical",
        gyro_noise_density=0.09 * DEG / 60.0,    # ADIS16495-1: ARW 0.09 deg/sqrt(h)
        # ASSUMED: after the ADIS16495's stationary bias-null at the surface (30 s of
        # averaging leaves ARW / sqrt(30 s) = 1 deg/h) plus temperature.
        gyro_turn_on_bias=3.0 * DEG_PER_H,
        gyro_bias_instability=0.8 * DEG_PER_H,   # ADIS16495-1: 0.8 deg/h
        gyro_bias_time_s=300.0,                  # ASSUMED
        accel_noise_density=0.008 / 60.0,        # ADIS16495: VRW 0.008 m/s/sqrt(h)
        accel_turn_on_bias=0.5 * MG,             # ASSUMED: factory-calibrated tactical MEMS
        accel_bias_instability=3.2 * UG,         # ADIS16495: 3.2 ug
        accel_bias_time_s=300.0,                 # ASSUMED
        source="ADIS16495-1 data sheet (Analog Devices) in-run stability and random walks; "
               "turn-on biases ASSUMED",
    ),
}

GPS_CONDITIONS: dict[str, GpsSpec] = {
    "nominal": GpsSpec(),
    # The thesis's test-cart failure: a fix that comes and goes (on 4 s / off 3 s on
    # average), drops 10 % of what is left and, once in 50 fixes, jumps 50 m.
    "flicker": GpsSpec(dropout_prob=0.1, flicker_on_s=4.0, flicker_off_s=3.0,
                       outlier_prob=0.02, outlier_m=50.0),
}

# The shipped aiding sensors with their default figures, registered in the order of their
# random streams (children 1-4 of a run's seed, :class:`SensorRig`).
for _sensor in (DepthSpec(), DvlSpec(), CompassSpec(), GpsSpec()):
    register(_sensor)

# Sensor suites: the aiding sensors the filter uses (GPS only ever at the surface).
SUITES: dict[str, tuple[str, ...]] = {
    "imu": ("gps",),
    "imu+depth+compass": ("depth", "compass", "gps"),
    "imu+depth+compass+dvl": ("depth", "compass", "dvl", "gps"),
}


def _choice(table: dict[str, Any], name: str, field: str) -> Any:
    return table[Fields(error=SensorSpecError).choice(name, table, field)]


_FIRST_STREAMS = 4   # aiding sensors seeded before the initial error's stream (SensorRig)


def _registered() -> tuple[AidingSensor, ...]:
    return tuple(AIDING_SENSORS.values())


@dataclass(frozen=True)
class SensorSpecs:
    """Everything about the sensors of one run.

    Attributes
    ----------
    imu : ImuSpec
    suite : tuple of str
        Aiding sensors the filter uses, names of ``aiding``.
    seabed_depth_m : float
        Depth of the flat seabed the DVL tracks [m].
    aiding : tuple of AidingSensor
        Every aiding sensor of the run with its figures (default: the registered ones,
        :data:`wievle_ocp.estimation.aiding.AIDING_SENSORS`); they all exist and draw their errors
        whichever the suite. ``specs.<name>`` is the one named so (``specs.dvl``);
        :meth:`with_sensor` changes one.
    """

    imu: ImuSpec
    suite: tuple[str, ...] = SUITES["imu+depth+compass+dvl"]
    seabed_depth_m: float = 15.0
    aiding: tuple[AidingSensor, ...] = field(default_factory=_registered)

    def __post_init__(self) -> None:
        names = [s.name for s in self.aiding]
        unknown = sorted(set(self.suite) - set(names))
        if unknown:
            raise SensorSpecError(f"suite: unknown sensors {unknown}; have {names}")
        _check_positive(self, ("seabed_depth_m",))

    def sensor(self, name: str) -> AidingSensor:
        """The aiding sensor of that name.

        Raises
        ------
        SensorSpecError
            No such sensor (with a "did you mean").
        """
        table = {s.name: s for s in self.aiding}
        return table[Fields(error=SensorSpecError).choice(name, table, "sensor")]

    def __getattr__(self, name: str) -> AidingSensor:
        # Only for names that are not attributes: specs.depth, specs.gps, specs.usbl ...
        if name.startswith("_") or name == "aiding":
            raise AttributeError(name)
        for sensor in self.__dict__.get("aiding", ()):
            if sensor.name == name:
                return sensor
        raise AttributeError(f"{type(self).__name__} has no attribute or sensor {name!r}")

    def with_sensor(self, sensor: AidingSensor) -> SensorSpecs:
        """The same specs with ``sensor`` in place of the one of its name (or added)."""
        kept = tuple(sensor if s.name == sensor.name else s for s in self.aiding)
        if sensor not in kept:
            kept += (sensor,)
        return replace(self, aiding=kept)

    @classmethod
    def preset(cls, imu: str = "mems", suite: str = "imu+depth+compass+dvl",
               gps: str = "nominal", **changes: Any) -> SensorSpecs:
        """Specs by name: ``imu`` in IMU_PRESETS, ``suite`` in SUITES, ``gps`` in
        GPS_CONDITIONS; ``changes`` replace fields (e.g. ``seabed_depth_m``).

        Raises
        ------
        SensorSpecError
            Unknown name, naming the field (with a "did you mean").
        """
        specs = cls(imu=_choice(IMU_PRESETS, imu, "imu"), suite=_choice(SUITES, suite, "suite"),
                    **changes)
        return specs.with_sensor(_choice(GPS_CONDITIONS, gps, "gps"))

    def ideal(self) -> SensorSpecs:
        """Every sensor error-free (same rates, suite and availability)."""
        return replace(self, imu=self.imu.ideal(), aiding=tuple(s.ideal() for s in self.aiding))


# --------------------------------------------------------------------------- truth

def true_increments(states: np.ndarray, dt: float, g: float) -> tuple[np.ndarray, np.ndarray]:
    """Ideal IMU increments between consecutive true states (module docstring).

    Parameters
    ----------
    states : (n + 1, 12) array
        6-DOF states (docs/design.md, Conventions) at the IMU sample times.
    dt : float
        Sample interval [s].
    g : float
        Gravity [m/s^2].

    Returns
    -------
    dtheta, dvel : (n, 3) arrays
        Angle [rad] and velocity [m/s] increments in {B}.
    """
    R = body_to_ned(states[:, 3], states[:, 4], states[:, 5])
    v_n = np.einsum("nij,nj->ni", R, states[:, 6:9])
    dtheta = rot_log(np.einsum("nji,njk->nik", R[:-1], R[1:]))
    R_mid = R[:-1] @ rot_exp(0.5 * dtheta)
    dv_n = v_n[1:] - v_n[:-1]
    dv_n[:, 2] -= g * dt
    return dtheta, np.einsum("nji,nj->ni", R_mid, dv_n)


# --------------------------------------------------------------------------- sensors

def _rngs(seed: np.random.SeedSequence, n: int) -> list[np.random.Generator]:
    return [np.random.default_rng(s) for s in seed.spawn(n)]


class Imu:
    """Integrating IMU with white noise, turn-on bias and random-walk bias.

    Attributes
    ----------
    bias_gyro, bias_accel : (3,) arrays
        Bias at the start of the next interval [rad/s, m/s^2].
    """

    def __init__(self, spec: ImuSpec, dt: float, seed: np.random.SeedSequence) -> None:
        self.spec, self.dt = spec, dt
        turn_on, self._noise_g, self._noise_a, self._walk_g, self._walk_a = _rngs(seed, 5)
        self.bias_gyro = spec.gyro_turn_on_bias * turn_on.standard_normal(3)
        self.bias_accel = spec.accel_turn_on_bias * turn_on.standard_normal(3)

    @staticmethod
    def _walk(start: np.ndarray, rng: np.random.Generator, scale: float, m: int
              ) -> tuple[np.ndarray, np.ndarray]:
        steps = scale * rng.standard_normal((m, 3))
        path = start + np.cumsum(steps, axis=0) - steps   # bias during each interval
        return path, path[-1] + steps[-1]

    def measure(self, dtheta: np.ndarray, dvel: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Measured increments of m intervals.

        Parameters
        ----------
        dtheta, dvel : (m, 3) arrays
            True increments (:func:`true_increments`).

        Returns
        -------
        dtheta_m, dvel_m : (m, 3) arrays
            Measured increments [rad, m/s].
        bias_gyro, bias_accel : (m, 3) arrays
            True bias during each interval [rad/s, m/s^2].
        """
        s, dt = self.spec, self.dt
        m = len(dtheta)
        root = math.sqrt(dt)
        bg, self.bias_gyro = self._walk(self.bias_gyro, self._walk_g,
                                        s.gyro_bias_walk * root, m)
        ba, self.bias_accel = self._walk(self.bias_accel, self._walk_a,
                                         s.accel_bias_walk * root, m)
        dtheta_m = (dtheta + bg * dt
                    + s.gyro_noise_density * root * self._noise_g.standard_normal((m, 3)))
        dvel_m = (dvel + ba * dt
                  + s.accel_noise_density * root * self._noise_a.standard_normal((m, 3)))
        return dtheta_m, dvel_m, bg, ba


class DepthSensor:
    """Pressure depth: z + offset + noise, quantised.

    Attributes
    ----------
    offset : float
        This run's constant offset [m].
    """

    def __init__(self, spec: DepthSpec, seed: np.random.SeedSequence) -> None:
        self.spec = spec
        offset_rng, self._noise = _rngs(seed, 2)
        self.offset = spec.offset_m * offset_rng.standard_normal()

    def measure(self, states: np.ndarray, t: np.ndarray, seabed_depth_m: float
                ) -> tuple[np.ndarray, None]:
        """Depth readings [m] (j, 1) of true states (j, 12); all valid."""
        z = states[:, 2]
        raw = z + self.offset + self.spec.noise_m * self._noise.standard_normal(len(z))
        q = self.spec.resolution_m
        return (q * np.round(raw / q) if q > 0.0 else raw)[:, None], None


class Dvl:
    """Bottom-track DVL: body velocity + noise, with dropouts and an altitude window."""

    def __init__(self, spec: DvlSpec, seed: np.random.SeedSequence) -> None:
        self.spec = spec
        self._noise, self._drop = _rngs(seed, 2)

    def measure(self, states: np.ndarray, t: np.ndarray, seabed_depth_m: float
                ) -> tuple[np.ndarray, np.ndarray]:
        """Velocities [m/s] (j, 3) and validity (j,) of true states (j, 12): the body
        velocity, valid at altitudes above the seabed inside the window."""
        s = self.spec
        nu1, altitude = states[:, 6:9], seabed_depth_m - states[:, 2]
        values = nu1 + s.noise_m_s * self._noise.standard_normal(nu1.shape)
        valid = ((self._drop.random(len(nu1)) >= s.dropout_prob)
                 & (altitude >= s.min_altitude_m) & (altitude <= s.max_altitude_m))
        return values, valid


class Compass:
    """Heading: psi + bias + noise, wrapped.

    Attributes
    ----------
    bias : float
        This run's constant bias [rad].
    """

    def __init__(self, spec: CompassSpec, seed: np.random.SeedSequence) -> None:
        self.spec = spec
        bias_rng, self._noise = _rngs(seed, 2)
        self.bias = spec.bias_rad * bias_rng.standard_normal()

    def measure(self, states: np.ndarray, t: np.ndarray, seabed_depth_m: float
                ) -> tuple[np.ndarray, None]:
        """Headings [rad] (j, 1) of true states (j, 12); all valid."""
        psi = states[:, 5]
        return wrap_angle(psi + self.bias + self.spec.noise_rad
                          * self._noise.standard_normal(len(psi)))[:, None], None


class Gps:
    """Surface GPS with dropouts, Markov flicker and outliers (see :class:`GpsSpec`)."""

    def __init__(self, spec: GpsSpec, seed: np.random.SeedSequence) -> None:
        self.spec = spec
        self._noise, self._drop, self._flicker, self._outlier = _rngs(seed, 4)
        self._on = True

    def measure(self, states: np.ndarray, t: np.ndarray, seabed_depth_m: float
                ) -> tuple[np.ndarray, np.ndarray]:
        """Fixes [m] (j, 2) and validity (j,) of true states (j, 12) at times t (j,) [s]."""
        s = self.spec
        xy, z = states[:, 0:2], states[:, 2]
        j = len(xy)
        values = xy + s.noise_m * self._noise.standard_normal((j, 2))
        active = t >= s.flicker_start_s
        dropped = (self._drop.random(j) < s.dropout_prob) & active
        u_outlier = self._outlier.random(j)
        direction = 2.0 * math.pi * self._outlier.random(j)
        jump = (u_outlier < s.outlier_prob) & active
        values[jump] += s.outlier_m * np.column_stack([np.cos(direction[jump]),
                                                       np.sin(direction[jump])])
        on = np.ones(j, dtype=bool)
        u_flicker = self._flicker.random(j)
        if s.flicker_on_s > 0.0:
            period = 1.0 / s.rate_hz
            p_off, p_on = min(1.0, period / s.flicker_on_s), min(1.0, period / s.flicker_off_s)
            for i in range(j):
                if active[i]:
                    self._on = (u_flicker[i] >= p_off) if self._on else (u_flicker[i] < p_on)
                on[i] = self._on
        valid = (z < s.max_depth_m) & on & ~dropped
        return values, valid


# --------------------------------------------------------------------------- rig

@dataclass(frozen=True)
class SensorBatch:
    """Measurements over IMU intervals k0 .. k0 + m.

    Attributes
    ----------
    dtheta, dvel : (m, 3) arrays
        IMU increments of intervals k0 .. k0 + m - 1.
    bias_gyro, bias_accel : (m, 3) arrays
        True IMU biases during those intervals.
    aiding : dict
        Sensor name -> (sample indices (j,), values (j, d)) of the valid measurements taken
        at sample indices k0 + 1 .. k0 + m.
    """

    dtheta: np.ndarray
    dvel: np.ndarray
    bias_gyro: np.ndarray
    bias_accel: np.ndarray
    aiding: dict[str, tuple[np.ndarray, np.ndarray]]


class SensorRig:
    """All sensors of one run, sampled on the IMU clock.

    Every sensor of ``specs.aiding`` exists (and draws its biases) whichever the suite, so
    that one seed gives the same errors in every suite; only the suite's aiding sensors are
    sampled. An aiding sensor of rate f samples at the indices k >= 1 with
    k % round(1 / (f dt)) == 0.

    Random streams (children of ``SeedSequence(seed)``): 0 the IMU, 1-4 the first four
    aiding sensors (the shipped depth, DVL, compass and GPS), 5 the filter's initial error,
    6 on any further sensor in its order, so that adding a sensor changes no other
    sensor's errors.

    Parameters
    ----------
    specs : SensorSpecs
    dt : float
        IMU sample interval [s].
    seed : int
    g : float
        Gravity [m/s^2].

    Attributes
    ----------
    imu : Imu
    sensors : dict
        Aiding sensor name -> its model (:meth:`AidingSensor.sampler`), e.g.
        ``sensors["depth"].offset``.
    init_rng : numpy.random.Generator
        Stream for the filter's initial error
        (:func:`wievle_ocp.estimation.navigation.initial_nav`).
    """

    def __init__(self, specs: SensorSpecs, dt: float, seed: int, g: float) -> None:
        if not dt > 0.0:
            raise ValueError(f"dt: must be > 0 s, got {dt}")
        self.specs, self.dt, self.g = specs, dt, g
        root = np.random.SeedSequence(seed)
        children = root.spawn(2 + _FIRST_STREAMS)
        streams = children[1:-1] + root.spawn(max(0, len(specs.aiding) - _FIRST_STREAMS))
        self.imu = Imu(specs.imu, dt, children[0])
        self.sensors = {s.name: s.sampler(stream)
                        for s, stream in zip(specs.aiding, streams, strict=False)}
        self.init_rng = np.random.default_rng(children[-1])
        self.every = {s.name: max(1, round(1.0 / (s.rate_hz * dt))) for s in specs.aiding}

    def sample(self, states: np.ndarray, k0: int) -> SensorBatch:
        """Measurements from true states at sample indices k0 .. k0 + m (m + 1 rows)."""
        dtheta, dvel = true_increments(states, self.dt, self.g)
        dtheta_m, dvel_m, bg, ba = self.imu.measure(dtheta, dvel)
        aiding: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        for name in self.specs.suite:
            every = self.every[name]
            first = (k0 // every + 1) * every
            idx = np.arange(first, k0 + len(states), every)
            values, valid = self.sensors[name].measure(states[idx - k0], idx * self.dt,
                                                       self.specs.seabed_depth_m)
            if valid is not None:
                idx, values = idx[valid], values[valid]
            aiding[name] = (idx, values)
        return SensorBatch(dtheta_m, dvel_m, bg, ba, aiding)
