"""The stand-in autopilot on a MAVLink link, in real time (or ``speed`` times real time).

The link is pymavlink's (``mavutil.mavlink_connection(url)``: ``udpin:ADDR:PORT`` listens
and answers whoever last sent, ``udpout:ADDR:PORT`` sends there, ``tcpin:ADDR:PORT``
accepts one client), as system 1, component 1, MAVLink 2 with the ardupilotmega dialect.
Each loop period of simulated time (:class:`~wievle_ocp.bridge.autopilot_standin.
AutopilotStandin`'s ``loop_hz``): every message received so far is handled and answered, the
plant steps, the telemetry due is sent, and the loop sleeps until the wall clock reaches
simulated time / ``speed``. A loop that falls behind (a slow machine at a high ``speed``) does
not skip steps: the simulated clock stays exact and the wall clock lags, counted in
:attr:`MavlinkEndpoint.late_steps`; a client that follows ``time_boot_ms`` sees the same
run either way.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable

from pymavlink import mavutil

from wievle_ocp.bridge.autopilot_standin import AutopilotStandin
from wievle_ocp.bridge.vehicle import BridgeError


class MavlinkEndpoint:
    """Serve an :class:`AutopilotStandin` on a pymavlink URL.

    Parameters
    ----------
    standin : AutopilotStandin
    url : str
        ``udpin:127.0.0.1:14550``, ``udpout:HOST:PORT`` or ``tcpin:ADDR:PORT``.
    speed : float
        Simulated seconds per wall-clock second (> 0).
    log : callable, optional
        Receives one line per event (arming, failsafe).

    Raises
    ------
    BridgeError
        A speed that is not positive, or a URL pymavlink cannot open (one line).
    """

    def __init__(self, standin: AutopilotStandin, url: str, speed: float = 1.0,
                 log: Callable[[str], None] | None = None) -> None:
        if not speed > 0:
            raise BridgeError(f"--speed: {speed} is not a positive factor of real time")
        if not url.startswith(("udpin:", "udpout:", "tcpin:", "udp:", "tcp:")):
            raise BridgeError(f"--listen: {url!r}: expected udpin:ADDR:PORT, "
                              "udpout:HOST:PORT or tcpin:ADDR:PORT")
        self.standin, self.url, self.speed = standin, url, speed
        self.log = log or (lambda line: None)
        self.late_steps = 0
        self._stop = threading.Event()
        # ArduSub speaks MAVLink 2; pymavlink picks its wire protocol from the environment
        # when it loads a dialect
        os.environ["MAVLINK20"] = "1"
        try:
            self.conn = mavutil.mavlink_connection(
                url, source_system=standin.system, source_component=1,
                dialect="ardupilotmega")
        except (OSError, ValueError) as exc:
            raise BridgeError(f"--listen {url}: {getattr(exc, 'strerror', None) or exc}"
                              ) from None

    def stop(self) -> None:
        """Ask :meth:`serve` to return (from another thread)."""
        self._stop.set()

    def serve(self) -> None:
        """Run until :meth:`stop` or Ctrl-C (KeyboardInterrupt propagates); always closes the
        link."""
        period = 1.0 / self.standin.loop_hz
        wall0, sim0 = time.monotonic(), self.standin.time_s
        logged = 0
        try:
            while not self._stop.is_set():
                while (msg := self.conn.recv_match(blocking=False)) is not None:
                    if msg.get_type() == "BAD_DATA":
                        continue
                    for reply in self.standin.handle(msg):
                        self.conn.mav.send(reply)
                for out in self.standin.tick():
                    self.conn.mav.send(out)
                events = self.standin.stats.events
                for line in events[logged:]:
                    self.log(line)
                logged = len(events)
                wait = wall0 + (self.standin.time_s - sim0) / self.speed - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
                elif wait < -period:
                    self.late_steps += 1
        finally:
            self.conn.close()

    def summary(self) -> str:
        """One line: time, messages, commands, failsafes, late steps (a slow start or a
        machine too slow for the speed asked)."""
        s = self.standin.stats
        return (f"t = {self.standin.time_s:.3f} s, {s.received} messages in, {s.sent} out, "
                f"{s.overrides} RC overrides, {s.manual_controls} MANUAL_CONTROL, "
                f"{s.failsafes} pilot-input failsafes, {self.late_steps} steps more than one "
                "loop period behind the wall clock")
