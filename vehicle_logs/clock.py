"""The autopilot's clock for every message of a tlog.

A tlog holds two clocks that must not be mixed: the autopilot's (``time_boot_ms``,
``time_usec``: time since it booted, stamped when the sample was taken) and the ground
station's arrival time (wall clock, after the link's latency). Every series of a
:class:`~wievle_ocp.vehicle_logs.log.VehicleLog` is on the autopilot's clock:

- ``time_boot_ms`` (uint32 ms) is used as it is (it wraps after 49.7 days of uptime).
- ``time_usec`` is, by the MAVLink definition, either time since boot or Unix time (GPS
  messages, or 0 without a fix). A message type's ``time_usec`` is taken as boot time when
  its median differs from the arrival clock mapped onto boot time (below) by less than
  :data:`USEC_AGREEMENT_S`; otherwise the type is placed like a message without time.
  Where the field is a uint32 (SERVO_OUTPUT_RAW), it wraps every 2^32 us = 71.6 min; each
  sample's number of wraps is the one that brings it nearest the mapped arrival time, so a
  log that starts after a wrap is placed right too.
- A message with no autopilot time (VFR_HUD, HEARTBEAT, PARAM_VALUE, ...) is placed by
  mapping its arrival time onto boot time, rather than dropped: its rate and its values are
  then on the one clock. The mapping comes from the messages that carry both clocks:
  arrival = boot + offset + latency, with latency >= 0, so in each stretch of frames the
  largest (boot - arrival) (the least delayed frame) is the offset there. A stretch is
  :data:`WINDOW_S` of boot time, and a new one starts where the offset steps (the ground
  station's clock was set); a frame takes the offset of the stretch it lies in by its
  position in the file (the order the frames were recorded in, monotone whatever the
  ground station's clock did). A frame whose offset is more than :data:`STAMP_OUTLIER_S`
  from the running median of its :data:`STAMP_WINDOW` neighbours' has a corrupt arrival
  stamp (the frame's checksum does not cover the stamp) and is left out of the mapping.
  The error of a placed message is then its own latency above the stretch's least, plus
  the clocks' drift over one stretch (1 ms at 100 ppm): tens of ms over a serial or UDP
  link, well inside the 2-20 Hz sample intervals of telemetry.
- A boot clock that runs back by more than :data:`REBOOT_S` in file order is a reboot:
  one log would hold two boot clocks, so it is refused.
"""

from __future__ import annotations

import numpy as np

from wievle_ocp.vehicle_logs.errors import LogError
from wievle_ocp.vehicle_logs.series import running_median

WINDOW_S = 10.0
USEC_AGREEMENT_S = 5.0
UINT32_US_S = 2.0**32 * 1e-6
REBOOT_S = 5.0  # a boot clock that runs back by more than this: the autopilot rebooted
STAMP_WINDOW = 17
STAMP_OUTLIER_S = 1.0  # latency spikes stay under it; a corrupt stamp is off by far more


class ArrivalToBoot:
    """Map arrival times [s] onto the autopilot's boot clock [s] (module docstring).

    Parameters
    ----------
    position : (n,) array
        The frames' positions in the file (increasing) that carry an autopilot time.
    arrival_s, boot_s : (n,) arrays
        Their arrival and boot times.
    source : str
        The file, named in errors.

    Raises
    ------
    LogError
        No frame carries ``time_boot_ms``, or the boot clock runs back (a reboot).
    """

    def __init__(self, position: np.ndarray, arrival_s: np.ndarray, boot_s: np.ndarray,
                 source: str) -> None:
        if len(arrival_s) == 0:
            raise LogError(f"{source}: no message of the vehicle carries the autopilot's "
                           "time (time_boot_ms)")
        back = np.flatnonzero(np.diff(boot_s) < -REBOOT_S)
        if back.size:
            k = back[0]
            raise LogError(f"{source}: the autopilot's clock runs back from "
                           f"{boot_s[k]:.1f} s to {boot_s[k + 1]:.1f} s (a reboot); split the "
                           "log at the reboot")
        offsets = boot_s - arrival_s
        median = running_median(offsets, STAMP_WINDOW)
        good = np.abs(offsets - median) <= STAMP_OUTLIER_S
        position, boot_s, offsets, median = (a[good] for a in (position, boot_s, offsets,
                                                               median))
        window = np.floor((boot_s - boot_s[0]) / WINDOW_S)
        first = np.flatnonzero(np.r_[True, (np.diff(window) != 0)
                                     | (np.abs(np.diff(median)) > STAMP_OUTLIER_S)])
        self._start = position[first]
        self._offset = np.maximum.reduceat(offsets, first)

    def __call__(self, position: np.ndarray, arrival_s: np.ndarray) -> np.ndarray:
        """Boot time [s] of the frames at ``position`` in the file that arrived at
        ``arrival_s`` [s]."""
        k = np.clip(np.searchsorted(self._start, position, side="right") - 1, 0, None)
        return arrival_s + self._offset[k]


def time_usec_seconds(raw_us: np.ndarray, mapped_s: np.ndarray, uint32: bool
                      ) -> np.ndarray | None:
    """``time_usec`` on the boot clock [s], or None if it is not boot time (module
    docstring).

    Parameters
    ----------
    raw_us : (n,) array
        The field as logged [us].
    mapped_s : (n,) array
        The same frames' arrival times mapped onto boot time [s].
    uint32 : bool
        The field is a uint32 that wraps every 2^32 us.
    """
    t = np.asarray(raw_us, dtype=float) * 1e-6
    if uint32:
        t = t + np.round((mapped_s - t) / UINT32_US_S) * UINT32_US_S
    if not np.median(np.abs(t - mapped_s)) < USEC_AGREEMENT_S:
        return None
    return t
