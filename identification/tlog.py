"""MAVLink telemetry logs (``.tlog``): export a simulated run, read a vehicle's log.

Why ``pymavlink``: a ``.tlog`` is what QGroundControl and MAVProxy record from an
ArduSub vehicle: every MAVLink frame as it arrived, each preceded by its arrival time
(8 bytes, big-endian microseconds since the Unix epoch). pymavlink is the MAVLink
project's own Python implementation, generated from the message definitions, so it packs
and checks (CRC, ``ardupilotmega`` dialect with its ``CRC_EXTRA``) the frames exactly as the
autopilot and the ground stations do; writing the encoder by hand would duplicate the
definitions and risk logs no ground station reads.

The messages, one set per logged sample (and a HEARTBEAT each second):

========================  ===================================================================
ATTITUDE                  roll, pitch, yaw [rad]; rollspeed, pitchspeed, yawspeed = p, q, r
SCALED_PRESSURE2          press_abs [hPa] = (SURFACE_PRESSURE_PA + rho g z) / 100 (the Bar30)
VFR_HUD                   alt = -z [m], climb [m/s], heading [deg]
SCALED_IMU2               specific force [mG] from the logged velocities, gyro [mrad/s]
LOCAL_POSITION_NED        x, y, z [m], NED velocity R nu [m/s] (the DVL-aided position)
SERVO_OUTPUT_RAW          servo1..4_raw = ESC pulse widths of thrusters 1..4 [us], uint16
========================  ===================================================================

The reader builds the sample grid from SERVO_OUTPUT_RAW (the input) and takes each
channel from the message nearest in time within half a sample interval (NaN otherwise, a
missing sample): depth from SCALED_PRESSURE2, else VFR_HUD; attitude and rates from
ATTITUDE (float, finer than SCALED_IMU2's mrad/s, which is the fallback for the rates);
body velocity = R^T v_NED from LOCAL_POSITION_NED and the ATTITUDE of the same instant.
"""

from __future__ import annotations

import math
import struct
from collections import defaultdict
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav
from wievle_ocp.identification.flight_log import FlightLog, LogError, clean
from wievle_ocp.models.dynamics import STATE_NAMES_6DOF
from wievle_ocp.models.params import VehicleParams
from wievle_ocp.models.rotations import body_to_ned

SURFACE_PRESSURE_PA = 101325.0   # ASSUMED: the pressure the depth sensor was tared at
START_US = 1_700_000_000_000_000  # tlog arrival time of t = 0 (2023-11-14 22:13 UTC)
_V1, _V2 = 0xFE, 0xFD


