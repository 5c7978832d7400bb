"""An ArduPilot DataFlash log (``.BIN``, the autopilot's SD card) as a
:class:`~wievle_ocp.vehicle_logs.raw.RawLog`, through pymavlink's ``DFReader_binary``.

Every message carries the autopilot's ``TimeUS`` (us since boot), which is its time here;
the FMT/FMTU/UNIT/MULT records that describe the format carry none and are not kept.
Messages with an instance field (BARO, IMU, MAG: several sensors) are split per instance
as ``BARO[0]``, ``BARO[1]``, the names pymavlink's ``mavlogdump`` uses. DataFlash records
have no checksum: DFReader skips bytes until the next record header; the bytes that belong
to no record read are counted (``skipped_bytes``).
"""

from __future__ import annotations

import contextlib
import io
import os
import sys
from collections import defaultdict
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from pymavlink import DFReader
from wievle_ocp.vehicle_logs.errors import LogError
from wievle_ocp.vehicle_logs.raw import RawLog, numeric_series

HEAD = bytes([0xA3, 0x95])  # DFReader_binary.HEAD1, HEAD2: every record starts with them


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
    by_type: dict[str, list] = defaultdict(list)
    params: dict[str, float] = {}
    texts: list[str] = []
    used = 0
    with _quiet():
        try:
            reader = DFReader.DFReader_binary(str(path), zero_time_base=False)
            while (msg := reader.recv_msg()) is not None:
                used += msg.fmt.len
                name = msg.get_type()
                if name == "PARM":
                    params[msg.Name] = float(msg.Value)
                elif name == "MSG":
                    texts.append(msg.Message)
                fields = msg.get_fieldnames()
                if "TimeUS" not in fields:
                    continue
                instance = msg.fmt.instance_field
                if instance is not None and instance in fields:
                    name = f"{name}[{getattr(msg, instance)}]"
                by_type[name].append([(f, getattr(msg, f)) for f in fields])
        # DFReader raises assorted exceptions (struct, index, recursion) on a corrupt file.
        except Exception as exc:  # noqa: BLE001
            raise LogError(f"{path}: not a readable DataFlash log (pymavlink's DFReader: "
                           f"{exc})") from None
    if not by_type:
        raise LogError(f"{path}: not a DataFlash log (no timed message)")
    messages = {name: numeric_series(np.array([dict(r)["TimeUS"] for r in records],
                                              dtype=float) * 1e-6, records)
                for name, records in by_type.items()}
    return RawLog("dataflash", None, messages, params, texts, {}, {},
                  max(path.stat().st_size - used, 0))
