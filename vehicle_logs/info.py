"""``wievle log info``: what a log holds, as a dict (the ``--json`` file) and as text.

JSON keys: ``file``, ``format``, ``vehicle`` ({system, component} or null),
``vehicle_type``, ``firmware``,
``frame``, ``motors`` (count), ``motor_channels`` (output channel of motor 1..n),
``duration_s``, ``start_s`` / ``end_s`` (autopilot time), ``messages``
({TYPE: {count, rate_hz}}, median rate on the autopilot clock), ``sources``
([{system, component, frames}]), ``skipped_frames`` ({reason: count}),
``skipped_by_source`` ([{reason, system, component, message, count}]), ``skipped_bytes``,
``parameters`` (the ones :mod:`~wievle_ocp.vehicle_logs.params` reads, as logged),
``ground_pressure_pa``, ``ground_pressure_assumed``, ``specific_gravity``,
``depth_sensor`` (the message its pressure comes from), ``depth_range_m`` ([min, max]),
``segments`` ([[t0, t1], ...] usable for identification), ``stretches``
([{t0, t1, reason}] every stretch), ``warnings``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from wievle_ocp.vehicle_logs.log import VehicleLog
from wievle_ocp.vehicle_logs.segments import stretches

PARAMETERS = ("FRAME_CONFIG", "MOT_PWM_MIN", "MOT_PWM_MAX", "BARO_PRIMARY", "BARO1_GND_PRESS",
              "BARO2_GND_PRESS", "BARO3_GND_PRESS", "BARO_SPEC_GRAV", "SR0_EXTRA1",
              "SR0_RC_CHAN", "SR0_RAW_SENS", "SR0_POSITION", "LOG_BITMASK")


def _finite(x: float) -> float | None:
    return round(x, 6) if math.isfinite(x) else None


def summary(log: VehicleLog) -> dict[str, Any]:
    """The ``wievle log info`` summary of a log (module docstring: the keys)."""
    parts = stretches(log)
    p = log.params
    depth = log.channels.depth
    baro = p.depth_baro
    sensor = (f"BARO[{baro}]" if log.format == "dataflash"
              else ("SCALED_PRESSURE", "SCALED_PRESSURE2", "SCALED_PRESSURE3")[min(baro, 2)])
    return {
        "file": log.path,
        "format": log.format,
        "vehicle": None if log.vehicle is None else
        {"system": log.vehicle[0], "component": log.vehicle[1]},
        # a tlog's vehicle is chosen by its SUBMARINE heartbeat; a DataFlash log is ArduSub's
        "vehicle_type": "SUBMARINE" if log.format == "tlog"
        or log.firmware.startswith("ArduSub") else "unknown",
        "firmware": log.firmware,
        "frame": log.frame,
        "motors": log.motors,
        "motor_channels": list(p.motor_channels),
        "duration_s": round(log.duration_s, 3),
        "start_s": round(log.start_s, 3),
        "end_s": round(log.end_s, 3),
        "messages": {name: {"count": len(s), "rate_hz": _finite(s.rate_hz)}
                     for name, s in sorted(log.messages.items())},
        "sources": [{"system": s, "component": c, "frames": n}
                    for (s, c), n in sorted(log.sources.items())],
        "skipped_frames": dict(sorted(log.skipped_by_reason().items())),
        "skipped_by_source": [
            {"reason": k.reason, "system": k.system, "component": k.component,
             "message": k.message, "count": n}
            for k, n in sorted(log.skipped.items(), key=lambda kv: (kv[0].reason, kv[0].system,
                                                                    kv[0].component,
                                                                    kv[0].message))],
        "skipped_bytes": log.skipped_bytes,
        "parameters": {k: p.get(k) for k in PARAMETERS if p.get(k) is not None},
        "ground_pressure_pa": p.ground_pressure_pa,
        "ground_pressure_assumed": p.ground_pressure_assumed,
        "specific_gravity": p.specific_gravity,
        "depth_sensor": sensor if depth is not None else None,
        "depth_range_m": None if depth is None else
        [_finite(float(np.min(depth["z"]))), _finite(float(np.max(depth["z"])))],
        "segments": [[round(s.t0, 3), round(s.t1, 3)] for s in parts if s.usable],
        "stretches": [{"t0": round(s.t0, 3), "t1": round(s.t1, 3), "reason": s.reason or "usable"}
                      for s in parts],
        "warnings": list(log.warnings),
    }


def render(info: dict[str, Any]) -> str:
    """The summary as the text ``wievle log info`` prints."""
    v = info["vehicle"]
    who = f"system {v['system']} component {v['component']}" if v else "the autopilot"
    lines = [
        f"{info['file']}: {info['format']}, {info['firmware']}, frame {info['frame']}, "
        f"{info['motors']} motors (channels {info['motor_channels']}), vehicle {who} "
        f"({info['vehicle_type']})",
        f"duration {info['duration_s']:.1f} s (autopilot time {info['start_s']:.1f} .. "
        f"{info['end_s']:.1f} s)",
        f"depth from {info['depth_sensor']}: ground pressure {info['ground_pressure_pa']:.0f} Pa"
        f"{' (ASSUMED)' if info['ground_pressure_assumed'] else ''}, specific gravity "
        f"{info['specific_gravity']:g}, depth {info['depth_range_m']} m",
        "parameters: " + ", ".join(f"{k} {v:g}" for k, v in info["parameters"].items()),
        "messages (count, median rate):",
    ]
    lines += [f"  {name:24s} {m['count']:7d}  {m['rate_hz'] or float('nan'):8.2f} Hz"
              for name, m in info["messages"].items()]
    if info["sources"]:
        lines.append("sources (system, component): " + ", ".join(
            f"({s['system']}, {s['component']}) {s['frames']}" for s in info["sources"]))
    skipped = info["skipped_frames"]
    lines.append("skipped frames: " + (", ".join(f"{k} {n}" for k, n in skipped.items())
                                       or "none")
                 + (f"; {info['skipped_bytes']} unreadable bytes" if info["skipped_bytes"]
                    else ""))
    lines += [f"  {s['reason']}: ({s['system']}, {s['component']}) {s['message']} {s['count']}"
              for s in info["skipped_by_source"] if s["reason"] != "other_source"]
    lines.append("stretches for identification:")
    lines += [f"  {s['t0']:9.2f} .. {s['t1']:9.2f} s  {s['reason']}" for s in info["stretches"]]
    if not info["segments"]:
        lines.append("no stretch is usable for identification")
    return "\n".join(lines)