def write_tlog(path: str | Path, columns: dict[str, np.ndarray],
               params: VehicleParams) -> Path:
    """Write a run's log as a MAVLink ``.tlog`` (module docstring: the messages).

    Parameters
    ----------
    path : str or Path
    columns : dict
        ``wievle sim`` timeseries columns (``SimResult.columns()`` or timeseries.npz):
        ``t_s``, the 6-DOF state names, ``pwm_1..4``.
    params : VehicleParams
        The plant (rho and g for the pressure).

    Returns
    -------
    Path
        ``path``.
    """
    path = Path(path)
    t = np.asarray(columns["t_s"], dtype=float)
    x = np.column_stack([columns[n] for n in STATE_NAMES_6DOF])
    pwm = np.column_stack([columns[f"pwm_{i}"] for i in range(1, 5)])
    R = body_to_ned(x[:, 3], x[:, 4], x[:, 5])
    v_ned = np.einsum("nij,nj->ni", R, x[:, 6:9])
    # specific force f = v_dot + omega x v - R^T g (Fossen 2021 eq. 14.3 without bias)
    v_dot = np.gradient(x[:, 6:9], t, axis=0)
    g = params.hydrostatics.g_m_s2
    f_b = (v_dot + np.cross(x[:, 9:12], x[:, 6:9])
           - np.einsum("nji,j->ni", R, np.array([0.0, 0.0, g])))
    rho_g = params.hydrostatics.rho_kg_m3 * g
    link = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    out = bytearray()

    def put(t_s: float, msg: mav.MAVLink_message) -> None:
        out.extend(struct.pack(">Q", START_US + int(round(t_s * 1e6))))
        out.extend(msg.pack(link))

    next_heartbeat = 0.0
    for k, tk in enumerate(t.tolist()):
        ms = int(round(tk * 1e3))
        if tk >= next_heartbeat:
            put(tk, link.heartbeat_encode(mav.MAV_TYPE_SUBMARINE, mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                          0, 0, mav.MAV_STATE_ACTIVE))
            next_heartbeat += 1.0
        z, (phi, theta, psi), (p, q, r) = x[k, 2], x[k, 3:6], x[k, 9:12]
        put(tk, link.attitude_encode(ms, phi, theta, psi, p, q, r))
        put(tk, link.scaled_pressure2_encode(
            ms, (SURFACE_PRESSURE_PA + rho_g * z) / 100.0, 0.0, 2000))
        put(tk, link.vfr_hud_encode(float(np.hypot(*v_ned[k, :2])), float(np.hypot(*v_ned[k, :2])),
                                    int(round(math.degrees(psi))) % 360, 0, -z, -v_ned[k, 2]))
        acc = np.clip(np.round(f_b[k] / g * 1e3), -32768, 32767).astype(int)
        gyro = np.clip(np.round(x[k, 9:12] * 1e3), -32768, 32767).astype(int)
        put(tk, link.scaled_imu2_encode(ms, *acc.tolist(), *gyro.tolist(), 0, 0, 0, 2000))
        put(tk, link.local_position_ned_encode(ms, *x[k, 0:3].tolist(), *v_ned[k].tolist()))
        servo = np.clip(np.round(pwm[k]), 0, 65535).astype(int).tolist()
        put(tk, link.servo_output_raw_encode(int(round(tk * 1e6)) & 0xFFFFFFFF, 0, *servo,
                                             0, 0, 0, 0))
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(bytes(out))
    return path


def _frames(path: Path, data: bytes) -> dict[str, list[tuple[float, mav.MAVLink_message]]]:
    """Every message of a tlog by type: [(arrival time [s], message), ...]."""
    link = mav.MAVLink(None)
    by_type: dict[str, list[tuple[float, mav.MAVLink_message]]] = defaultdict(list)
    pos = 0
    while pos < len(data):
        if len(data) - pos < 8 + 2:
            raise LogError(f"{path}: byte {pos}: truncated record ({len(data) - pos} bytes "
                           "left, no complete MAVLink header)")
        stamp = struct.unpack(">Q", data[pos:pos + 8])[0]
        magic, length = data[pos + 8], data[pos + 9]
        if magic == _V2:
            header, sig = 10, (13 if len(data) > pos + 10 and data[pos + 10] & 1 else 0)
            msgid_at = slice(pos + 8 + 7, pos + 8 + 10)
        elif magic == _V1:
            header, sig = 6, 0
            msgid_at = slice(pos + 8 + 5, pos + 8 + 6)
        else:
            raise LogError(f"{path}: byte {pos + 8}: not a MAVLink frame (start byte "
                           f"0x{magic:02x}; not a .tlog or a corrupt one)")
        size = header + length + 2 + sig
        raw_id = data[msgid_at]
        msgid = int.from_bytes(raw_id, "little") if len(raw_id) else -1
        name = mav.mavlink_map[msgid].msgname if msgid in mav.mavlink_map else f"msgid {msgid}"
        if pos + 8 + size > len(data):
            raise LogError(f"{path}: {name} at byte {pos}: truncated record "
                           f"({len(data) - pos - 8} of {size} bytes)")
        try:
            msg = link.decode(bytearray(data[pos + 8:pos + 8 + size]))
        except mav.MAVError as exc:
            raise LogError(f"{path}: {name} at byte {pos}: {exc}") from None
        by_type[msg.get_type()].append(((stamp - START_US) / 1e6, msg))
        pos += 8 + size
    return by_type


