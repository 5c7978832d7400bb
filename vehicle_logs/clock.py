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
  arrival = boot + offset + latency, with latency >= 0, so in each :data:`WINDOW_S` of
  arrival time the largest (boot - arrival) (the least delayed frame) is the offset there;
  offsets are interpolated linearly between windows' centres and held beyond. The error of
  a placed message is then the link's latency jitter (tens of ms over a serial or UDP
  link), well inside the 2-20 Hz sample intervals of telemetry.
"""

from __future__ import annotations

import numpy as np
from wievle_ocp.vehicle_logs.errors import LogError

WINDOW_S = 10.0
USEC_AGREEMENT_S = 5.0
UINT32_US_S = 2.0**32 * 1e-6
REBOOT_S = 5.0  # a boot clock that runs back by more than this: the autopilot rebooted


class ArrivalToBoot:
    """Map arrival times [s] onto the autopilot's boot clock [s] (module docstring).

    Parameters
    ----------
    arrival_s, boot_s : (n,) arrays
        Both clocks of the frames that carry an autopilot time.
    source : str
        The file, named in errors.

    Raises
    ------
    LogError
        No frame carries ``time_boot_ms``, or the boot clock runs back (a reboot).
    """

    def __init__(self, arrival_s: np.ndarray, boot_s: np.ndarray, source: str) -> None:
        if len(arrival_s) == 0:
            raise LogError(f"{source}: no message of the vehicle carries the autopilot's "
                           "time (time_boot_ms)")
        order = np.argsort(arrival_s, kind="stable")
        arrival_s, boot_s = arrival_s[order], boot_s[order]
        back = np.flatnonzero(np.diff(boot_s) < -REBOOT_S)
        if back.size:
            k = back[0]
            raise LogError(f"{source}: the autopilot's clock runs back from "
                           f"{boot_s[k]:.1f} s to {boot_s[k + 1]:.1f} s (a reboot); split the "
                           "log at the reboot")
        bins = np.floor((arrival_s - arrival_s[0]) / WINDOW_S).astype(int)
        offsets = boot_s - arrival_s
        self._centre = np.array([arrival_s[bins == b].mean() for b in np.unique(bins)])
        self._offset = np.array([offsets[bins == b].max() for b in np.unique(bins)])

    def __call__(self, arrival_s: np.ndarray) -> np.ndarray:
        """Boot time [s] of frames that arrived at ``arrival_s`` [s]."""
        return arrival_s + np.interp(arrival_s, self._centre, self._offset)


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
