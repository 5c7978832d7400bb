"""The ArduSub parameters a log carries (PARAM_VALUE in a tlog, PARM in a DataFlash log).

What the toolkit reads from them (ArduSub 4.1 parameter reference,
https://ardupilot.org/sub/docs/parameters.html):

=====================  ========================================================================
``FRAME_CONFIG``       the thruster layout (:data:`FRAMES`)
``SERVOn_FUNCTION``    33..40 = Motor1..Motor8: output channel n drives motor k = value - 32
``MOT_PWM_MIN/MAX``    the ESC pulse range [us]; neutral (zero thrust) is its middle
``BARO_PRIMARY``       the barometer ArduSub takes depth from (0-based): ArduSub makes the
                       external water-pressure sensor (a Bar30) the primary one
``BAROn_GND_PRESS``    that sensor's pressure at the surface [Pa], taken when it was
                       calibrated (n = ``BARO_PRIMARY`` + 1)
``BARO_SPEC_GRAV``     the water's specific gravity (1.0 fresh, 1.024 sea water)
=====================  ========================================================================

Where the log lacks one, the value the firmware would default to is used, with a warning
naming it (:meth:`LoggedParams.warnings`); the ground pressure then is
:data:`ASSUMED_GROUND_PRESSURE_PA`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

# ArduSub's AP_Motors6DOF sub_frame_t (libraries/AP_Motors/AP_Motors6DOF.h)
FRAMES = {0: "BLUEROV1", 1: "VECTORED", 2: "VECTORED_6DOF", 3: "VECTORED_6DOF_90DEG",
          4: "SIMPLEROV_3", 5: "SIMPLEROV_4", 6: "SIMPLEROV_5", 7: "CUSTOM"}
MOTOR_FUNCTIONS = range(33, 41)  # SERVOn_FUNCTION Motor1..Motor8
ASSUMED_GROUND_PRESSURE_PA = 101325.0  # ASSUMED where the log has none: standard atmosphere
# AP_Baro's depth of a water-pressure sensor (libraries/AP_Baro/AP_Baro.cpp, update()):
# (ground_pressure - pressure) / 9800 / specific_gravity, "9800 Pascal/m depth in water".
WATER_PA_PER_M = 9800.0


@dataclass(frozen=True)
class LoggedParams:
    """The parameters logged in a file, last value of each name.

    Attributes
    ----------
    values : mapping of str to float
    """

    values: Mapping[str, float]

    def get(self, name: str) -> float | None:
        """The logged value, or None (also for a non-finite one: a DataFlash record has no
        checksum, so a corrupt PARM can hold anything)."""
        value = self.values.get(name)
        return value if value is not None and math.isfinite(value) else None

    @property
    def frame(self) -> str | None:
        """``FRAME_CONFIG`` by name (the number where ArduSub defines none); None if absent."""
        value = self.get("FRAME_CONFIG")
        return None if value is None else FRAMES.get(int(value), str(int(value)))

    @property
    def motor_channels(self) -> tuple[int, ...]:
        """Output channel (1-based) of motor 1, 2, ... in motor order, from
        ``SERVOn_FUNCTION``."""
        by_motor = {}
        for n in range(1, 33):
            function = self.get(f"SERVO{n}_FUNCTION")
            if function is not None and int(function) in MOTOR_FUNCTIONS:
                by_motor[int(function) - 32] = n
        return tuple(by_motor[k] for k in sorted(by_motor))

    @property
    def pwm_range_us(self) -> tuple[float, float]:
        """(``MOT_PWM_MIN``, ``MOT_PWM_MAX``) [us]; ArduSub's defaults 1100, 1900."""
        return (self.get("MOT_PWM_MIN") or 1100.0, self.get("MOT_PWM_MAX") or 1900.0)

    @property
    def pwm_neutral_us(self) -> float:
        """Zero-thrust pulse width [us]: the middle of the PWM range."""
        lo, hi = self.pwm_range_us
        return 0.5 * (lo + hi)

    @property
    def depth_baro(self) -> int:
        """0-based index of the barometer ArduSub takes depth from (``BARO_PRIMARY``)."""
        return int(self.get("BARO_PRIMARY") or 0)

    @property
    def ground_pressure_pa(self) -> float:
        """The depth sensor's surface pressure [Pa] (``BAROn_GND_PRESS``), else the
        ASSUMED standard atmosphere."""
        value = self.get(f"BARO{self.depth_baro + 1}_GND_PRESS")
        return float(value) if value else ASSUMED_GROUND_PRESSURE_PA

    @property
    def ground_pressure_assumed(self) -> bool:
        """True when the log has no ground pressure for the depth sensor."""
        return not self.get(f"BARO{self.depth_baro + 1}_GND_PRESS")

    @property
    def specific_gravity(self) -> float:
        """``BARO_SPEC_GRAV``; 1.0 (fresh water, ArduSub's default) where absent."""
        return self.get("BARO_SPEC_GRAV") or 1.0

    def depth_m(self, pressure_pa: np.ndarray) -> np.ndarray:
        """Depth [m] below the surface from the depth sensor's absolute pressure [Pa]:
        (p - p_ground) / (9800 Pa/m x specific gravity), ArduSub's own conversion
        (:data:`WATER_PA_PER_M`), so the depth is the one the autopilot works with."""
        return (pressure_pa - self.ground_pressure_pa) / (
            WATER_PA_PER_M * self.specific_gravity)

    def warnings(self) -> list[str]:
        """One line per value the log lacks and a default stands in for."""
        out = []
        name = f"BARO{self.depth_baro + 1}_GND_PRESS"
        if self.ground_pressure_assumed:
            out.append(f"{name}: not in the log; depth assumes the sensor was tared at "
                       f"{ASSUMED_GROUND_PRESSURE_PA:.0f} Pa (ASSUMED)")
        for key, default in (("BARO_SPEC_GRAV", "1.0 (fresh water)"),
                             ("MOT_PWM_MIN", "1100 us"), ("MOT_PWM_MAX", "1900 us")):
            if self.get(key) is None:
                out.append(f"{key}: not in the log; {default} assumed")
        if not self.motor_channels:
            out.append("SERVOn_FUNCTION: no output channel is a motor (33..40) in the log")
        return out
