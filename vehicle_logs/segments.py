"""Which stretches of a log are usable for identification, and why the others are not.

The grid is the attitude stream's own instants, the depth and PWM on it as
:func:`~wievle_ocp.vehicle_logs.samples.on_attitude_grid` puts them (within their own
sample interval, NaN beyond; the PWM held). Each instant is refused, first reason first,
for:

=====================  ====================================================================
``stream missing: X``  channel X (depth, pwm, attitude) has no sample within
                       :data:`~wievle_ocp.vehicle_logs.series.GAP_INTERVALS` of its
                       own median interval
``at the surface``     depth < :data:`SURFACE_DEPTH_M`: the hull is not fully submerged,
                       so buoyancy and drag are not those of the model
``PWM at neutral``     every motor within :data:`NEUTRAL_BAND_US` of neutral: no thrust,
                       nothing to identify from
``too short``          a usable run shorter than :data:`MIN_SEGMENT_S`
=====================  ====================================================================
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wievle_ocp.vehicle_logs.log import VehicleLog
from wievle_ocp.vehicle_logs.samples import on_attitude_grid

# ASSUMED: 0.1 m is three times the depth's wander at rest in the ArduSub logs (3.3 cm);
# a surfaced vehicle's sensor sits within it.
SURFACE_DEPTH_M = 0.1
# Blue Robotics Basic ESC: deadband 1500 +- 25 us (its documentation).
NEUTRAL_BAND_US = 25.0
# ASSUMED: fewer than 10 samples of 2 Hz telemetry is too little to fit a time constant.
MIN_SEGMENT_S = 5.0


@dataclass(frozen=True)
class Stretch:
    """A stretch of the log [t0, t1] (autopilot time [s]); ``reason`` is "" when it is
    usable for identification."""

    t0: float
    t1: float
    reason: str

    @property
    def usable(self) -> bool:
        return not self.reason


def stretches(log: VehicleLog) -> list[Stretch]:
    """The log cut into stretches, each usable or refused with its reason (module
    docstring), on the attitude grid (the whole log is one stretch without one)."""
    ch = log.channels
    if ch.attitude is None or len(ch.attitude) < 2:
        return [Stretch(log.start_s, log.end_s, "stream missing: attitude")]
    s = on_attitude_grid(log)
    depth, pwm = s.state[:, 2], s.pwm
    reason = np.full(len(s.t), "", dtype=object)
    if pwm.shape[1] == 0:
        reason[:] = "stream missing: pwm"
    for bad, why in ((np.isnan(depth), "stream missing: depth"),
                     (np.isnan(pwm).any(axis=1), "stream missing: pwm"),
                     (depth < SURFACE_DEPTH_M, "at the surface"),
                     ((np.abs(pwm - log.params.pwm_neutral_us) <= NEUTRAL_BAND_US).all(axis=1),
                      "PWM at neutral")):
        reason[(reason == "") & bad] = why
    return _runs(s.t, reason)


def _runs(grid: np.ndarray, reason: np.ndarray) -> list[Stretch]:
    """Runs of equal reason as stretches; usable runs under MIN_SEGMENT_S become
    ``too short`` (and merge with neighbours of that reason)."""
    out: list[Stretch] = []
    start = 0
    for k in range(1, len(grid) + 1):
        if k == len(grid) or reason[k] != reason[start]:
            t0, t1 = float(grid[start]), float(grid[k - 1])
            why = reason[start] or ("too short" if t1 - t0 < MIN_SEGMENT_S else "")
            if out and out[-1].reason == why and why:
                out[-1] = Stretch(out[-1].t0, t1, why)
            else:
                out.append(Stretch(t0, t1, why))
            start = k
    return out

