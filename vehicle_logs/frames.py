"""MAVLink telemetry logs (``.tlog``) split into frames, as a ground station reads them.

A ``.tlog`` (QGroundControl, MAVProxy, BlueOS) is every MAVLink frame as it arrived, each
preceded by its arrival time (8 bytes, big-endian microseconds since the Unix epoch).
Several systems and components write into one log: the autopilot, the ground station and
the companion computer's services (a camera, a sonar, a GPS bridge). Each record is decoded
with pymavlink's own ``MAVLink.decode`` (the ``ardupilotmega`` dialect, CRC with its
``CRC_EXTRA``). Nothing in a real log is fatal to the frames around it; a frame is skipped
and counted, per (system, component, message) and per reason:

=================  ===========================================================================
``bad_crc``        the checksum fails (a sender packing a message with other field sizes
                   than the dialect's: BlueOS's DISTANCE_SENSOR, camera messages)
``bad_frame``      a frame whose length or flags are inconsistent
``unknown_message``  a message id the dialect does not define (cannot be checked or decoded)
``other_source``   a valid frame from another system or component than the vehicle
``unreadable``     a stretch of bytes that is no record: the reader searches forward for
                   the next record whose frame passes its CRC (``skipped_bytes`` counts them)
``truncated``      the last record ends before its frame does (a log cut off)
=================  ===========================================================================

This is what pymavlink's ``mavlogfile`` with ``robust_parsing=True`` does (its
``MAVLink_bad_data`` for a failed frame, ``MAVLink_unknown`` for an unknown id), with the
source of every skipped frame kept.

The vehicle is the autopilot (a HEARTBEAT with an autopilot other than
``MAV_AUTOPILOT_INVALID``) whose type is ``MAV_TYPE_SUBMARINE``, or the submarine of the
given system id; none, or two, is a :class:`LogError` naming every heartbeat found.
"""

from __future__ import annotations

import struct
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mav

from wievle_ocp.vehicle_logs.errors import LogError

_V1, _V2 = 0xFE, 0xFD
_STAMP = 8
_PLAUSIBLE_JUMP_US = 86_400_000_000  # a resynchronised record's stamp within a day


@dataclass(frozen=True)
class Skip:
    """Where a skipped frame came from: (reason, system, component, message); -1 and "?"
    where the bytes do not say."""

    reason: str
    system: int
    component: int
    message: str


@dataclass(frozen=True)
class TlogFrames:
    """The frames of one tlog, the vehicle's kept.

    Attributes
    ----------
    vehicle : (int, int)
        The vehicle's (system, component).
    frames : list of (float, MAVLink_message)
        The vehicle's messages in file order, with their arrival time [s since the epoch].
    sources : mapping of (int, int) to int
        Valid frames per (system, component), the vehicle's included.
    skipped : mapping of Skip to int
        Frames skipped, per reason and source.
    skipped_bytes : int
        Bytes in ``unreadable`` stretches.
    """

    vehicle: tuple[int, int]
    frames: list[tuple[float, mav.MAVLink_message]]
    sources: Mapping[tuple[int, int], int]
    skipped: Mapping[Skip, int]
    skipped_bytes: int


def _header(data: bytes, at: int) -> tuple[int, int, int, int] | None:
    """(frame size, system, component, msgid) of the frame starting at ``at``; None if the
    byte there starts no frame or the header is cut off."""
    if at >= len(data):
        return None
    magic = data[at]
    if magic == _V2:
        if len(data) - at < 10:
            return None
        length, flags, system, component = data[at + 1], data[at + 2], data[at + 5], data[at + 6]
        msgid = int.from_bytes(data[at + 7:at + 10], "little")
        return 10 + length + 2 + (13 if flags & 1 else 0), system, component, msgid
    if magic == _V1:
        if len(data) - at < 6:
            return None
        return 6 + data[at + 1] + 2, data[at + 3], data[at + 4], data[at + 5]
    return None


def _name(msgid: int) -> str:
    return mav.mavlink_map[msgid].msgname if msgid in mav.mavlink_map else f"msgid {msgid}"


def _decode(link: mav.MAVLink, data: bytes, at: int, size: int
            ) -> mav.MAVLink_message | str:
    """The message of the frame, or the reason it is skipped."""
    try:
        msg = link.decode(bytearray(data[at:at + size]))
    except mav.MAVError as exc:
        return "bad_crc" if "CRC" in exc.message else "bad_frame"
    return "unknown_message" if isinstance(msg, mav.MAVLink_unknown) else msg