def _series(path: Path, by_type: dict, name: str, fields: tuple[str, ...],
            time_field: str = "time_boot_ms") -> tuple[np.ndarray, np.ndarray] | None:
    """(times [s], values (m, len(fields))) of one message type, sorted; None if absent."""
    msgs = by_type.get(name)
    if not msgs:
        return None
    scale = {"time_boot_ms": 1e-3, "time_usec": 1e-6}.get(time_field)
    t = np.array([getattr(m, time_field) * scale if scale else stamp for stamp, m in msgs])
    vals = np.array([[float(getattr(m, f)) for f in fields] for _, m in msgs])
    bad = np.argwhere(~np.isfinite(vals))
    if bad.size:
        i, j = bad[0]
        raise LogError(f"{path}: {name} at t = {t[i]:.3f} s: {fields[j]} is not finite")
    order = np.argsort(t, kind="stable")
    return t[order], vals[order]


def _nearest(grid: np.ndarray, series: tuple[np.ndarray, np.ndarray] | None,
             tol: float, n_fields: int) -> np.ndarray:
    """Values of ``series`` at the grid instants (nearest within ``tol``, else NaN)."""
    out = np.full((len(grid), n_fields), np.nan)
    if series is None:
        return out
    t, vals = series
    j = np.clip(np.searchsorted(t, grid), 1, len(t) - 1) if len(t) > 1 else np.zeros(
        len(grid), dtype=int)
    if len(t) > 1:
        j = np.where(np.abs(t[j - 1] - grid) <= np.abs(t[j] - grid), j - 1, j)
    ok = np.abs(t[j] - grid) <= tol
    out[ok] = vals[j[ok]]
    return out


def read_tlog(path: str | Path, params: VehicleParams) -> FlightLog:
    """Read a MAVLink ``.tlog`` into a :class:`FlightLog` (module docstring: the channels).

    Raises
    ------
    LogError
        A truncated record, a frame with a bad checksum or an unknown start byte, a message
        with a non-finite field, no SERVO_OUTPUT_RAW, no ATTITUDE, or no depth
        (SCALED_PRESSURE2 or VFR_HUD); the message names the file and the message type.
    """
    path = Path(path)
    by_type = _frames(path, path.read_bytes())
    servo = _series(path, by_type, "SERVO_OUTPUT_RAW",
                    ("servo1_raw", "servo2_raw", "servo3_raw", "servo4_raw"), "time_usec")
    if servo is None:
        raise LogError(f"{path}: SERVO_OUTPUT_RAW: no messages (the thrust commands are "
                       "needed)")
    attitude = _series(path, by_type, "ATTITUDE", ("roll", "pitch", "yaw", "rollspeed",
                                                   "pitchspeed", "yawspeed"))
    if attitude is None:
        raise LogError(f"{path}: ATTITUDE: no messages")
    grid, pwm = servo
    keep = np.r_[True, np.diff(grid) > 0.0]
    tol = 0.5 * float(np.median(np.diff(grid[keep]))) if keep.sum() > 1 else 0.0
    att = _nearest(grid, attitude, tol, 6)
    pressure = _series(path, by_type, "SCALED_PRESSURE2", ("press_abs",))
    hp = params.hydrostatics
    if pressure is not None:
        z = (_nearest(grid, pressure, tol, 1)[:, 0] * 100.0 - SURFACE_PRESSURE_PA) / (
            hp.rho_kg_m3 * hp.g_m_s2)
    else:
        hud = _series(path, by_type, "VFR_HUD", ("alt",), time_field="")
        if hud is None:
            raise LogError(f"{path}: SCALED_PRESSURE2 / VFR_HUD: no messages (no depth)")
        z = -_nearest(grid, hud, tol, 1)[:, 0]
    rates = att[:, 3:6]
    if np.isnan(rates).all():
        imu = _series(path, by_type, "SCALED_IMU2", ("xgyro", "ygyro", "zgyro"))
        rates = _nearest(grid, imu, tol, 3) * 1e-3
    local = _series(path, by_type, "LOCAL_POSITION_NED", ("vx", "vy", "vz"))
    v_ned = _nearest(grid, local, tol, 3)
    R = body_to_ned(att[:, 0], att[:, 1], att[:, 2])
    nu = np.einsum("nji,nj->ni", R, v_ned)
    y = np.column_stack([z, att[:, 0:3], nu, rates])   # CHANNELS order
    return clean(str(path), grid, pwm, y)
