"""A MAVLink telemetry log (``.tlog``) as a :class:`~wievle_ocp.vehicle_logs.raw.RawLog`:
the vehicle's frames (:mod:`~wievle_ocp.vehicle_logs.frames`) grouped by message type, on
the autopilot's clock (:mod:`~wievle_ocp.vehicle_logs.clock`)."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np

from wievle_ocp.vehicle_logs.clock import ArrivalToBoot, time_usec_seconds
from wievle_ocp.vehicle_logs.frames import split_frames
from wievle_ocp.vehicle_logs.raw import RawLog, numeric_series


def read_telemetry(path: Path, data: bytes, sysid: int | None = None) -> RawLog:
    """Read a tlog's bytes (:func:`~wievle_ocp.vehicle_logs.frames.split_frames` raises
    :class:`~wievle_ocp.vehicle_logs.errors.LogError` on what cannot be read)."""
    tf = split_frames(path, data, sysid)
    by_type: dict[str, list] = defaultdict(list)
    for k, (arrival_s, msg) in enumerate(tf.frames):
        by_type[msg.get_type()].append((k, arrival_s, msg))
    pairs = np.array([(k, a, m.time_boot_ms * 1e-3) for k, (a, m) in enumerate(tf.frames)
                      if hasattr(m, "time_boot_ms")], dtype=float).reshape(-1, 3)
    to_boot = ArrivalToBoot(pairs[:, 0], pairs[:, 1], pairs[:, 2], str(path))
    messages = {}
    for name, items in by_type.items():
        msgs = [m for _, _, m in items]
        mapped = to_boot(np.array([k for k, _, _ in items], dtype=float),
                         np.array([a for _, a, _ in items]))
        fields = msgs[0].get_fieldnames()
        if "time_boot_ms" in fields:
            t = np.array([m.time_boot_ms for m in msgs], dtype=float) * 1e-3
        elif "time_usec" in fields:
            uint32 = msgs[0].fieldtypes[msgs[0].fieldnames.index("time_usec")] == "uint32_t"
            t = time_usec_seconds(np.array([m.time_usec for m in msgs], dtype=float), mapped,
                                  uint32)
            t = mapped if t is None else t
        else:
            t = mapped
        messages[name] = numeric_series(
            t, [[(f, getattr(m, f)) for f in fields] for m in msgs])
    params = {m.param_id: float(m.param_value) for _, _, m in by_type.get("PARAM_VALUE", [])}
    texts = [m.text for _, _, m in by_type.get("STATUSTEXT", [])]
    return RawLog("tlog", tf.vehicle, messages, params, texts, tf.sources, tf.skipped,
                  tf.skipped_bytes)
