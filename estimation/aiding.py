"""An aiding sensor as one object, and the registry the rig, the filter and the studies use.

An aiding sensor (depth, compass, DVL, GPS, or one of your own: a USBL fix, a pressure
altimeter) is a frozen dataclass that subclasses :class:`AidingSensor`. Its instance holds
the data sheet's figures (SI); its class says, in one place:

- ``name`` and ``dim``: the name suites, scenario files and logs use, and the measurement's
  dimension (the NIS's degrees of freedom);
- ``angle``: whether its components are angles (innovations and injected faults wrapped
  to (-pi, pi], step and outlier sizes in degrees in a scenario file);
- ``surface_only``: it measures only at the surface (the GPS: not watched for staleness,
  left out of the underwater observability suites);
- ``observes``: the 6-DOF state indices it measures (docs/design.md, Conventions: x, y, z
  0-2, phi, theta, psi 3-5, u, v, w 6-8, p, q, r 9-11); :meth:`output_rows` builds the
  observability analysis's rows of C from them, and a sensor of body velocities makes the
  filter use its velocity-aided error form (:func:`wievle_ocp.estimation.ekf.velocity_aided`);
- ``rate_hz`` and :meth:`noise_covariance`: its sample rate and the R the filter uses;
- :meth:`sampler`: the seeded, stateful model that turns true states into readings (its
  ``measure(states, t, seabed_depth_m) -> (values (j, dim), valid (j,) or None)``);
- :meth:`h`: the measurement model h(x) of the filter's nominal state and its Jacobian
  (dim, 17) with respect to the error state (:mod:`wievle_ocp.estimation.error_state`).

Registering it (:func:`register`) is all it takes for
:class:`~wievle_ocp.estimation.sensors.SensorRig`
to sample it, :class:`~wievle_ocp.estimation.ekf.InsEkf` to gate and fuse it, the scenario's
``[[sensor_fault]]`` and ``[failsafe] sensors`` to name it and the studies to count its
rows and NIS. What it cannot add by itself is a state of its own in the filter (a bias the
filter should estimate, like the depth offset and the compass bias): that is a new
component of the error state (``estimation/ekf.py``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, ClassVar, Protocol, TypeVar

import numpy as np

from wievle_ocp.models.validation import InputError

BODY_VELOCITY = (6, 7, 8)   # u, v, w in the 6-DOF state
N_STATES_6DOF = 12


class SensorModel(Protocol):
    """The seeded, stateful part of a sensor (what :meth:`AidingSensor.sampler` returns)."""

    def measure(self, states: np.ndarray, t: np.ndarray, seabed_depth_m: float
                ) -> tuple[np.ndarray, np.ndarray | None]:
        """Readings (j, dim) of the true 6-DOF states (j, 12) at times t (j,) [s], and which
        of them are valid (None: all)."""
        ...


class AidingSensor(ABC):
    """Base of an aiding sensor (module docstring); subclasses are frozen dataclasses with
    a ``rate_hz`` field and the figures their models need."""

    name: ClassVar[str]
    dim: ClassVar[int]
    observes: ClassVar[tuple[int, ...]]
    angle: ClassVar[bool] = False
    surface_only: ClassVar[bool] = False
    rate_hz: float

    @abstractmethod
    def noise_covariance(self) -> np.ndarray:
        """Measurement covariance R (dim, dim) the filter uses."""

    @property
    @abstractmethod
    def noisy(self) -> bool:
        """Whether the readings carry white noise (a frozen reading can then be detected)."""

    @abstractmethod
    def sampler(self, seed: np.random.SeedSequence) -> SensorModel:
        """The sensor's model with its random streams (and per-run errors) drawn from seed."""

    @abstractmethod
    def h(self, nav: Any) -> tuple[np.ndarray, np.ndarray]:
        """Predicted measurement (dim,) of a :class:`~wievle_ocp.estimation.ekf.NavState` and its
        Jacobian (dim, 17) with respect to the error state."""

    @abstractmethod
    def ideal(self) -> AidingSensor:
        """The same sensor without errors (noise-free checks)."""

    def output_rows(self) -> np.ndarray:
        """Its rows (dim, 12) of the linearised output matrix C on the 6-DOF state: the unit
        rows of ``observes`` (every shipped sensor measures states directly)."""
        return np.eye(N_STATES_6DOF)[list(self.observes)]


S = TypeVar("S", bound=AidingSensor)

# The registry: name -> the sensor with its default figures, in registration order (which
# is also the order of the sensors' random streams,
# :class:`wievle_ocp.estimation.sensors.SensorRig`).
AIDING_SENSORS: dict[str, AidingSensor] = {}


def register(sensor: S) -> S:
    """Add a sensor (with its default figures) to :data:`AIDING_SENSORS`.

    Raises
    ------
    InputError
        The name is taken ("imu" is the propagation input's).
    """
    if sensor.name in AIDING_SENSORS or sensor.name == "imu":
        raise InputError(f"{type(sensor).__name__}: sensor name {sensor.name!r} is taken")
    AIDING_SENSORS[sensor.name] = sensor
    return sensor
