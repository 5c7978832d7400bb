"""``wievle sitl --ardupilot-json`` against ArduPilot's SITL JSON protocol as documented.

Oracles:

- the protocol of ``libraries/SITL/examples/JSON/readme.md`` (ArduPilot): the frames are
  packed here with ``struct`` from its layout (uint16 magic 18458 / 29569, uint16
  frame_rate, uint32 frame_count, uint16 pwm[16 | 32], little-endian as SITL's struct lies
  in memory on x86-64), sent over a real UDP socket on 127.0.0.1, and the replies parsed with
  ``json.loads`` and checked field by field in the readme's units and frames (NED earth,
  body FRD, rad, m/s^2 specific force);
- how ``libraries/SITL/SIM_JSON.cpp`` reads a reply (the text between the last two
  newlines, a vector right after ``"key":``), for the line's framing;
- the harness's own simulation of the same thrust (``wievle_ocp.simulate`` on an
  open-loop thrust scenario) for the trajectory;
- finite differences of the replied velocity, position and attitude for the
  accelerometer (specific force a - g in body axes, with the rotation built here), the
  gyro (ZYX Euler kinematics) and the velocity: independent of the bridge's formulas.
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from wievle_ocp.bridge.ardupilot_json import JsonPhysicsServer
from wievle_ocp.bridge.vehicle import BridgeError, SitlVehicle
from wievle_ocp.models.output_layer import thrust_curve
from wievle_ocp.scenario import Scenario, scenario_from_dict, thrust_level
from wievle_ocp.simulate import simulate

MAGIC_16, MAGIC_32 = 18458, 29569      # readme: the two servo packet versions
REQUIRED = {"timestamp", "imu", "position", "velocity", "attitude"}
NEUTRAL = 1500
SURGE = (1700, 1700, 1300, 1300)       # thrusters 1, 2 ahead, 3, 4 astern (B's surge row)
YAW = (1650, 1350, 1650, 1350)         # thrusters 1, 3 against 2, 4 (B's yaw row: + - + -)


def frame(count: int, motors: Sequence[int], rate: int = 400, magic: int = MAGIC_16,
          channels: Sequence[int] = (1, 2, 3, 4), rest: int = 0) -> bytes:
    """A servo frame in the readme's layout, motors' pulses on ``channels``."""
    n = 16 if magic == MAGIC_16 else 32
    pwm = [rest] * n
    for channel, value in zip(channels, motors, strict=True):
        pwm[channel - 1] = value
    return struct.pack(f"<HHI{n}H", magic, rate, count, *pwm)


def rotation(phi: float, theta: float, psi: float) -> np.ndarray:
    """Body FRD -> NED, ZYX: Rz(psi) Ry(theta) Rx(phi), from SciPy (not the toolkit's)."""
    return Rotation.from_euler("ZYX", [psi, theta, phi]).as_matrix()


def scenario(preset: str = "physical", pose: Sequence[float] = (0.0, 0.0, 5.0, 0.0),
             attitude: Sequence[float] = (0.0, 0.0), thrust: Sequence[float] = (0.0,) * 4,
             duration: float = 1.0, current: Sequence[float] = (0.0, 0.0, 0.0)) -> Scenario:
    """An open-loop thrust scenario: the harness's oracle and the bridge's initial state."""
    return scenario_from_dict({
        "name": "bridge-test", "preset": preset, "duration": duration,
        "initial": {"pose": list(pose), "attitude": list(attitude)},
        "reference": {"kind": "thrust", "value": [float(t) for t in thrust]},
        "disturbance": {"current": list(current)}})


class Link:
    """A UDP client talking to a server thread; what SITL's end does."""

    def __init__(self, server: JsonPhysicsServer) -> None:
        self.server = server
        self.thread = threading.Thread(target=server.serve, daemon=True)
        self.thread.start()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.settimeout(5.0)

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.server.address)

    def raw(self, data: bytes) -> bytes:
        """Send a datagram, return the reply datagram (its bytes)."""
        self.send(data)
        reply, peer = self.sock.recvfrom(65536)
        assert peer == self.server.address
        return reply

    def exchange(self, data: bytes) -> dict:
        return parse_reply(self.raw(data))

    def close(self) -> None:
        self.server.stop()
        self.thread.join(timeout=5.0)
        self.sock.close()


