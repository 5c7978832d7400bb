"""The ``estimator`` entry of a scenario file: which state the controllers see.

::

    estimator = "ekf"                 # or "truth" (the default: controllers see the plant)

    [estimator]                       # or as a table, every key optional
    kind = "ekf"                      # "truth" | "ekf"
    imu = "mems"                      # "mems" (ICM-20602 class) | "tactical" (ADIS16495)
    suite = "imu+depth+compass+dvl"   # "imu" | "imu+depth+compass" | "imu+depth+compass+dvl"
    gps = "nominal"                   # "nominal" | "flicker" (dropouts, on/off, outliers)
    flicker_start_s = 0.0             # the GPS condition acts from this time [s]
    imu_hz = 100.0                    # IMU sample rate: the filter's propagation rate [Hz]
    seed = 0                          # every sensor error comes from this seed
    seabed_depth_m = 15.0             # flat seabed under the DVL [m]

This module depends on nothing in the harness, so scenario loading can validate the entry
(of ``models/`` it uses only the leaf :mod:`wievle_ocp.models.validation`).
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any

from wievle_ocp.estimation.sensors import GPS_CONDITIONS, IMU_PRESETS, SUITES, SensorSpecs
from wievle_ocp.models.validation import Fields, InputError

ESTIMATORS = ("truth", "ekf")


class EstimatorConfigError(InputError):
    """An ``estimator`` entry is invalid; the message names the field."""


@dataclass(frozen=True)
class EstimatorConfig:
    """A validated ``estimator`` entry (see the module docstring for the keys).

    Raises
    ------
    EstimatorConfigError
        On an unknown name or a bad number; the message starts with the field.
    """

    kind: str = "truth"
    imu: str = "mems"
    suite: str = "imu+depth+compass+dvl"
    gps: str = "nominal"
    flicker_start_s: float = 0.0
    imu_hz: float = 100.0
    seed: int = 0
    seabed_depth_m: float = 15.0

    def __post_init__(self) -> None:
        check = Fields(error=EstimatorConfigError)
        for name, allowed in (("kind", ESTIMATORS), ("imu", IMU_PRESETS), ("suite", SUITES),
                              ("gps", GPS_CONDITIONS)):
            check.choice(getattr(self, name), allowed, name)
        check.number(self.flicker_start_s, "flicker_start_s", non_negative=True, unit="s")
        check.number(self.imu_hz, "imu_hz", positive=True, unit="Hz")
        check.number(self.seabed_depth_m, "seabed_depth_m", positive=True, unit="m")
        check.number(self.seed, "seed", integer=True, non_negative=True)

    def specs(self) -> SensorSpecs:
        """The sensors this entry describes."""
        specs = SensorSpecs.preset(self.imu, self.suite, self.gps,
                                   seabed_depth_m=float(self.seabed_depth_m))
        return specs.with_sensor(replace(specs.gps, flicker_start_s=float(self.flicker_start_s)))


def estimator_config(value: Any = None, where: str = "estimator") -> EstimatorConfig:
    """Validate a scenario's ``estimator`` entry: None, a kind string, or a table.

    Raises
    ------
    EstimatorConfigError
        Naming the field, e.g. ``estimator.imu: 'navy' is not one of [...]``.
    """
    if value is None:
        return EstimatorConfig()
    if isinstance(value, str):
        value = {"kind": value}
    check = Fields(error=EstimatorConfigError)
    check.table(value, where, [f.name for f in fields(EstimatorConfig)])
    try:
        return EstimatorConfig(**value)
    except EstimatorConfigError as exc:
        raise EstimatorConfigError(f"{where}.{exc}") from None