def _resync(link: mav.MAVLink, data: bytes, start: int, last_stamp: int | None) -> int:
    """The first offset >= ``start`` holding a record whose frame passes its CRC and whose
    stamp is within a day of the last good one; ``len(data)`` if there is none."""
    pos = start
    while True:
        hits = [i for i in (data.find(bytes([_V1]), pos + _STAMP),
                            data.find(bytes([_V2]), pos + _STAMP)) if i >= 0]
        if not hits:
            return len(data)
        at = min(hits)
        pos = at - _STAMP
        head = _header(data, at)
        if head is not None and at + head[0] <= len(data):
            stamp = struct.unpack(">Q", data[pos:at])[0]
            if (last_stamp is None or abs(stamp - last_stamp) < _PLAUSIBLE_JUMP_US) and \
                    not isinstance(_decode(link, data, at, head[0]), str):
                return pos
        pos += 1


def split_frames(path: Path, data: bytes, sysid: int | None = None) -> TlogFrames:
    """Split a tlog's bytes into frames and keep the vehicle's (module docstring).

    Parameters
    ----------
    path : Path
        The file (named in errors).
    data : bytes
        Its contents.
    sysid : int, optional
        The vehicle's MAVLink system id, where the log holds more than one submarine.

    Raises
    ------
    LogError
        No valid MAVLink frame at all (not a tlog), or not exactly one submarine autopilot.
    """
    link = mav.MAVLink(None)
    decoded: list[tuple[float, mav.MAVLink_message]] = []
    skipped: Counter[Skip] = Counter()
    skipped_bytes = 0
    last_stamp: int | None = None
    pos = 0
    while pos < len(data):
        head = _header(data, pos + _STAMP)
        if head is None or pos + _STAMP + head[0] > len(data):
            nxt = _resync(link, data, pos + 1, last_stamp)
            if nxt == len(data):
                reason = "unreadable" if head is None and len(data) - pos >= _STAMP + 10 \
                    else "truncated"
                system, component, msgid = head[1:] if head else (-1, -1, -1)
                skipped[Skip(reason, system, component,
                             _name(msgid) if head else "?")] += 1
                skipped_bytes += len(data) - pos if reason == "unreadable" else 0
                break
            skipped[Skip("unreadable", -1, -1, "?")] += 1
            skipped_bytes += nxt - pos
            pos = nxt
            continue
        size, system, component, msgid = head
        stamp = struct.unpack(">Q", data[pos:pos + _STAMP])[0]
        msg = _decode(link, data, pos + _STAMP, size)
        if isinstance(msg, str):
            skipped[Skip(msg, system, component, _name(msgid))] += 1
        else:
            decoded.append((stamp * 1e-6, msg))
            last_stamp = stamp
        pos += _STAMP + size
    if not decoded:
        raise LogError(f"{path}: not a MAVLink telemetry log (.tlog) nor a DataFlash log "
                       f"(.BIN): no valid MAVLink frame in {len(data)} bytes")
    vehicle = select_vehicle(path, decoded, sysid)
    sources: Counter[tuple[int, int]] = Counter()
    frames = []
    for stamp_s, msg in decoded:
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        sources[src] += 1
        if src == vehicle:
            frames.append((stamp_s, msg))
        else:
            skipped[Skip("other_source", *src, msg.get_type())] += 1
    return TlogFrames(vehicle, frames, dict(sources), dict(skipped), skipped_bytes)


def _enum_name(enum: str, value: int) -> str:
    entry = mav.enums[enum].get(value)
    return entry.name.removeprefix(enum + "_") if entry else str(value)


def select_vehicle(path: Path, decoded: list[tuple[float, mav.MAVLink_message]],
                   sysid: int | None) -> tuple[int, int]:
    """The (system, component) of the one submarine autopilot (of system ``sysid``).

    Raises
    ------
    LogError
        None or several; the message lists every heartbeat's source, type and autopilot.
    """
    seen: dict[tuple[int, int], tuple[int, int]] = {}
    for _, msg in decoded:
        if msg.get_type() == "HEARTBEAT":
            seen.setdefault((msg.get_srcSystem(), msg.get_srcComponent()),
                            (msg.type, msg.autopilot))
    subs = [src for src, (kind, autopilot) in seen.items()
            if kind == mav.MAV_TYPE_SUBMARINE and autopilot != mav.MAV_AUTOPILOT_INVALID
            and (sysid is None or src[0] == sysid)]
    if len(subs) == 1:
        return subs[0]
    found = ", ".join(
        f"({s}, {c}) {_enum_name('MAV_TYPE', kind)}/{_enum_name('MAV_AUTOPILOT', ap)}"
        for (s, c), (kind, ap) in sorted(seen.items())) or "no HEARTBEAT at all"
    which = "submarine autopilot" + (f" of system {sysid}" if sysid is not None else "")
    problem = f"no {which}" if not subs else \
        f"{len(subs)} submarine autopilots (choose one with --sysid)"
    raise LogError(f"{path}: {problem} (a HEARTBEAT of type SUBMARINE from an autopilot); "
                   f"heartbeats found: {found}")
