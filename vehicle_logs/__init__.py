"""Real vehicle logs: ArduSub telemetry (``.tlog``) and DataFlash (``.BIN``) read whole.

One reader for both formats, :func:`read_log`, gives a :class:`VehicleLog`: every message
type of the vehicle as a time series on the autopilot's own clock, the parameters logged in
the file, what was skipped and why, and the channels the toolkit works with (depth from the
logged ground pressure, attitude, rates, NED velocity, each motor's PWM). ``wievle log
info`` summarises a log (:mod:`.info`), ``wievle log plot`` draws it (:mod:`.plot`).

This package sits at the level of ``models/``: it imports NumPy, pymavlink and
``wievle_ocp.models`` only.
"""

from __future__ import annotations

from typing import Any

from wievle_ocp.vehicle_logs.errors import LogError

__all__ = ["LogError", "VehicleLog", "read_log"]


def __getattr__(name: str) -> Any:
    """``read_log`` and ``VehicleLog`` from :mod:`.log`, imported on first use."""
    if name in ("VehicleLog", "read_log"):
        # deferred: the reader loads pymavlink (~0.1 s) and the CLI imports this package
        # to build its parser (`wievle log`): this keeps the CLI's start-up fast
        from wievle_ocp.vehicle_logs import log

        return getattr(log, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