def parse_reply(reply: bytes) -> dict:
    """One reply as the readme specifies it: "\\n" + one JSON object + "\\n"."""
    text = reply.decode("ascii")
    assert text.startswith("\n") and text.endswith("\n") and text.count("\n") == 2, text
    message = json.loads(text)
    assert REQUIRED <= set(message), message
    assert set(message["imu"]) >= {"gyro", "accel_body"}, message
    for key in ("position", "velocity", "attitude"):
        assert len(message[key]) == 3 and all(isinstance(v, float) for v in message[key])
    for key in ("gyro", "accel_body"):
        assert len(message["imu"][key]) == 3
    return message


@pytest.fixture
def link() -> Iterator[Callable[..., Link]]:
    """Start a server (its vehicle from a scenario) in a thread on a free loopback port;
    the finalizer stops it and checks that the thread ended and the socket closed."""
    links: list[Link] = []

    def start(sc: Scenario | None = None, channels: Sequence[int] = (1, 2, 3, 4)) -> Link:
        sc = sc or scenario()
        vehicle = SitlVehicle(sc.vehicle_params(), sc.initial_state, sc.current,
                              1.0 / sc.plant_hz, channels)
        links.append(Link(JsonPhysicsServer(vehicle, "127.0.0.1", 0)))
        return links[-1]

    yield start
    for lk in links:
        lk.close()
        assert not lk.thread.is_alive(), "the server thread did not stop"
        assert lk.server._sock.fileno() == -1, "the server's socket was left open"


def fly(lk: Link, motors: Sequence[int], n: int, rate: int = 400, start: int = 0) -> list:
    return [lk.exchange(frame(start + k, motors, rate)) for k in range(n)]


def hover_pwm(preset: str) -> int:
    from wievle_ocp.models.params import load_params

    params = load_params(preset)
    return round(thrust_curve(params).pwm_at(thrust_level("hover", params)))


