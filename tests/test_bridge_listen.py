"""``wievle sitl --listen``: the ArduSub stand-in on a MAVLink link, tested from a client.

Both ends run on 127.0.0.1: the stand-in (:class:`MavlinkEndpoint` in a thread, or the
command in a subprocess) and a client written here with pymavlink directly, the way a
companion computer talks to ArduSub (an implementation of the protocol independent of the
stand-in's encoder: its own connection, its own parsing). Rates and times are measured on
the autopilot's clock (``time_boot_ms``, ``time_usec``), never on the wall clock; ``--speed``
only makes the runs short.

Oracles: ArduSub's documented values (MAV_TYPE_SUBMARINE, MANUAL = 19, SR0 defaults, neutral
1500 us, the parameter defaults); the harness's own simulation (``wievle_ocp.simulate``) of
the thrusts the pass-through pulses give, started from the state the telemetry reports;
ArduSub's depth conversion in ``wievle_ocp.vehicle_logs.read_log``.
"""

from __future__ import annotations

import os
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
import warnings
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

os.environ["MAVLINK20"] = "1"  # ArduSub's wire protocol, before pymavlink loads a dialect
from pymavlink import mavutil  # noqa: E402

from wievle_ocp.bridge.autopilot_standin import AutopilotStandin  # noqa: E402
from wievle_ocp.bridge.mavlink_endpoint import MavlinkEndpoint  # noqa: E402
from wievle_ocp.bridge.vehicle import BridgeError, SitlVehicle  # noqa: E402
from wievle_ocp.models.output_layer import thrust_curve  # noqa: E402
from wievle_ocp.models.thrusters import thruster_geometry  # noqa: E402
from wievle_ocp.scenario import Scenario, scenario_from_dict  # noqa: E402
from wievle_ocp.simulate import simulate  # noqa: E402
from wievle_ocp.vehicle_logs import read_log  # noqa: E402

SPEED = 10.0                            # simulated s per wall s
SURGE = (1700, 1700, 1300, 1300)        # thrusters 1, 2 ahead, 3, 4 astern (B4's surge row)
ID = mavutil.mavlink
LOOP_S = 1.0 / 200                      # the stand-in's loop period (AutopilotStandin default)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def scenario(thrust: tuple[float, ...] = (0.0,) * 4, duration: float = 1.0) -> Scenario:
    return scenario_from_dict({
        "name": "listen-test", "preset": "physical", "duration": duration,
        "initial": {"pose": [0.0, 0.0, 5.0, 0.0]},
        "reference": {"kind": "thrust", "value": [float(t) for t in thrust]}})


