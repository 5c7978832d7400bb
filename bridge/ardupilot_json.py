"""``wievle sitl --ardupilot-json``: the WIEVLE plant as the physics of ArduPilot's SITL.

ArduPilot's SITL, started with ``--model JSON:ADDR``, sends a servo frame over UDP to port
9002 of ADDR at every step of its own loop and waits for the physics' reply before it goes
on (``libraries/SITL/examples/JSON/readme.md``; ``libraries/SITL/SIM_JSON.cpp``, whose
``recv_fdm`` blocks until a reply arrives). This server is that physics, one frame at a
time (the wire format: :mod:`wievle_ocp.bridge.json_protocol`; the vehicle:
:mod:`wievle_ocp.bridge.vehicle`):

- a new frame (frame_count one more than the last): one plant step of 1 / frame_rate with
  the frame's pulse widths, then the state line, sent to the address the frame came from
  (readme: "reply to the IP and port the messages were received from");
- a repeated frame (the same frame_count): no step; the last state line is sent again.
  SITL repeats a frame when no reply came for 1 s (SIM_JSON.cpp ``recv_fdm``; the readme
  says 10 s): the reply was lost, or the physics was restarted. Not answering would stall
  SITL for good;
- a frame_count that goes backwards (to 0 when SITL restarts, readme: "This count will be
  reset when SITL is re-started allowing the physics backend to reset the vehicle"): the
  vehicle is put back to the scenario's initial state and its clock to 0, then the frame is
  stepped. SITL sees the timestamp go back and takes it as a physics reset (SIM_JSON.cpp:
  "Detected physics reset");
- a gap in frame_count (frames lost): one step of 1 / frame_rate all the same, the gap
  counted. The readme gives the step as the frame rate's period, and SITL's clock follows
  the replies' timestamps (SIM_JSON.cpp adds each timestamp difference to its time), so a
  step per frame received keeps both clocks together; stepping over the gap would jump the
  vehicle forward in time on pulse widths it never saw;
- a datagram that is not a servo frame (bad size or magic, frame_rate 0): skipped and
  counted by reason, the first of each reason logged; nothing is sent back.

The server runs until :meth:`JsonPhysicsServer.stop` (another thread) or Ctrl-C (the
command), and always closes its socket.
"""

from __future__ import annotations

import socket
import threading
from collections.abc import Callable
from dataclasses import dataclass, field

from wievle_ocp.bridge.json_protocol import FrameError, parse_servo_frame, state_line
from wievle_ocp.bridge.vehicle import BridgeError, SitlVehicle

DEFAULT_PORT = 9002  # readme: "The physics backend should listen ... on port 9002"
_RECV_BYTES = 2048   # larger than a 72-byte frame: an oversized datagram is seen whole
_POLL_S = 0.1        # how often serve() looks at the stop flag while no frame comes


@dataclass
class LinkStats:
    """What the server has seen since it started.

    Attributes
    ----------
    frames : int
        Servo frames received (duplicates included, bad datagrams not).
    steps : int
        Plant steps taken.
    duplicates : int
        Frames that repeated the last frame_count (answered again, not stepped).
    lost : int
        Frame counts skipped over.
    resets : int
        Vehicle resets (frame_count went backwards).
    bad : dict of str to int
        Datagrams that were not servo frames, by reason ("size", "magic", "frame_rate").
    """

    frames: int = 0
    steps: int = 0
    duplicates: int = 0
    lost: int = 0
    resets: int = 0
    bad: dict[str, int] = field(default_factory=dict)

    def summary(self) -> str:
        """One line for the log."""
        bad = ", ".join(f"{n} {reason}" for reason, n in sorted(self.bad.items())) or "none"
        return (f"{self.frames} frames, {self.steps} steps, {self.duplicates} repeated, "
                f"{self.lost} lost, {self.resets} resets; bad datagrams: {bad}")


class JsonPhysicsServer:
    """The UDP end of SITL's JSON backend, stepping a :class:`SitlVehicle`.

    Parameters
    ----------
    vehicle : SitlVehicle
    bind : str
        IPv4 address to listen on (``"0.0.0.0"``: every interface, for a SITL on another
        machine).
    port : int
        UDP port (0: a free one, see :attr:`address`).
    log : callable, optional
        Receives one line per event (connection, reset, first bad datagram of a kind).

    Raises
    ------
    BridgeError
        The address cannot be bound (in use, not this machine's).
    """

    def __init__(self, vehicle: SitlVehicle, bind: str = "127.0.0.1",
                 port: int = DEFAULT_PORT, log: Callable[[str], None] | None = None) -> None:
        self.vehicle = vehicle
        self.stats = LinkStats()
        self._log = log or (lambda _line: None)
        self._stop = threading.Event()
        self._last_count: int | None = None
        self._last_reply = b""
        self._peer: tuple[str, int] | None = None
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind((bind, port))
        except OSError as exc:
            self._sock.close()
            raise BridgeError(f"--bind/--port: cannot listen on {bind}:{port}: "
                              f"{exc.strerror or exc}") from None
        self._sock.settimeout(_POLL_S)

    @property
    def address(self) -> tuple[str, int]:
        """(host, port) the server listens on."""
        host, port = self._sock.getsockname()[:2]
        return host, port

    def handle(self, data: bytes) -> bytes | None:
        """The reply to one datagram: the state line, or None for a datagram that is not a
        servo frame (counted in :attr:`stats`)."""
        try:
            frame = parse_servo_frame(data)
        except FrameError as exc:
            seen = self.stats.bad.get(exc.reason, 0)
            self.stats.bad[exc.reason] = seen + 1
            if seen == 0:
                self._log(f"skipped: {exc} (further ones counted, not logged)")
            return None
        stats, last = self.stats, self._last_count
        stats.frames += 1
        if last is not None and frame.frame_count == last:
            stats.duplicates += 1
            return self._last_reply
        if last is not None and frame.frame_count < last:
            stats.resets += 1
            self.vehicle.reset()
            self._log(f"frame_count {frame.frame_count} after {last}: SITL restarted, "
                      f"vehicle reset to its initial state")
        elif last is not None and frame.frame_count > last + 1:
            stats.lost += frame.frame_count - last - 1
        self._last_count = frame.frame_count
        self.vehicle.step(frame.pwm_us, frame.frame_rate_hz)
        stats.steps += 1
        self._last_reply = state_line(self.vehicle.time_s, self.vehicle.x,
                                      self.vehicle.accel_body())
        return self._last_reply

    def serve(self) -> LinkStats:
        """Answer frames until :meth:`stop`; the socket is closed on the way out, whatever
        ends the loop (a stop, Ctrl-C, a :class:`BridgeError`)."""
        try:
            while not self._stop.is_set():
                try:
                    data, peer = self._sock.recvfrom(_RECV_BYTES)
                except TimeoutError:
                    continue
                reply = self.handle(data)
                if reply is None:
                    continue
                if peer != self._peer:
                    self._peer = peer
                    self._log(f"frames from {peer[0]}:{peer[1]}: answering there")
                self._sock.sendto(reply, peer)
        finally:
            self._sock.close()
        return self.stats

    def stop(self) -> None:
        """Make :meth:`serve` return within its poll period (0.1 s); safe from any thread."""
        self._stop.set()
