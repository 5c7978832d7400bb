"""MAVLink telemetry logs (``.tlog``): a simulated run as a ground station records a vehicle.

Why ``pymavlink``: a ``.tlog`` is what QGroundControl and MAVProxy record from an
ArduSub vehicle: every MAVLink frame as it arrived, each preceded by its arrival time
(8 bytes, big-endian microseconds since the Unix epoch). pymavlink is the MAVLink
project's own Python implementation, generated from the message definitions, so it packs
and checks (CRC, ``ardupilotmega`` dialect with its ``CRC_EXTRA``) the frames exactly as the
autopilot and the ground stations do; writing the encoder by hand would duplicate the
definitions and risk logs no ground station reads.

First the vehicle's parameters, as a ground station receives them on connecting
(PARAM_VALUE), and a STATUSTEXT naming the firmware (``wievle-ocp <version> sim``); then
one set of messages per logged sample (and a HEARTBEAT, MAV_TYPE_SUBMARINE, each second):

========================  ===================================================================
PARAM_VALUE               ``FRAME_CONFIG`` 7 (CUSTOM: the WIEVLE is none of ArduSub's frames),
                          ``SERVO1..4_FUNCTION`` 33..36 (thruster i on output i = motor i),
                          ``MOT_PWM_MIN/MAX`` (the preset's ESC range), ``BARO_PRIMARY`` 1
                          (the Bar30, SCALED_PRESSURE2), ``BARO2_GND_PRESS``
                          :data:`SURFACE_PRESSURE_PA`, ``BARO_SPEC_GRAV`` rho g / 9800
ATTITUDE                  roll, pitch, yaw [rad]; rollspeed, pitchspeed, yawspeed = p, q, r
SCALED_PRESSURE2          press_abs [hPa] = (SURFACE_PRESSURE_PA + rho g z) / 100 (the Bar30)
VFR_HUD                   alt = -z [m], climb [m/s], heading [deg]
SCALED_IMU2               specific force [mG] from the logged velocities, gyro [mrad/s]
LOCAL_POSITION_NED        x, y, z [m], NED velocity R nu [m/s] (the DVL-aided position)
SERVO_OUTPUT_RAW          servo1..4_raw = ESC pulse widths of thrusters 1..4 [us], uint16
========================  ===================================================================

The parameters are what :func:`wievle_ocp.vehicle_logs.read_log`, the reader of every
vehicle log, reads a real ArduSub log by, so a simulated tlog reads as a vehicle's with no
value left to a default. ``BARO_SPEC_GRAV`` = rho g / 9800 makes ArduSub's depth
conversion ((p - p_ground) / (9800 Pa/m x specific gravity), AP_Baro) give the plant's
depth exactly (1.001 x rho / 1000 for g = 9.81).
"""

from __future__ import annotations

import math
import struct
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from wievle_ocp.models.dynamics import STATE_NAMES_6DOF
from wievle_ocp.models.params import VehicleParams
from wievle_ocp.models.rotations import body_to_ned
from wievle_ocp.provenance import installed_version
from wievle_ocp.vehicle_logs.params import WATER_PA_PER_M

SURFACE_PRESSURE_PA = 101325.0   # the simulated Bar30's ground pressure (BARO2_GND_PRESS)
START_US = 1_700_000_000_000_000  # tlog arrival time of t = 0 (2023-11-14 22:13 UTC)
FRAME_CUSTOM = 7                  # ArduSub FRAME_CONFIG CUSTOM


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
        The plant (rho and g for the pressure, the ESC's PWM range).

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

    logged = {"FRAME_CONFIG": FRAME_CUSTOM, "BARO_PRIMARY": 1,
              "BARO2_GND_PRESS": SURFACE_PRESSURE_PA,
              "BARO_SPEC_GRAV": rho_g / WATER_PA_PER_M,
              "MOT_PWM_MIN": params.thrusters.pwm_min_us,
              "MOT_PWM_MAX": params.thrusters.pwm_max_us,
              **{f"SERVO{i}_FUNCTION": 32 + i for i in range(1, 5)}}
    t0 = float(t[0]) if t.size else 0.0
    put(t0, link.heartbeat_encode(mav.MAV_TYPE_SUBMARINE, mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                  0, 0, mav.MAV_STATE_ACTIVE))
    put(t0, link.statustext_encode(mav.MAV_SEVERITY_INFO,
                                   f"wievle-ocp {installed_version()} sim".encode()))
    for index, (name, value) in enumerate(logged.items()):
        put(t0, link.param_value_encode(name.encode(), float(value),
                                        mav.MAV_PARAM_TYPE_REAL32, len(logged), index))
    next_heartbeat = t0 + 1.0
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
