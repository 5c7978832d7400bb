"""The wire format of ArduPilot's SITL JSON backend: servo frames in, state lines out.

Sources (ArduPilot repository, read for this module):
``libraries/SITL/examples/JSON/readme.md`` (the protocol as documented) and
``libraries/SITL/SIM_JSON.cpp`` / ``SIM_JSON.h`` (the backend that reads the replies).

Servo frame, SITL -> physics, one UDP datagram per SITL step::

    uint16 magic        18458 (16 channels) or 29569 (32 channels, SERVO_32_ENABLE = 1)
    uint16 frame_rate   the time step the physics should take is 1 / frame_rate [Hz]
                        (SIM_RATE_HZ)
    uint32 frame_count  +1 per frame; back to 0 when SITL restarts
    uint16 pwm[16|32]   servo outputs [us]; 0 on a disabled output

SITL sends its ``servo_packet`` struct as it lies in memory: little-endian on the x86-64 and
ARM machines SITL runs on, no padding (2 + 2 + 4 + 2 n bytes: 40 or 72).

State line, physics -> SITL: one JSON object per frame, preceded and terminated by "\\n"
(readme). Both newlines matter: SIM_JSON.cpp turns every "\\n" into a NUL and parses the
text between the last two NULs, so a reply without the leading one is read a frame late.
Its parser is ``strstr`` and ``sscanf("[%f, %f, %f]")`` right after ``"key":``, so the
line is written without a space after the colon. Fields and units (readme):

=================  ==========================================================
``timestamp``      physics time [s] (absolute, not the step)
``imu.gyro``       body angular rate (roll, pitch, yaw) [rad/s], body frame FRD
``imu.accel_body`` specific force (x, y, z) [m/s^2], body frame FRD: a - g,
                   (0, 0, -9.8) at rest and level
``position``       (north, east, down) [m] from the origin
``velocity``       (north, east, down) [m/s]
``attitude``       (roll, pitch, yaw) [rad], ZYX Euler angles of body FRD in NED
                   (yaw wrapped to (-pi, pi], clockwise seen from above)
=================  ==========================================================

The readme also allows ``quaternion`` instead of ``attitude``; this module sends
``attitude``, which every version of the backend reads (the quaternion came later).
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass

import numpy as np

from wievle_ocp.models.rotations import body_to_ned, wrap_angle

MAGIC_16 = 18458
MAGIC_32 = 29569
CHANNELS_BY_MAGIC = {MAGIC_16: 16, MAGIC_32: 32}
_HEADER = struct.Struct("<HHI")


class FrameError(ValueError):
    """A datagram that is not a servo frame.

    Attributes
    ----------
    reason : str
        A short key to count such frames by ("size", "magic", "frame_rate").
    """

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True)
class ServoFrame:
    """One servo frame from SITL.

    Attributes
    ----------
    frame_rate_hz : int
        The physics step is 1 / frame_rate_hz [s].
    frame_count : int
        SITL's frame counter.
    pwm_us : tuple of int
        Servo outputs 1..16 (or 1..32) [us]; 0 for an output that is disabled.
    """

    frame_rate_hz: int
    frame_count: int
    pwm_us: tuple[int, ...]


def parse_servo_frame(data: bytes) -> ServoFrame:
    """Decode one datagram from SITL.

    Raises
    ------
    FrameError
        Not a servo frame: too short for its magic, a magic that is neither 18458 nor 29569,
        a size that does not match the magic, or a frame rate of 0 Hz (no time step).
    """
    if len(data) < _HEADER.size:
        raise FrameError("size", f"servo frame: {len(data)} bytes, shorter than the "
                         f"{_HEADER.size}-byte header")
    magic, rate, count = _HEADER.unpack_from(data)
    channels = CHANNELS_BY_MAGIC.get(magic)
    if channels is None:
        raise FrameError("magic", f"servo frame: magic {magic}, expected {MAGIC_16} "
                         f"(16 channels) or {MAGIC_32} (32 channels)")
    size = _HEADER.size + 2 * channels
    if len(data) != size:
        raise FrameError("size", f"servo frame: {len(data)} bytes, expected {size} for "
                         f"magic {magic} ({channels} channels)")
    if rate == 0:
        raise FrameError("frame_rate", "servo frame: frame_rate 0 Hz gives no time step")
    pwm = struct.unpack_from(f"<{channels}H", data, _HEADER.size)
    return ServoFrame(frame_rate_hz=rate, frame_count=count, pwm_us=pwm)


def state_line(timestamp_s: float, x: np.ndarray, accel_body: np.ndarray) -> bytes:
    """The reply to one frame: the vehicle's state as SITL reads it.

    Parameters
    ----------
    timestamp_s : float
        Physics time [s].
    x : (12,) array
        6-DOF state (docs/design.md, Conventions: NED position, ZYX Euler angles of body FRD,
        body velocity, body rates), SI.
    accel_body : (3,) array
        Specific force in body axes [m/s^2]
        (:func:`wievle_ocp.models.dynamics.specific_force`).

    Returns
    -------
    bytes
        ``"\\n" + JSON + "\\n"``, ASCII.

    Raises
    ------
    ValueError
        A non-finite number (JSON has none, and SITL would read garbage).
    """
    x = np.asarray(x, dtype=float)
    v_ned = body_to_ned(x[3], x[4], x[5]) @ x[6:9]
    message = {
        "timestamp": float(timestamp_s),
        "imu": {"gyro": x[9:12].tolist(), "accel_body": np.asarray(accel_body,
                                                                   dtype=float).tolist()},
        "position": x[0:3].tolist(),
        "velocity": v_ned.tolist(),
        "attitude": [float(x[3]), float(x[4]), wrap_angle(float(x[5]))],
    }
    text = json.dumps(message, separators=(",", ":"), allow_nan=False)
    return f"\n{text}\n".encode("ascii")
