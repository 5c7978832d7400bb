"""One reader for a vehicle's log, telemetry (``.tlog``) or DataFlash (``.BIN``).

:func:`read_log` tells the format by the file's first bytes (a DataFlash log starts with a
record header, 0xA3 0x95; anything else is read as a tlog), reads it whole
(:mod:`~wievle_ocp.vehicle_logs.telemetry`, :mod:`~wievle_ocp.vehicle_logs.dataflash`) and
derives the channels the toolkit uses, each on its own message's autopilot times:

===============  ======================================  ======================================
channel          tlog                                    DataFlash
===============  ======================================  ======================================
depth [m]        SCALED_PRESSURE{,2,3} of the depth      BARO[i].Press, i = ``BARO_PRIMARY``
                 baro (``BARO_PRIMARY``), press_abs
attitude [rad]   ATTITUDE roll, pitch, yaw               ATT Roll, Pitch, Yaw [deg]
rates [rad/s]    ATTITUDE rollspeed, pitchspeed,         IMU[0] (or IMU) GyrX, GyrY, GyrZ
                 yawspeed
velocity [m/s]   LOCAL_POSITION_NED vx, vy, vz (NED)     XKF1[0] (or NKF1) VN, VE, VD
pwm [us]         SERVO_OUTPUT_RAW servo{n}_raw of each   RCOU C{n} of each motor's channel
                 motor's channel n (``SERVOn_FUNCTION``)
position [m]     LOCAL_POSITION_NED x, y                 XKF1[0] PN, PE
ArduSub depth    LOCAL_POSITION_NED z, else -VFR_HUD     XKF1[0] PD
                 alt (the autopilot's own estimate)
===============  ======================================  ======================================

Depth is computed from the pressure with the logged ground pressure and specific gravity
(:mod:`~wievle_ocp.vehicle_logs.params`), never an assumed sea-level pressure where the log
has one.
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wievle_ocp.models.rotations import wrap_angle
from wievle_ocp.vehicle_logs.dataflash import HEAD, read_dataflash
from wievle_ocp.vehicle_logs.errors import LogError
from wievle_ocp.vehicle_logs.frames import Skip
from wievle_ocp.vehicle_logs.params import LoggedParams
from wievle_ocp.vehicle_logs.raw import RawLog
from wievle_ocp.vehicle_logs.series import Series
from wievle_ocp.vehicle_logs.telemetry import read_telemetry

# ArduPilot's version banner, or the one wievle sim --tlog writes (identification/tlog.py)
_FIRMWARE = re.compile(r"^((?:Ardu\w+|APM:\w+) V\d[^(]*|wievle-ocp \S+ sim)")
_FRAME = re.compile(r"^Frame: (\S+)")


@dataclass(frozen=True)
class Channels:
    """The channels derived from the messages (module docstring), None where the log lacks
    the message. Field names: depth ``z`` [m, down]; attitude ``roll``, ``pitch``, ``yaw``
    [rad]; rates ``p``, ``q``, ``r`` [rad/s]; velocity ``vn``, ``ve``, ``vd`` [m/s, NED];
    pwm ``motor_1`` .. ``motor_n`` [us]; position ``x``, ``y`` [m, north, east: the EKF's];
    ardusub_depth ``z`` [m]."""

    depth: Series | None
    attitude: Series | None
    rates: Series | None
    velocity_ned: Series | None
    pwm: Series | None
    position: Series | None
    ardusub_depth: Series | None


@dataclass(frozen=True)
class VehicleLog:
    """A vehicle's log, read whole.

    Attributes
    ----------
    path : str
    format : str
        ``"tlog"`` or ``"dataflash"``.
    vehicle : (int, int) or None
        The vehicle's MAVLink (system, component) in a tlog.
    firmware : str
        From the first STATUSTEXT / MSG naming it (``"ArduSub V4.1.1 BETA5"``, or
        ``"wievle-ocp 0.2.0 sim"`` for a simulated run), else ``"unknown"``.
    frame : str
        ``FRAME_CONFIG`` by name, else the firmware's ``Frame:`` message, else
        ``"unknown"``.
    params : LoggedParams
    messages : mapping of str to Series
        Every message type of the vehicle, on the autopilot clock.
    channels : Channels
    sources : mapping of (int, int) to int
        Valid frames per (system, component).
    skipped : mapping of Skip to int
        Frames skipped per reason and source.
    skipped_bytes : int
    warnings : tuple of str
        Values the log lacks and a default stands in for.
    """

    path: str
    format: str
    vehicle: tuple[int, int] | None
    firmware: str
    frame: str
    params: LoggedParams
    messages: Mapping[str, Series]
    channels: Channels
    sources: Mapping[tuple[int, int], int]
    skipped: Mapping[Skip, int]
    skipped_bytes: int
    warnings: tuple[str, ...]

    @property
    def start_s(self) -> float:
        """Earliest autopilot time in the log [s]."""
        return min(float(s.t[0]) for s in self.messages.values() if len(s))

    @property
    def end_s(self) -> float:
        """Latest autopilot time in the log [s]."""
        return max(float(s.t[-1]) for s in self.messages.values() if len(s))

    @property
    def duration_s(self) -> float:
        """Time from the first to the last message [s]."""
        return self.end_s - self.start_s

    @property
    def motors(self) -> int:
        """Number of motors (output channels with a Motor function)."""
        return len(self.params.motor_channels)

    def skipped_by_reason(self) -> dict[str, int]:
        """Skipped frames per reason."""
        out: dict[str, int] = {}
        for skip, n in self.skipped.items():
            out[skip.reason] = out.get(skip.reason, 0) + n
        return out


def read_log(path: str | Path, sysid: int | None = None) -> VehicleLog:
    """Read a ``.tlog`` or ``.BIN`` log (module docstring).

    Parameters
    ----------
    path : str or Path
    sysid : int, optional
        The vehicle's MAVLink system id in a tlog with several submarines.

    Raises
    ------
    LogError
        The file is missing, empty, not a log, holds no (or two) submarine autopilots, or
        its autopilot clock runs back; one line naming the file and the problem.
    """
    path = Path(path)
    if not path.is_file():
        raise LogError(f"{path}: file not found" if not path.exists() else f"{path}: not a file")
    data = path.read_bytes()
    if not data:
        raise LogError(f"{path}: empty file")
    raw = read_dataflash(path) if data.startswith(HEAD) else read_telemetry(path, data, sysid)
    params = LoggedParams(raw.params)
    firmware = next((m.group(1).strip() for t in raw.texts if (m := _FIRMWARE.match(t))),
                    "unknown")
    if raw.format == "dataflash" and firmware != "unknown" and \
            not firmware.startswith("ArduSub"):
        raise LogError(f"{path}: not an ArduSub log (firmware {firmware})")
    frame = params.frame or next(
        (m.group(1) for t in raw.texts if (m := _FRAME.match(t))), "unknown")
    notes = tuple(params.warnings())
    for note in notes:
        warnings.warn(f"{path}: {note}", stacklevel=2)
    return VehicleLog(str(path), raw.format, raw.vehicle, firmware, frame, params,
                      raw.messages, _channels(raw, params), raw.sources, raw.skipped,
                      raw.skipped_bytes, notes)


def _pick(messages: Mapping[str, Series], *names: str) -> Series | None:
    return next((messages[n] for n in names if n in messages and len(messages[n])), None)


def _derived(series: Series | None, columns: Mapping[str, tuple[str, float]]
             ) -> Series | None:
    """``series`` with fields renamed and scaled: {new: (old, factor)}; None if absent or a
    field is missing."""
    if series is None or any(old not in series.fields for old, _ in columns.values()):
        return None
    return Series(series.t, {new: series[old] * k for new, (old, k) in columns.items()})


def _channels(raw: RawLog, params: LoggedParams) -> Channels:
    m = raw.messages
    baro = params.depth_baro
    deg = np.pi / 180.0
    if raw.format == "tlog":
        pressure = _derived(_pick(m, ("SCALED_PRESSURE", "SCALED_PRESSURE2",
                                      "SCALED_PRESSURE3")[min(baro, 2)]),
                            {"p": ("press_abs", 100.0)})
        attitude = _derived(_pick(m, "ATTITUDE"), {"roll": ("roll", 1.0),
                                                   "pitch": ("pitch", 1.0),
                                                   "yaw": ("yaw", 1.0)})
        rates = _derived(_pick(m, "ATTITUDE"), {"p": ("rollspeed", 1.0),
                                                "q": ("pitchspeed", 1.0),
                                                "r": ("yawspeed", 1.0)})
        velocity = _derived(_pick(m, "LOCAL_POSITION_NED"),
                            {"vn": ("vx", 1.0), "ve": ("vy", 1.0), "vd": ("vz", 1.0)})
        pwm = _derived(_pick(m, "SERVO_OUTPUT_RAW"),
                       {f"motor_{k}": (f"servo{ch}_raw", 1.0)
                        for k, ch in enumerate(params.motor_channels, 1)})
        position = _derived(_pick(m, "LOCAL_POSITION_NED"), {"x": ("x", 1.0), "y": ("y", 1.0)})
        own = _derived(_pick(m, "LOCAL_POSITION_NED"), {"z": ("z", 1.0)}) or \
            _derived(_pick(m, "VFR_HUD"), {"z": ("alt", -1.0)})
    else:
        pressure = _derived(_pick(m, f"BARO[{baro}]", "BARO" if baro == 0 else ""),
                            {"p": ("Press", 1.0)})
        attitude = _derived(_pick(m, "ATT"), {"roll": ("Roll", deg), "pitch": ("Pitch", deg),
                                              "yaw": ("Yaw", deg)})
        if attitude is not None:  # DataFlash yaw is 0..360 deg; the toolkit's (-pi, pi]
            attitude = Series(attitude.t, {**attitude.fields,
                                           "yaw": wrap_angle(attitude["yaw"])})
        rates = _derived(_pick(m, "IMU[0]", "IMU"), {"p": ("GyrX", 1.0), "q": ("GyrY", 1.0),
                                                     "r": ("GyrZ", 1.0)})
        ekf = _pick(m, "XKF1[0]", "NKF1[0]", "XKF1", "NKF1")
        velocity = _derived(ekf, {"vn": ("VN", 1.0), "ve": ("VE", 1.0), "vd": ("VD", 1.0)})
        pwm = _derived(_pick(m, "RCOU"), {f"motor_{k}": (f"C{ch}", 1.0)
                                          for k, ch in enumerate(params.motor_channels, 1)})
        position = _derived(ekf, {"x": ("PN", 1.0), "y": ("PE", 1.0)})
        own = _derived(ekf, {"z": ("PD", 1.0)})
    depth = None if pressure is None else Series(pressure.t,
                                                 {"z": params.depth_m(pressure["p"])})
    if pwm is not None and not pwm.fields:
        pwm = None
    return Channels(depth, attitude, rates, velocity, pwm, position, own)
