"""Real vehicle logs: ArduSub telemetry (``.tlog``) and DataFlash (``.BIN``) read whole.

One reader for both formats, :func:`read_log`, gives a :class:`VehicleLog`: every message
type of the vehicle as a time series on the autopilot's own clock, the parameters logged in
the file, what was skipped and why, and the channels the toolkit works with (depth from the
logged ground pressure, attitude, rates, NED velocity, each motor's PWM). ``wievle log
info`` summarises a log (:mod:`.info`), ``wievle log plot`` draws it (:mod:`.plot`).

This package sits at the level of ``models/``: it imports NumPy, pymavlink and
``wievle_ocp.models`` only.
"""

from wievle_ocp.vehicle_logs.errors import LogError
from wievle_ocp.vehicle_logs.log import VehicleLog, read_log

__all__ = ["LogError", "VehicleLog", "read_log"]