def test_at_rest_at_hover_pwm_it_stays_put_and_feels_minus_g(link) -> None:
    """Level and at rest, the accelerometer reads the specific force -R^T g = (0, 0, -g)
    in FRD (ArduPilot's own JSON example, pybullet/robot.py, sends accel.z - 9.8 for a
    vehicle at rest); the timestamp advances by exactly one frame period per frame."""
    lk = link()
    rate = 400
    replies = fly(lk, [hover_pwm("physical")] * 4, 400, rate)   # 1 s
    g = 9.81  # the physical preset's hydrostatics.g_m_s2
    for k, r in enumerate(replies):
        assert r["timestamp"] == (k + 1) / rate
    last = replies[-1]
    # hover thrust is 1529.8 us: the whole-microsecond pulse leaves < 0.01 N per thruster
    np.testing.assert_allclose(last["position"], [0.0, 0.0, 5.0], atol=5e-3)
    np.testing.assert_allclose(last["velocity"], [0.0, 0.0, 0.0], atol=5e-3)
    np.testing.assert_allclose(last["attitude"], [0.0, 0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(last["imu"]["gyro"], [0.0, 0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(last["imu"]["accel_body"], [0.0, 0.0, -g], atol=5e-3)


def test_surge_follows_the_harness_and_moves_forward(link) -> None:
    """A surge pattern of pulses moves the vehicle ahead (north at heading 0) exactly as the
    harness flies the same thrusts (T200 curve and thrust lag included)."""
    sc = scenario(thrust=thrust_curve(scenario().vehicle_params()).thrust(np.array(SURGE)),
                  duration=2.0)
    oracle = simulate(sc, jit=False)
    lk = link(sc)
    rate = 400
    replies = fly(lk, SURGE, 800, rate)           # 2 s at 400 Hz; the harness logs at 100 Hz
    for i in range(1, len(oracle.t)):
        r = replies[4 * i - 1]
        assert r["timestamp"] == pytest.approx(oracle.t[i], abs=1e-12)
        x = oracle.x[i]
        np.testing.assert_allclose(r["position"], x[0:3], atol=1e-7)
        np.testing.assert_allclose(r["attitude"], x[3:6], atol=1e-7)
        np.testing.assert_allclose(r["velocity"], rotation(*x[3:6]) @ x[6:9], atol=1e-7)
        np.testing.assert_allclose(r["imu"]["gyro"], x[9:12], atol=1e-7)
    north = [r["velocity"][0] for r in replies]
    assert north[-1] > 0.1 and np.all(np.diff(north) > 0)


def test_accel_gyro_and_velocity_agree_with_finite_differences(link) -> None:
    """From a tilted, yawed start in a current, under thrust: accel_body = R^T (dv/dt - g)
    (NED gravity down), gyro = the body FRD rates of the attitude's ZYX kinematics, and
    velocity = d(position)/dt, all by central differences of the replies."""
    sc = scenario(attitude=(20.0, -10.0), pose=(0.0, 0.0, 5.0, 30.0), current=(0.2, -0.1, 0.0))
    lk = link(sc)
    rate = 1000
    dt = 1.0 / rate
    replies = fly(lk, SURGE, 300, rate)
    g = np.array([0.0, 0.0, 9.81])
    for k in range(1, len(replies) - 1, 7):
        before, now, after = replies[k - 1], replies[k], replies[k + 1]
        phi, theta, psi = now["attitude"]
        accel_ned = (np.subtract(after["velocity"], before["velocity"])) / (2 * dt)
        f = rotation(phi, theta, psi).T @ (accel_ned - g)
        np.testing.assert_allclose(now["imu"]["accel_body"], f, atol=2e-3)
        rates = (np.subtract(after["attitude"], before["attitude"])) / (2 * dt)
        d_phi, d_theta, d_psi = rates
        pqr = [d_phi - math.sin(theta) * d_psi,
               math.cos(phi) * d_theta + math.sin(phi) * math.cos(theta) * d_psi,
               -math.sin(phi) * d_theta + math.cos(phi) * math.cos(theta) * d_psi]
        np.testing.assert_allclose(now["imu"]["gyro"], pqr, atol=1e-4)
        v = (np.subtract(after["position"], before["position"])) / (2 * dt)
        np.testing.assert_allclose(now["velocity"], v, atol=1e-5)
    # the start is tilted: gravity shows on all three axes (sign checks of R^T g)
    f0 = replies[0]["imu"]["accel_body"]
    assert f0[0] < -1.0 and f0[1] < -2.0 and f0[2] < -8.0


def test_yaw_pattern_turns_the_heading_clockwise_as_ardupilot_counts_it(link) -> None:
    """ArduPilot's yaw is clockwise seen from above (north towards east), its gyro z is
    positive then: the yaw pattern turns the heading that way, as in the harness, and a
    surge afterwards carries the vehicle with a component east."""
    params = scenario().vehicle_params()
    sc = scenario(thrust=thrust_curve(params).thrust(np.array(YAW)), duration=3.0)
    oracle = simulate(sc, jit=False)
    lk = link(sc)
    replies = fly(lk, YAW, 1200)                  # 3 s at 400 Hz
    yaw = np.array([r["attitude"][2] for r in replies])
    assert replies[-1]["imu"]["gyro"][2] > 0.0 and 0.0 < yaw[-1] < math.pi
    assert np.all(np.diff(yaw[40:]) > 0)
    assert yaw[-1] == pytest.approx(oracle.x[-1, 5], abs=1e-7)
    after = fly(lk, SURGE, 400, start=1200)
    heading = after[-1]["attitude"][2]
    north, east = after[-1]["velocity"][0:2]
    assert east > 0.0 and math.atan2(east, north) == pytest.approx(heading, abs=0.3)


def test_a_repeated_frame_is_answered_again_without_a_step(link) -> None:
    """SITL repeats a frame when its reply was lost: the same state comes back (same
    timestamp), the plant does not move, and the next frame steps one period on."""
    lk = link()
    first = lk.raw(frame(0, SURGE))
    second = lk.raw(frame(1, SURGE))
    again = lk.raw(frame(1, SURGE))
    assert again == second
    third = lk.exchange(frame(2, SURGE))
    assert third["timestamp"] == 3 / 400
    assert parse_reply(first)["timestamp"] == 1 / 400
    assert lk.server.stats.duplicates == 1 and lk.server.stats.steps == 3


def test_frame_count_back_to_zero_resets_the_vehicle(link) -> None:
    """SITL restarted: the count starts again from 0, the vehicle from its initial state
    and the physics clock from 0 (the first reply of the new run equals the first of the
    old one)."""
    lk = link()
    first = lk.exchange(frame(0, SURGE))
    moved = fly(lk, SURGE, 200, start=1)[-1]
    assert moved["position"][0] > 1e-3
    restart = lk.exchange(frame(0, SURGE))
    assert restart == first
    assert lk.server.stats.resets == 1


def test_lost_frames_are_counted_and_stepped_one_period(link) -> None:
    """A gap in frame_count: the frames in it are counted as lost; the physics takes one
    step of 1 / frame_rate, as for every frame received (documented choice)."""
    lk = link()
    fly(lk, SURGE, 3)
    after_gap = lk.exchange(frame(10, SURGE))
    assert after_gap["timestamp"] == 4 / 400
    assert lk.server.stats.lost == 7


def test_a_new_frame_rate_changes_the_step_and_the_clock_goes_on(link) -> None:
    """SIM_RATE_HZ changed while running: from then on each frame steps the new period; the
    physics time carries on from where it was (SITL adds each timestamp difference)."""
    lk = link()
    fly(lk, SURGE, 10, rate=400)
    faster = fly(lk, SURGE, 10, rate=1000, start=10)
    assert [r["timestamp"] for r in faster] == pytest.approx(
        [10 / 400 + (k + 1) / 1000 for k in range(10)], abs=1e-15, rel=0)
    assert np.all(np.diff([r["timestamp"] for r in faster]) == pytest.approx(1e-3, abs=1e-15))


def test_bad_datagrams_are_skipped_counted_and_not_answered(link) -> None:
    """A wrong magic, a short or long datagram, a frame rate of 0: no reply (the next reply
    on the socket is the good frame's), counted by reason, the server goes on."""
    lk = link()
    good = frame(0, SURGE)
    for bad in (struct.pack("<HHI16H", 1234, 400, 0, *[1500] * 16), good[:20], good + b"\0\0",
                struct.pack("<HHI16H", MAGIC_16, 0, 0, *[1500] * 16), b""):
        lk.send(bad)
    reply = lk.exchange(good)
    assert reply["timestamp"] == 1 / 400
    assert lk.server.stats.bad == {"magic": 1, "size": 3, "frame_rate": 1}
    assert lk.server.stats.frames == 1


def test_channel_map_32_channels_neutral_and_clipping(link) -> None:
    """Thruster k takes the pulse of its output channel (--channels, the n of
    SERVOn_FUNCTION = 33 + k), in a 32-channel frame (magic 29569) too; 0 us (output
    disabled) is neutral; pulses beyond [1100, 1900] us are clipped."""
    reference = link()
    moved = [reference.exchange(frame(k, SURGE)) for k in range(50)]
    channels = (9, 3, 20, 32)
    mapped = link(channels=channels)
    got = [mapped.exchange(frame(k, SURGE, magic=MAGIC_32, channels=channels, rest=1900))
           for k in range(50)]
    assert got == moved
    neutral = link()
    still = [neutral.exchange(frame(k, [NEUTRAL] * 4)) for k in range(20)]
    disabled = link()
    assert [disabled.exchange(frame(k, [0] * 4)) for k in range(20)] == still
    clipped, limits = link(), link()
    beyond = [clipped.exchange(frame(k, (2200, 2000, 900, 1000))) for k in range(20)]
    assert beyond == [limits.exchange(frame(k, (1900, 1900, 1100, 1100))) for k in range(20)]


def test_a_channel_beyond_the_frame_stops_with_one_clear_error() -> None:
    """A thruster mapped to output 20 while SITL sends 16 outputs is a set-up error, named."""
    sc = scenario()
    vehicle = SitlVehicle(sc.vehicle_params(), sc.initial_state, channels=(1, 2, 3, 20))
    server = JsonPhysicsServer(vehicle, "127.0.0.1", 0)
    try:
        with pytest.raises(BridgeError, match="thruster 4 on output 20.*16 outputs"):
            server.handle(frame(0, SURGE))
    finally:
        server.stop()
        server.serve()    # returns at once (stopped) and closes the socket


def test_the_reply_suits_sitls_parser() -> None:
    """SIM_JSON.cpp reads a vector with sscanf("[%f, %f, %f]") right after ``"key":`` and
    the timestamp with atof there: no space after a colon; a reply goes to the sender."""
    sc = scenario()
    vehicle = SitlVehicle(sc.vehicle_params(), sc.initial_state)
    server = JsonPhysicsServer(vehicle, "127.0.0.1", 0)
    thread = threading.Thread(target=server.serve)
    thread.start()
    a, b = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
    try:
        for s in (a, b):
            s.settimeout(5.0)
        a.sendto(frame(0, SURGE), server.address)
        line = a.recv(65536)
        for key in ("gyro", "accel_body", "position", "velocity", "attitude"):
            assert f'"{key}":['.encode() in line
        assert b'"timestamp":0.0025' in line and b": " not in line
        b.sendto(frame(1, SURGE), server.address)   # SITL moved to another port: follow it
        assert parse_reply(b.recv(65536))["timestamp"] == 2 / 400
    finally:
        server.stop()
        thread.join(5.0)
        a.close()
        b.close()
    assert not thread.is_alive()


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_the_command_answers_and_stops_cleanly_on_ctrl_c() -> None:
    """``wievle sitl --ardupilot-json --port N``: answers frames, and Ctrl-C (SIGINT) ends it
    with status 0 and its summary."""
    port = _free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "wievle_ocp.cli", "sitl", "--ardupilot-json", "--port",
         str(port), "--preset", "physical"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert "waiting for SITL's frames" in proc.stdout.readline()
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.settimeout(30.0)
            for k in range(3):
                s.sendto(frame(k, SURGE), ("127.0.0.1", port))
                reply = parse_reply(s.recv(65536))
            assert reply["timestamp"] == 3 / 400
            assert reply["position"][2] == pytest.approx(5.0, abs=1e-3)
        time.sleep(0.2)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert "stopped at t = 0.007 s: 3 frames, 3 steps" in out, out


def test_the_command_refuses_a_bad_set_up_in_one_line() -> None:
    """No mode, a bad channel list, a port in use: status 2 and one line each."""
    env = dict(os.environ)
    cmd = [sys.executable, "-m", "wievle_ocp.cli", "sitl"]
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=60)
    assert done.returncode == 2 and "--ardupilot-json" in done.stderr
    done = subprocess.run(cmd + ["--ardupilot-json", "--channels", "1,2,2,4"],
                          capture_output=True, text=True, env=env, timeout=60)
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
    assert "--channels" in done.stderr
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("127.0.0.1", 0))
        port = busy.getsockname()[1]
        done = subprocess.run(cmd + ["--ardupilot-json", "--port", str(port)],
                              capture_output=True, text=True, env=env, timeout=60)
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
    assert f"cannot listen on 127.0.0.1:{port}" in done.stderr