class Client:
    """A companion computer's end: pymavlink, system 255 (a GCS id, as ArduSub wants)."""

    def __init__(self, port: int, tlog: Path | None = None) -> None:
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255,
                                               dialect="ardupilotmega")
        # the stand-in at 10x sends a few thousand frames a second: keep them all
        self.conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        # a tlog as ground stations write it: arrival time (big-endian us) + the frame
        self.tlog = open(tlog, "wb") if tlog is not None else None  # noqa: SIM115

    def next(self, kinds: str | list[str], timeout: float) -> object:
        """The next message of ``kinds`` (None after ``timeout`` s), logging every one."""
        kinds = [kinds] if isinstance(kinds, str) else kinds
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            msg = self.conn.recv_match(blocking=True, timeout=0.05)
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            if self.tlog is not None:
                self.tlog.write(struct.pack(">Q", int(time.time() * 1e6)) + msg.get_msgbuf())
            if msg.get_type() in kinds:
                return msg
        return None

    def send(self, name: str, *args: object) -> None:
        getattr(self.conn.mav, f"{name}_send")(*args)

    def recv(self, kind: str | list[str], timeout: float = 5.0,
             until: Callable[[object], bool] | None = None) -> object:
        """The next message of a type (that satisfies ``until``); fails after ``timeout``
        wall seconds."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            msg = self.next(kind, 0.2)
            if msg is not None and (until is None or until(msg)):
                return msg
        raise AssertionError(f"no {kind} within {timeout} s")

    def collect(self, kinds: list[str], sim_s: float, clock: str = "ATTITUDE") -> list:
        """Every message of ``kinds`` until ``clock``'s time_boot_ms passes ``sim_s`` of
        autopilot time from the first one."""
        out, t_end = [], None
        deadline = time.monotonic() + sim_s / SPEED * 5 + 5
        while time.monotonic() < deadline:
            msg = self.next(kinds, 0.2)
            if msg is None:
                continue
            out.append(msg)
            if msg.get_type() == clock:
                t_end = t_end or msg.time_boot_ms + sim_s * 1e3
                if msg.time_boot_ms >= t_end:
                    return out
        raise AssertionError(f"{clock} did not cover {sim_s} s")

    def command(self, command: int, *params: float) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        self.send("command_long", 1, 1, command, 0, *p)
        ack = self.recv("COMMAND_ACK", until=lambda m: m.command == command)
        return ack.result

    def set_param(self, name: str, value: float) -> float:
        self.send("param_set", 1, 1, name.encode(), value, ID.MAV_PARAM_TYPE_REAL32)
        return self.recv("PARAM_VALUE", until=lambda m: m.param_id == name).param_value

    def interval(self, msg_id: int, hz: float) -> None:
        assert self.command(ID.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id,
                            1e6 / hz) == ID.MAV_RESULT_ACCEPTED

    def close(self) -> None:
        self.conn.close()
        if self.tlog is not None:
            self.tlog.close()


@pytest.fixture
def link() -> Iterator[Callable[..., Client]]:
    """Start a stand-in in a thread on a free loopback port and a client to it; the
    finalizer stops both and checks the server's thread ended."""
    started: list[tuple[MavlinkEndpoint, threading.Thread, Client]] = []

    def start(sc: Scenario | None = None, tlog: Path | None = None) -> Client:
        sc = sc or scenario()
        vehicle = SitlVehicle(sc.vehicle_params(), sc.initial_state, sc.current,
                              1.0 / sc.plant_hz)
        port = free_udp_port()
        endpoint = MavlinkEndpoint(AutopilotStandin(vehicle), f"udpin:127.0.0.1:{port}",
                                   SPEED)
        thread = threading.Thread(target=endpoint.serve, daemon=True)
        thread.start()
        client = Client(port, tlog)
        client.send("heartbeat", ID.MAV_TYPE_GCS, ID.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        client.recv("HEARTBEAT")
        started.append((endpoint, thread, client))
        return client

    yield start
    for endpoint, thread, client in started:
        client.close()
        endpoint.stop()
        thread.join(timeout=5.0)
        assert not thread.is_alive(), "the stand-in's thread did not stop"


def armed(hb: object) -> bool:
    return bool(hb.base_mode & ID.MAV_MODE_FLAG_SAFETY_ARMED)


def test_heartbeat_is_an_ardusub_in_manual_and_shows_arming(link) -> None:
    c = link()
    c.send("manual_control", 1, 0, 0, 500, 0, 0)   # pilot input: no failsafe (CRITICAL)
    hb = c.recv("HEARTBEAT", until=lambda m: m.system_status != ID.MAV_STATE_CRITICAL)
    assert (hb.type, hb.autopilot) == (ID.MAV_TYPE_SUBMARINE, ID.MAV_AUTOPILOT_ARDUPILOTMEGA)
    assert hb.custom_mode == 19 and mavutil.mode_mapping_sub[hb.custom_mode] == "MANUAL"
    assert hb.base_mode & ID.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and not armed(hb)
    assert hb.system_status == ID.MAV_STATE_STANDBY
    assert c.command(ID.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ID.MAV_RESULT_ACCEPTED
    c.send("manual_control", 1, 0, 0, 500, 0, 0)
    hb = c.recv("HEARTBEAT", until=armed)
    assert hb.system_status == ID.MAV_STATE_ACTIVE
    assert c.command(ID.MAV_CMD_COMPONENT_ARM_DISARM, 0) == ID.MAV_RESULT_ACCEPTED
    c.recv("HEARTBEAT", until=lambda m: not armed(m))
    assert c.command(ID.MAV_CMD_DO_MOTOR_TEST) == ID.MAV_RESULT_UNSUPPORTED


def test_parameters_read_back_list_read_and_set(link) -> None:
    c = link()
    c.send("param_request_list", 1, 1)
    first = c.recv("PARAM_VALUE")
    values = {first.param_id: first.param_value}
    while len(values) < first.param_count:
        m = c.recv("PARAM_VALUE")
        values[m.param_id] = m.param_value
        assert m.param_count == first.param_count
    expected = {"SERVO1_FUNCTION": 33, "SERVO2_FUNCTION": 34, "SERVO3_FUNCTION": 35,
                "SERVO4_FUNCTION": 36, "MOT_PWM_MIN": 1100, "MOT_PWM_MAX": 1900,
                "FS_PILOT_TIMEOUT": 3.0, "RC_OVERRIDE_TIME": 3.0, "BARO_PRIMARY": 1,
                "BARO2_GND_PRESS": 101325.0, "FRAME_CONFIG": 7}
    for name, value in expected.items():
        assert values[name] == pytest.approx(value), name
    # rho g / 9800 of the plant, so ArduSub's depth conversion gives the plant's depth
    params = scenario().vehicle_params()
    assert values["BARO_SPEC_GRAV"] == pytest.approx(
        params.hydrostatics.rho_kg_m3 * params.hydrostatics.g_m_s2 / 9800, rel=1e-6)
    c.send("param_request_read", 1, 1, b"RC_OVERRIDE_TIME", -1)
    assert c.recv("PARAM_VALUE").param_value == pytest.approx(3.0)
    assert c.set_param("RC_OVERRIDE_TIME", 0.5) == pytest.approx(0.5)
    c.send("param_request_read", 1, 1, b"", list(values).index("MOT_PWM_MAX"))
    m = c.recv("PARAM_VALUE")
    assert (m.param_id, m.param_value) == ("MOT_PWM_MAX", 1900.0)


def intervals_ms(msgs: list, kind: str) -> np.ndarray:
    return np.diff([m.time_boot_ms for m in msgs if m.get_type() == kind])


def test_set_message_interval_changes_the_attitude_rate_on_the_autopilot_clock(link) -> None:
    """ArduSub's SR0_EXTRA1 default 10 Hz until asked; then 25 Hz, then off. The intervals are
    multiples of the 5 ms loop, so 100 and 40 ms come out exactly; a datagram lost on
    loopback would show as one doubled interval, hence the median and the 90 % share."""
    c = link()
    before = c.collect(["ATTITUDE"], 2.0)
    gaps = intervals_ms(before, "ATTITUDE")
    assert np.median(gaps) == 100 and np.mean(gaps == 100) >= 0.9
    c.interval(ID.MAVLINK_MSG_ID_ATTITUDE, 25.0)
    c.recv("ATTITUDE")  # the first at the new rate
    after = c.collect(["ATTITUDE"], 2.0)
    gaps = intervals_ms(after, "ATTITUDE")
    assert np.median(gaps) == 40 and np.mean(gaps == 40) >= 0.9
    # -1 stops it: no ATTITUDE over 1 s of autopilot time (clocked by SCALED_IMU2 at 2 Hz)
    assert c.command(ID.MAV_CMD_SET_MESSAGE_INTERVAL, ID.MAVLINK_MSG_ID_ATTITUDE, -1) == 0
    time.sleep(0.2)
    while c.next(["ATTITUDE", "SCALED_IMU2"], 0.05) is not None:
        pass  # what was already in flight
    quiet = c.collect(["ATTITUDE", "SCALED_IMU2"], 1.0, clock="SCALED_IMU2")
    assert not [m for m in quiet if m.get_type() == "ATTITUDE"]


def test_disarmed_motors_are_neutral_but_pass_through_is_not_gated(link) -> None:
    """Disarmed, Motor1..4 (SERVOn_FUNCTION 33..36) give 1500 us whatever the pilot asks.
    An RCINn pass-through output is not the motors library's: ArduSub passes it disarmed
    too, which is why the companion must do the arming on that path (the issue's fact)."""
    c = link()
    c.send("manual_control", 1, 1000, 1000, 1000, 1000, 0)
    c.send("rc_channels_override", 1, 1, 1600, 1600, 1900, 1900, 1900, 1900, 0, 0)
    c.recv("SERVO_OUTPUT_RAW")
    servo = c.recv("SERVO_OUTPUT_RAW")  # one after the inputs surely arrived
    assert [getattr(servo, f"servo{n}_raw") for n in range(1, 5)] == [1500] * 4
    assert servo.servo5_raw == 0  # an output without a function is off
    c.set_param("SERVO1_FUNCTION", 51)  # RCIN1
    c.send("rc_channels_override", 1, 1, 1600, 65535, 65535, 65535, 65535, 65535, 65535,
           65535)
    servo = c.recv("SERVO_OUTPUT_RAW", until=lambda m: m.servo1_raw != 1500)
    assert (servo.servo1_raw, servo.servo2_raw) == (1600, 1500)


def rotation(phi: float, theta: float, psi: float) -> np.ndarray:
    """Body FRD -> NED, ZYX: Rz(psi) Ry(theta) Rx(phi), from SciPy (not the toolkit's)."""
    return Rotation.from_euler("ZYX", [psi, theta, phi]).as_matrix()


def state_at(msgs: list, t_ms: int) -> np.ndarray:
    """The 12-state the telemetry reports at ``t_ms``: LOCAL_POSITION_NED and ATTITUDE."""
    att = next(m for m in msgs if m.get_type() == "ATTITUDE" and m.time_boot_ms == t_ms)
    pos = next(m for m in msgs if m.get_type() == "LOCAL_POSITION_NED"
               and m.time_boot_ms == t_ms)
    phi, theta, psi = att.roll, att.pitch, att.yaw
    nu = rotation(phi, theta, psi).T @ np.array([pos.vx, pos.vy, pos.vz])
    return np.array([pos.x, pos.y, pos.z, phi, theta, psi, *nu,
                     att.rollspeed, att.pitchspeed, att.yawspeed])


def test_armed_pass_through_override_flies_as_the_harness_and_times_out(link) -> None:
    """SERVOn_FUNCTION = RCINn, armed, a surge override: the pulses reach the thrusters
    unchanged and the vehicle moves as the harness flies the same thrusts from the state the
    telemetry reports at the onset (float32 telemetry: the start state is known to ~6e-8
    relative, 3e-7 m of the 5 m depth; 0.9 s of the damped plant kept it at 3.5e-7 m when
    measured, so 1e-5 m leaves margin and still fails on a 1 us pulse error). After
    RC_OVERRIDE_TIME (set to 1 s) the outputs return to neutral while the vehicle stays armed;
    after FS_PILOT_TIMEOUT (3 s) the pilot-input failsafe (FS_PILOT_INPUT 2) disarms it."""
    c = link()
    for n in range(1, 5):
        c.set_param(f"SERVO{n}_FUNCTION", 50 + n)
    c.set_param("RC_OVERRIDE_TIME", 1.0)
    for msg_id in (ID.MAVLINK_MSG_ID_ATTITUDE, ID.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                   ID.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW):
        c.interval(msg_id, 200.0)   # every loop step: the onset is seen to the step
    assert c.command(ID.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    kinds = ["ATTITUDE", "LOCAL_POSITION_NED", "SERVO_OUTPUT_RAW", "HEARTBEAT"]
    msgs = c.collect(kinds, 0.05)   # the state before the onset is in here or just after
    c.send("rc_channels_override", 1, 1, *SURGE, 0, 0, 0, 0)
    msgs += c.collect(kinds, 4.5)
    servo = [m for m in msgs if m.get_type() == "SERVO_OUTPUT_RAW"]
    pulses = [tuple(getattr(m, f"servo{n}_raw") for n in range(1, 5)) for m in servo]
    k_on = pulses.index(SURGE)
    # the override drove the plant over the step that ends at this message's time
    t_on_ms = round(servo[k_on].time_usec / 1000) - round(LOOP_S * 1000)
    k_off = next(k for k in range(k_on, len(pulses)) if pulses[k] != SURGE)
    assert pulses[k_off] == (1500,) * 4
    t_off = servo[k_off].time_usec * 1e-6
    assert t_off - t_on_ms * 1e-3 == pytest.approx(1.0 + LOOP_S, abs=LOOP_S + 1e-9)

    x0 = state_at(msgs, t_on_ms)
    params = scenario().vehicle_params()
    thrust = thrust_curve(params).thrust(np.array(SURGE, dtype=float))
    oracle = simulate(replace(scenario(tuple(thrust), duration=0.9), initial_state=x0),
                      jit=False)
    positions = {m.time_boot_ms: np.array([m.x, m.y, m.z]) for m in msgs
                 if m.get_type() == "LOCAL_POSITION_NED"}
    compared = 0
    for t, x in zip(oracle.t, oracle.x, strict=True):
        t_ms = t_on_ms + round(t * 1e3)
        if t_ms in positions:
            np.testing.assert_allclose(positions[t_ms], x[0:3], atol=1e-5)
            compared += 1
    assert compared > 0.9 * len(oracle.t)
    assert oracle.x[-1][0] - oracle.x[0][0] > 0.3   # it did move ahead (0.47 m)
    # the pilot-input failsafe: disarmed FS_PILOT_TIMEOUT after the last input, and
    # CRITICAL until input returns
    hb = c.recv("HEARTBEAT", until=lambda m: not armed(m), timeout=10)
    assert hb.system_status == ID.MAV_STATE_CRITICAL
    last = c.recv("SERVO_OUTPUT_RAW")
    assert last.time_usec * 1e-6 >= t_on_ms * 1e-3 + 3.0 - LOOP_S


def test_manual_control_surge_moves_forward_through_the_mixer(link) -> None:
    """MANUAL_CONTROL x = 1000 (throttle 500 neutral): ArduSub's joystick mapping gives
    forward RC5 = 1500 + 0.4 x 0.5 x 1000 = 1700 us, i.e. half the forward reach; the
    mixer's pulses give thrusters 1, 2 ahead and 3, 4 astern (the surge row of B4), half the
    largest pure surge force the thrusters can give and nothing else, and the
    vehicle moves north at heading 0 without turning. With no more input, the pilot-input
    failsafe after FS_PILOT_TIMEOUT (3 s) disarms and the outputs go neutral."""
    c = link()
    c.interval(ID.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20.0)
    assert c.command(ID.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    start = c.recv("LOCAL_POSITION_NED")
    end = start
    while end.time_boot_ms < start.time_boot_ms + 2000:
        # one input per position report, 50 ms of autopilot time apart: paced by the
        # autopilot's clock, far inside the 3 s timeout whatever the machine's load
        c.send("manual_control", 1, 1000, 0, 500, 0, 0)
        end = c.recv("LOCAL_POSITION_NED")
    servo = c.recv("SERVO_OUTPUT_RAW")
    pulses = np.array([getattr(servo, f"servo{n}_raw") for n in range(1, 5)], dtype=float)
    assert pulses[0] == pulses[1] > 1500 and pulses[2] == pulses[3] < 1500
    # half the surge reach: with Y = Z = N = 0 the B4 rows force T = (a, a, -a, -a), so
    # X_max = 2 min(T_FWD, |T_REV|); the 1 us rounding of the pulses leaves < 0.1 N each
    params = scenario().vehicle_params()
    t = params.thrusters
    wrench = thruster_geometry(params).B4 @ thrust_curve(params).thrust(pulses)
    np.testing.assert_allclose(wrench, [0.5 * 2 * min(t.t_fwd_n, -t.t_rev_n), 0, 0, 0],
                               atol=0.3)
    assert end.x - start.x > 0.5 and end.vx > 0.1
    assert abs(end.y - start.y) < 0.01 * (end.x - start.x)
    att = c.recv("ATTITUDE")
    assert abs(att.yaw) < 1e-3
    c.recv("HEARTBEAT", until=lambda m: not armed(m))
    servo = c.recv("SERVO_OUTPUT_RAW")
    servo = c.recv("SERVO_OUTPUT_RAW")
    assert [getattr(servo, f"servo{n}_raw") for n in range(1, 5)] == [1500] * 4


def test_scaled_imu2_is_the_specific_force_of_the_reported_motion(link) -> None:
    """Pushed ahead from rest (MANUAL_CONTROL x = 1000): SCALED_IMU2 reads R^T (dv/dt - g) in mG
    (ArduPilot's 9.80665 m/s^2 per G) with dv/dt the central difference of the reported NED
    velocity over +-5 ms (float32 velocities: < 1e-4 m/s^2 of error) and the gyro p, q, r in
    mrad/s. Tolerance 1.5 mG: the 0.5 mG rounding of the integer fields plus the central
    difference's error on the decaying acceleration (|d3v/dt3| dt^2 / 6, below 0.1 mG)."""
    c = link()
    for msg_id in (ID.MAVLINK_MSG_ID_ATTITUDE, ID.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                   ID.MAVLINK_MSG_ID_SCALED_IMU2, ID.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW):
        c.interval(msg_id, 200.0)
    assert c.command(ID.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    c.send("manual_control", 1, 1000, 0, 500, 0, 0)
    msgs = c.collect(["ATTITUDE", "LOCAL_POSITION_NED", "SCALED_IMU2", "SERVO_OUTPUT_RAW"],
                     1.0)
    # where the pulses step, the thrust lag kinks the acceleration (a jerk step of
    # ~ dT / (tau m)); a central difference across it is off by up to jerk dt / 4: skip it
    servo = {round(m.time_usec / 1000): m.servo1_raw for m in msgs
             if m.get_type() == "SERVO_OUTPUT_RAW"}
    by = {kind: {m.time_boot_ms: m for m in msgs if m.get_type() == kind}
          for kind in ("ATTITUDE", "LOCAL_POSITION_NED", "SCALED_IMU2")}
    g = scenario().vehicle_params().hydrostatics.g_m_s2
    checked = 0
    for t_ms, imu in by["SCALED_IMU2"].items():
        pos = by["LOCAL_POSITION_NED"]
        if t_ms - 5 not in pos or t_ms + 5 not in pos or t_ms not in by["ATTITUDE"] or \
                len({servo.get(t_ms + d) for d in (-5, 0, 5, 10)}) != 1:
            continue
        before, after = pos[t_ms - 5], pos[t_ms + 5]
        a = (np.array([after.vx, after.vy, after.vz])
             - np.array([before.vx, before.vy, before.vz])) / 0.010
        x = state_at(msgs, t_ms)
        f = rotation(*x[3:6]).T @ (a - np.array([0.0, 0.0, g]))
        np.testing.assert_allclose([imu.xacc, imu.yacc, imu.zacc], f / 9.80665 * 1e3, atol=1.5)
        np.testing.assert_allclose([imu.xgyro, imu.ygyro, imu.zgyro], x[9:12] * 1e3, atol=0.5)
        checked += 1
    assert checked > 100
    # it did accelerate, so this is more than -1 G at rest
    assert max(m.xacc for m in by["SCALED_IMU2"].values()) > 20


def test_a_tlog_recorded_by_the_client_reads_without_warnings(link, tmp_path) -> None:
    """What a ground station records from the stand-in reads as a vehicle log: the
    parameters are all there (no default stands in), the depth from SCALED_PRESSURE2 by
    ArduSub's conversion is the plant's depth (float32 hPa: 1e-4 m is ~10 ulp of 1063 hPa
    times 100 / 9800 / 1.0)."""
    tlog = tmp_path / "run.tlog"
    c = link(tlog=tlog)
    c.send("param_request_list", 1, 1)
    c.collect(["ATTITUDE", "PARAM_VALUE", "SCALED_PRESSURE2", "LOCAL_POSITION_NED"], 6.0)
    c.tlog.flush()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        log = read_log(tlog)
    assert log.warnings == ()
    assert log.params.motor_channels == (1, 2, 3, 4)
    assert log.firmware.startswith("wievle-ocp")
    depth, own = log.channels.depth, log.channels.ardusub_depth
    assert depth is not None and own is not None and len(depth.t) >= 5
    common, i, j = np.intersect1d(depth.t, own.t, return_indices=True)
    assert len(common) >= 5
    np.testing.assert_allclose(depth["z"][i], own["z"][j], atol=1e-4)


def test_the_command_serves_and_stops_on_ctrl_c() -> None:
    port = free_udp_port()
    proc = subprocess.Popen([sys.executable, "-m", "wievle_ocp.cli", "sitl", "--listen",
                             f"udpin:127.0.0.1:{port}", "--speed", "5"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    client = Client(port)
    try:
        deadline = time.monotonic() + 60
        hb = None
        while hb is None and time.monotonic() < deadline:
            client.send("heartbeat", ID.MAV_TYPE_GCS, ID.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            hb = client.next("HEARTBEAT", 0.5)
        assert hb is not None and hb.type == ID.MAV_TYPE_SUBMARINE
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=20)
    finally:
        client.close()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert "ArduSub stand-in" in out and "stopped: t = " in out, out


def test_bad_set_up_is_one_line() -> None:
    sc = scenario()
    vehicle = SitlVehicle(sc.vehicle_params(), sc.initial_state)
    with pytest.raises(BridgeError, match="--speed"):
        MavlinkEndpoint(AutopilotStandin(vehicle), "udpin:127.0.0.1:0", 0.0)
    with pytest.raises(BridgeError, match="--listen"):
        MavlinkEndpoint(AutopilotStandin(vehicle), "serial:/dev/null", 1.0)


def feed(standin: AutopilotStandin, link: object, msg: object) -> list:
    """Hand ``msg`` to the stand-in as it would arrive from ``link``'s system (packed and
    parsed: the header carries the sender)."""
    return standin.handle(ID.MAVLink(None).decode(bytearray(msg.pack(link))))


@pytest.mark.parametrize(("axes", "row", "sign"), [
    ((0, 0, 1000, 0), 2, -1.0),     # throttle full up: heave force up (body z is down)
    ((0, 0, 0, 0), 2, 1.0),         # throttle full down
    ((0, 1000, 500, 0), 1, 1.0),    # lateral right: +Y
    ((0, 0, 500, 1000), 3, 1.0),    # yaw right: +N (clockwise seen from above)
    ((-1000, 0, 500, 0), 0, -1.0),  # backwards
])
def test_manual_control_axes_push_the_way_ardusub_pilots_expect(axes, row, sign) -> None:
    """Without a socket: MANUAL_CONTROL (x, y, z, r) armed gives pulses whose wrench B4 T
    points along the one axis asked, with the sign ArduSub's pilot expects; the other three
    components stay at the pulses' 1 us rounding (< 0.5 N, N m)."""
    sc = scenario()
    params = sc.vehicle_params()
    standin = AutopilotStandin(SitlVehicle(params, sc.initial_state))
    link = ID.MAVLink(None, srcSystem=255, srcComponent=0)
    feed(standin, link, link.command_long_encode(1, 1, ID.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                 1, 0, 0, 0, 0, 0, 0))
    x, y, z, r = axes
    feed(standin, link, link.manual_control_encode(1, x, y, z, r, 0))
    pulses = np.array(standin.outputs_us()[:4], dtype=float)
    wrench = thruster_geometry(params).B4 @ thrust_curve(params).thrust(pulses)
    assert sign * wrench[row] > 5.0 * (0.1 if row == 3 else 1.0)
    others = np.delete(wrench, row)
    np.testing.assert_allclose(others, 0.0, atol=0.5)
    # a MANUAL_CONTROL aimed at another system changes nothing
    feed(standin, link, link.manual_control_encode(2, 0, 0, 500, 0, 0))
    assert standin.outputs_us()[:4] == pulses.astype(int).tolist()


def test_rc_override_ignore_and_release_values_as_mavlink_defines() -> None:
    """Without a socket: on pass-through outputs, 65535 leaves a channel as it was, 0 on
    channels 1..8 releases it (neutral here: no RC receiver), and so does 65534 on 9..18,
    where 0 leaves it alone."""
    sc = scenario()
    standin = AutopilotStandin(SitlVehicle(sc.vehicle_params(), sc.initial_state))
    link = ID.MAVLink(None, srcSystem=255, srcComponent=0)
    standin.params.update({"SERVO1_FUNCTION": 51, "SERVO2_FUNCTION": 52,
                           "SERVO3_FUNCTION": 59, "SERVO4_FUNCTION": 60})  # RCIN1, 2, 9, 10
    feed(standin, link, link.command_long_encode(1, 1, ID.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                 1, 0, 0, 0, 0, 0, 0))

    def override(ch1: int, ch2: int, ch9: int, ch10: int) -> list[int]:
        chans = [65535] * 18
        chans[0], chans[1], chans[8], chans[9] = ch1, ch2, ch9, ch10
        feed(standin, link, link.rc_channels_override_encode(1, 1, *chans))
        return standin.outputs_us()[:4]

    assert override(1600, 1400, 1700, 1300) == [1600, 1400, 1700, 1300]
    assert override(65535, 0, 0, 65534) == [1600, 1500, 1700, 1500]
    # from a system other than SYSID_MYGCS (255): ignored, as ArduSub ignores it
    other = ID.MAVLink(None, srcSystem=200, srcComponent=0)
    feed(standin, other, other.rc_channels_override_encode(1, 1, *([1900] * 18)))
    feed(standin, other, other.manual_control_encode(1, 1000, 0, 500, 0, 0))
    assert standin.outputs_us()[:4] == [1600, 1500, 1700, 1500]
