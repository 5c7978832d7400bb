"""An ArduPilot DataFlash log (``.BIN``, the autopilot's SD card) as a
:class:`~wievle_ocp.vehicle_logs.raw.RawLog`, through pymavlink's ``DFReader_binary``.

Every message carries the autopilot's ``TimeUS`` (us since boot), which is its time here;
the FMT/FMTU/UNIT/MULT records that describe the format carry none and are not kept.
Messages with an instance field (BARO, IMU, MAG: several sensors) are split per instance
as ``BARO[0]``, ``BARO[1]``, the names pymavlink's ``mavlogdump`` uses. DataFlash records
have no checksum: DFReader skips bytes until the next record header; the bytes that belong
to no record read are counted (``skipped_bytes``), and a record whose time is far out of
sequence with its neighbours' is corrupt, skipped and counted (``bad_time``).
"""

from __future__ import annotations

import contextlib
import io
import os
import sys
from collections import Counter, defaultdict
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from pymavlink import DFReader

from wievle_ocp.vehicle_logs.errors import LogError
from wievle_ocp.vehicle_logs.frames import Skip
from wievle_ocp.vehicle_logs.raw import RawLog, numeric_series
from wievle_ocp.vehicle_logs.series import running_median

HEAD = bytes([0xA3, 0x95])  # DFReader_binary.HEAD1, HEAD2: every record starts with them
SEQUENCE_WINDOW = 17
OUT_OF_SEQUENCE_S = 10.0


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """Silence stdout and stderr, Python's and the C library's: DFReader and its C indexer
    (``pymavlink.dfindexer``) print every byte they skip; the count is reported instead."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        os.dup2(null, 2)
        with contextlib.redirect_stdout(io.StringIO()), \
                contextlib.redirect_stderr(io.StringIO()):
            yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, null):
            os.close(fd)


def read_dataflash(path: Path) -> RawLog:
    """Read a ``.BIN`` file.

    Raises
    ------
    LogError
        DFReader cannot parse the file, or it holds no timed message.
    """
    records: list[tuple[str, str, list[tuple[str, object]], float]] = []
    used = 0
    with _quiet():
        try:
            reader = DFReader.DFReader_binary(str(path), zero_time_base=False)
            while (msg := reader.recv_msg()) is not None:
                used += msg.fmt.len
                kind, fields = msg.get_type(), msg.get_fieldnames()
                name = kind
                instance = msg.fmt.instance_field
                if instance is not None and instance in fields:
                    name = f"{kind}[{getattr(msg, instance)}]"
                records.append((kind, name, [(f, getattr(msg, f)) for f in fields],
                                float(msg.TimeUS) if "TimeUS" in fields else np.nan))
        # DFReader raises assorted exceptions (struct, index, recursion) on a corrupt file.
        except Exception as exc:  # noqa: BLE001
            raise LogError(f"{path}: not a readable DataFlash log (pymavlink's DFReader: "
                           f"{exc})") from None
    bad = _out_of_sequence(np.array([r[3] for r in records]) * 1e-6)
    skipped = Counter(Skip("bad_time", -1, -1, r[0]) for r, b in zip(records, bad, strict=True)
                      if b)
    kept = [r for r, b in zip(records, bad, strict=True) if not b]
    params = {dict(f)["Name"]: float(dict(f)["Value"]) for kind, _, f, _ in kept
              if kind == "PARM"}
    texts = [str(dict(f)["Message"]) for kind, _, f, _ in kept if kind == "MSG"]
    by_type: dict[str, list] = defaultdict(list)
    for _, name, fields, time_us in kept:
        if np.isfinite(time_us):
            by_type[name].append((time_us * 1e-6, fields))
    if not by_type:
        raise LogError(f"{path}: not a DataFlash log (no timed message)")
    messages = {name: numeric_series(np.array([t for t, _ in items]), [f for _, f in items])
                for name, items in by_type.items()}
    return RawLog("dataflash", None, messages, params, texts, {}, dict(skipped),
                  max(path.stat().st_size - used, 0))


def _out_of_sequence(t: np.ndarray) -> np.ndarray:
    """Records whose time [s] lies more than :data:`OUT_OF_SEQUENCE_S` from the median of
    the :data:`SEQUENCE_WINDOW` records around it in file order (records without a time
    are never out of sequence). The logger writes records as it goes, so neighbours are
    milliseconds apart; a record far from them is corrupt (no checksum guards its bytes).
    The median follows a real jump in time (logging paused) at once, so only outliers
    are refused."""
    finite = np.isfinite(t)
    bad = np.zeros(len(t), dtype=bool)
    if finite.sum() > SEQUENCE_WINDOW:
        times = t[finite]
        bad[finite] = np.abs(times - running_median(times, SEQUENCE_WINDOW)) > \
            OUT_OF_SEQUENCE_S
    return bad
