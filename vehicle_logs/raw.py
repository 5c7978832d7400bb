"""What a format's reader hands to :func:`~wievle_ocp.vehicle_logs.log.read_log`."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from numbers import Real

import numpy as np

from wievle_ocp.vehicle_logs.frames import Skip
from wievle_ocp.vehicle_logs.series import Series


@dataclass(frozen=True)
class RawLog:
    """A log read, before the channels are derived.

    Attributes
    ----------
    format : str
        ``"tlog"`` or ``"dataflash"``.
    vehicle : (int, int) or None
        The vehicle's MAVLink (system, component); None for a DataFlash log (the
        autopilot's own).
    messages : mapping of str to Series
        Every message type of the vehicle on the autopilot clock.
    params : mapping of str to float
        The parameters logged (last value of each).
    texts : list of str
        The vehicle's text messages in order (STATUSTEXT, MSG).
    sources : mapping of (int, int) to int
        Valid frames per MAVLink (system, component) (empty for DataFlash).
    skipped : mapping of Skip to int
        Frames skipped, per reason and source (:mod:`~wievle_ocp.vehicle_logs.frames`).
    skipped_bytes : int
        Bytes that belong to no record read.
    """

    format: str
    vehicle: tuple[int, int] | None
    messages: Mapping[str, Series]
    params: Mapping[str, float]
    texts: list[str]
    sources: Mapping[tuple[int, int], int]
    skipped: Mapping[Skip, int]
    skipped_bytes: int


def numeric_series(t: np.ndarray, records: list[Iterable[tuple[str, object]]]) -> Series:
    """A :class:`Series` of the records' real-valued fields, sorted by ``t`` [s]; fields
    that are not a number in every record (text, arrays) are left out."""
    columns: dict[str, list[float]] = defaultdict(list)
    dropped: set[str] = set()
    for record in records:
        for name, value in record:
            if isinstance(value, Real) and not isinstance(value, bool):
                columns[name].append(float(value))
            else:
                dropped.add(name)
    order = np.argsort(t, kind="stable")
    fields = {name: np.asarray(v)[order] for name, v in columns.items()
              if name not in dropped and len(v) == len(records)}
    return Series(np.asarray(t, dtype=float)[order], fields)
