"""Reading real vehicle logs (wievle_ocp.vehicle_logs, ``wievle log info``).

The three BlueROV2 logs (ArduSub 4.1.0 / 4.1.1, two telemetry logs and a DataFlash log)
are read from the shared data folder beside the repository (``../shared/data/ardusub``,
its README gives their provenance), or from ``$WIEVLE_ARDUSUB_LOGS``; the tests that need
them skip where they are absent. Each fact is checked against an independent reading:
pymavlink's own robust parse loop (``mavutil.mavlink_connection(robust_parsing=True)``:
``BAD_DATA`` for a failed frame, sources from the frame headers) and its DataFlash reader.
"""

from __future__ import annotations

import json
import os
import struct
import warnings
from collections import Counter
from collections.abc import Iterator
from functools import cache
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink import DFReader, mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from wievle_ocp.cli import main
from wievle_ocp.models.dynamics import STATE_NAMES_6DOF
from wievle_ocp.vehicle_logs import LogError, read_log
from wievle_ocp.vehicle_logs.info import summary
from wievle_ocp.vehicle_logs.segments import stretches

LOGS = Path(os.environ.get("WIEVLE_ARDUSUB_LOGS",
                           Path(__file__).parents[2] / "shared" / "data" / "ardusub"))
TLOG_411 = "ardusub-4.1.1-small.tlog"
TLOG_2023 = "ardusub-4.1.0-2023-04-18.tlog"
BIN = "ardusub-4.1.0-small.BIN"
EXPECTED = {  # the logs' README and their own STATUSTEXT / parameters
    TLOG_411: ("ArduSub V4.1.1 BETA5", "VECTORED_6DOF", 8),
    TLOG_2023: ("ArduSub V4.1.0", "VECTORED_6DOF", 8),
    BIN: ("ArduSub V4.1.0", "VECTORED", 6),
}

GROUND_PA = {TLOG_411: 101480.0, TLOG_2023: 103210.0, BIN: 97760.0}  # BARO2_GND_PRESS


def _path(name: str) -> Path:
    path = LOGS / name
    if not path.is_file():
        pytest.skip(f"{path}: the real ArduSub logs are not here (shared/data/ardusub beside "
                    "the repository, or set WIEVLE_ARDUSUB_LOGS to their folder)")
    return path


def _cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def _messages(conn: object) -> Iterator[object]:
    while (msg := conn.recv_msg()) is not None:
        yield msg


@cache
def _oracle_tlog(path: Path) -> dict:
    """pymavlink's own reading: bad frames, frames per source, the vehicle's first and last
    time_boot_ms and its message counts."""
    # mavutil's default dialect is MAVLink 1's "all"; ArduSub's ground stations read
    # MAVLink 2 ardupilotmega (MAVProxy: MAVLINK20=1), as the reader under test does.
    saved = os.environ.get("MAVLINK20"), mavutil.current_dialect
    os.environ["MAVLINK20"] = "1"
    mavutil.set_dialect("ardupilotmega")
    try:
        messages = list(_messages(mavutil.mavlink_connection(str(path), robust_parsing=True)))
    finally:
        if saved[0] is None:
            os.environ.pop("MAVLINK20")
        else:
            os.environ["MAVLINK20"] = saved[0]
        mavutil.set_dialect(saved[1])
    bad, unknown, sources, counts = 0, 0, Counter(), Counter()
    heartbeats, boot = {}, []
    for msg in messages:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            bad += 1
            continue
        if kind.startswith("UNKNOWN_"):
            unknown += 1
            continue
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        sources[src] += 1
        counts[src, kind] += 1
        if kind == "HEARTBEAT":
            heartbeats[src] = (msg.type, msg.autopilot)
        if src == (1, 1) and hasattr(msg, "time_boot_ms"):
            boot.append(msg.time_boot_ms * 1e-3)
    vehicle = [s for s, (kind, ap) in heartbeats.items()
               if kind == mav.MAV_TYPE_SUBMARINE and ap != mav.MAV_AUTOPILOT_INVALID]
    return {"bad": bad, "unknown": unknown, "sources": sources, "vehicle": vehicle,
            "duration_s": max(boot) - min(boot),
            "counts": {k: n for (s, k), n in counts.items() if s == (1, 1)}}


@cache
def _info(path: Path, folder: Path) -> dict:
    code = main(["log", "info", str(path), "--json", str(folder / f"{path.name}.json")])
    assert code == 0
    return json.loads((folder / f"{path.name}.json").read_text())


@pytest.fixture(scope="module")
def json_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("log-info")


@pytest.mark.parametrize("name", [TLOG_411, TLOG_2023, BIN])
def test_info_firmware_frame_motors(name: str, json_dir: Path) -> None:
    info = _info(_path(name), json_dir)
    firmware, frame, motors = EXPECTED[name]
    assert info["firmware"] == firmware and info["vehicle_type"] == "SUBMARINE"
    assert (info["frame"], info["motors"]) == (frame, motors)
    assert info["motor_channels"] == list(range(1, motors + 1))   # SERVO1..n_FUNCTION 33..
    # the depth sensor is BARO_PRIMARY = 1, the external Bar30, with its logged pressure
    assert info["ground_pressure_pa"] == GROUND_PA[name]
    assert not info["ground_pressure_assumed"]
    assert info["depth_sensor"] == ("BARO[1]" if name == BIN else "SCALED_PRESSURE2")


@pytest.mark.parametrize("name", [TLOG_411, TLOG_2023])
def test_info_tlog_against_pymavlink(name: str, json_dir: Path) -> None:
    """Skipped frames, sources, duration and message counts as pymavlink's own robust
    parse counts them."""
    path = _path(name)
    info, ref = _info(path, json_dir), _oracle_tlog(path)
    assert ref["vehicle"] == [(1, 1)] and info["vehicle"] == {"system": 1, "component": 1}
    skipped = info["skipped_frames"]
    assert skipped.get("bad_crc", 0) + skipped.get("bad_frame", 0) == ref["bad"]
    assert skipped.get("unknown_message", 0) == ref["unknown"]
    assert skipped["other_source"] == sum(n for s, n in ref["sources"].items() if s != (1, 1))
    assert {(s["system"], s["component"]): s["frames"] for s in info["sources"]} == \
        dict(ref["sources"])
    # every bad frame is a foreign component's (the README: camera, BlueOS, ground station)
    assert all((s["system"], s["component"]) != (1, 1)
               for s in info["skipped_by_source"] if s["reason"] == "bad_crc")
    assert abs(info["duration_s"] - ref["duration_s"]) < 1.0
    for kind in ("ATTITUDE", "SERVO_OUTPUT_RAW", "SCALED_PRESSURE2", "VFR_HUD", "PARAM_VALUE"):
        assert info["messages"][kind]["count"] == ref["counts"][kind]


def test_info_dataflash_against_dfreader(json_dir: Path) -> None:
    path = _path(BIN)
    info = _info(path, json_dir)
    reader = DFReader.DFReader_binary(str(path), zero_time_base=False)
    times, counts = [], Counter()
    while (msg := reader.recv_msg()) is not None:
        counts[msg.get_type()] += 1
        if "TimeUS" in msg.get_fieldnames():
            times.append(msg.TimeUS * 1e-6)
    assert abs(info["duration_s"] - (max(times) - min(times))) < 1.0
    assert info["messages"]["ATT"]["count"] == counts["ATT"]
    assert info["messages"]["RCOU"]["count"] == counts["RCOU"]


@cache
def _log(name: str):
    return read_log(_path(name))


def test_depth_2023_at_the_surface() -> None:
    """The 2023 vehicle never leaves the surface (VFR_HUD alt 0 throughout): depth from the
    pressure with the logged BARO2_GND_PRESS (103210 Pa) stays within 5 cm of it, where
    the assumed 101325 Pa gives 0.19 m."""
    log = _log(TLOG_2023)
    z = log.channels.depth["z"]
    assert len(z) == _oracle_tlog(_path(TLOG_2023))["counts"]["SCALED_PRESSURE2"]
    assert np.max(np.abs(z)) < 0.05


def test_depth_411_agrees_with_ardusub() -> None:
    """The 4.1.1 log's depth against ArduSub's own estimate (LOCAL_POSITION_NED z, the EKF
    at 3 Hz): median difference within 0.1 m, on the autopilot clock."""
    log = _log(TLOG_411)
    depth = log.channels.depth
    ekf = log.messages["LOCAL_POSITION_NED"]
    inside = (depth.t >= ekf.t[0]) & (depth.t <= ekf.t[-1])
    est = np.interp(depth.t[inside], ekf.t, ekf["z"])
    assert inside.sum() > 500
    assert np.median(np.abs(depth["z"][inside] - est)) < 0.1


def test_depth_is_ardusubs_own() -> None:
    """The DataFlash log records ArduSub's own depth of the depth sensor (BARO[1].Alt, the
    negative depth AP_Baro computes from the ground pressure it holds): the depth from
    the logged pressure and BARO2_GND_PRESS agrees within 5 mm (the ground pressure in use
    may differ from the saved parameter by a few tens of Pa while disarmed)."""
    log = _log(BIN)
    baro = log.messages["BARO[1]"]
    assert np.array_equal(log.channels.depth.t, baro.t)
    assert np.max(np.abs(log.channels.depth["z"] + baro["Alt"])) < 0.005


def _one_error_line(code: int, err: str, path: Path) -> None:
    lines = err.strip().splitlines()
    errors = [ln for ln in lines if not ln.startswith("wievle: warning:")]
    assert code == 2 and len(errors) == 1, err
    assert errors[0].startswith(f"wievle: error: {path}: ")
    assert "Traceback" not in err


def test_bad_files_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    empty = tmp_path / "empty.tlog"
    empty.write_bytes(b"")
    text = tmp_path / "notes.tlog"
    text.write_text("this is not a log\n" * 200)
    for path, problem in ((tmp_path / "missing.tlog", "file not found"),
                          (empty, "empty file"), (text, "not a MAVLink telemetry log")):
        for command in (["info"], ["plot", "--out", str(tmp_path / "plots")]):
            code, _, err = _cli(capsys, "log", command[0], str(path), *command[1:])
            _one_error_line(code, err, path)
            assert problem in err


def test_truncated_and_corrupted_tlog(tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    """A log cut mid-frame reads up to the cut (one truncated record counted); random bytes
    inserted cost at most the records they land in and the one after."""
    data = _path(TLOG_411).read_bytes()
    ref = _oracle_tlog(_path(TLOG_411))["counts"]
    cut = tmp_path / "cut.tlog"
    cut.write_bytes(data[:len(data) // 2 + 7])
    code, _, err = _cli(capsys, "log", "info", str(cut), "--json", str(tmp_path / "cut.json"))
    assert code == 0, err
    info = json.loads((tmp_path / "cut.json").read_text())
    assert info["skipped_frames"]["truncated"] == 1
    assert 0 < info["messages"]["ATTITUDE"]["count"] < ref["ATTITUDE"]

    rng = np.random.default_rng(23)
    spots = np.sort(rng.choice(len(data), size=20, replace=False))
    corrupt = bytearray(data)
    for at in spots[::-1]:
        corrupt[at:at] = rng.integers(0, 256, size=int(rng.integers(1, 40))).astype(
            np.uint8).tobytes()
    bad = tmp_path / "corrupt.tlog"
    bad.write_bytes(bytes(corrupt))
    code, _, err = _cli(capsys, "log", "info", str(bad), "--json", str(tmp_path / "bad.json"))
    assert code == 0, err
    info = json.loads((tmp_path / "bad.json").read_text())
    kept = sum(m["count"] for m in info["messages"].values())
    assert kept >= sum(ref.values()) - 2 * len(spots)
    assert info["firmware"].startswith("ArduSub V4.1.1") and info["motors"] == 8


def test_truncated_and_corrupted_dataflash(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    """A DataFlash log cut mid-record, or with random bytes inserted (no checksum guards
    its records), still reads with the autopilot's span of time; one whose format record
    is broken (ATT's format string) is one error line."""
    data = _path(BIN).read_bytes()
    rng = np.random.default_rng(5)
    corrupt = bytearray(data)
    for at in np.sort(rng.choice(len(data), size=20, replace=False))[::-1]:
        corrupt[at:at] = rng.integers(0, 256, size=16).astype(np.uint8).tobytes()
    for name, content in (("cut.BIN", data[:len(data) // 2 + 5]),
                          ("corrupt.BIN", bytes(corrupt))):
        path = tmp_path / name
        path.write_bytes(content)
        code, _, err = _cli(capsys, "log", "info", str(path), "--json", f"{path}.json")
        assert code == 0, err
        info = json.loads(Path(f"{path}.json").read_text())
        assert info["firmware"] == "ArduSub V4.1.0" and info["motors"] == 6
        full = _log(BIN)
        assert info["start_s"] == pytest.approx(full.start_s, abs=1e-3)
        assert info["end_s"] <= full.end_s + 1e-3
    at = data.find(b"ATT\x00") + 4               # the FMT record's format string
    broken = tmp_path / "fmt.BIN"
    broken.write_bytes(data[:at] + b"1" + data[at + 1:])
    code, _, err = _cli(capsys, "log", "info", str(broken))
    _one_error_line(code, err, broken)
    assert "Unsupported format char" in err


def _write_tlog(path: Path, records: list[tuple[float, tuple[int, int], object]]) -> Path:
    """A tlog of (arrival [s], (system, component), message) records, packed by
    pymavlink's encoder."""
    out = bytearray()
    for arrival, (system, component), msg in records:
        link = mav.MAVLink(None, srcSystem=system, srcComponent=component)
        out += struct.pack(">Q", int(round((1.7e9 + arrival) * 1e6))) + msg.pack(link)
    path.write_bytes(bytes(out))
    return path


def _heartbeat(kind: int) -> object:
    return mav.MAVLink_heartbeat_message(kind, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0,
                                         mav.MAV_STATE_ACTIVE, 3)


@pytest.mark.filterwarnings("ignore:.*not in the log")
@pytest.mark.filterwarnings("ignore:.*no output channel is a motor")
def test_no_submarine_is_refused_naming_what_was_found(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    records = [(0.1 * k, (1, 1), _heartbeat(mav.MAV_TYPE_QUADROTOR)) for k in range(3)]
    records += [(0.05 + 0.1 * k, (1, 1), mav.MAVLink_attitude_message(100 * k, 0, 0, 0, 0, 0,
                                                                      0)) for k in range(3)]
    path = _write_tlog(tmp_path / "quad.tlog", records)
    code, _, err = _cli(capsys, "log", "info", str(path))
    _one_error_line(code, err, path)
    assert "no submarine autopilot" in err and "(1, 1) QUADROTOR/ARDUPILOTMEGA" in err

    two = _write_tlog(tmp_path / "two.tlog", [
        (0.0, (1, 1), _heartbeat(mav.MAV_TYPE_SUBMARINE)),
        (0.0, (2, 1), _heartbeat(mav.MAV_TYPE_SUBMARINE)),
        (0.1, (2, 1), mav.MAVLink_attitude_message(5000, 0, 0, 0, 0, 0, 0))])
    code, _, err = _cli(capsys, "log", "info", str(two))
    _one_error_line(code, err, two)
    assert "2 submarine autopilots" in err and "--sysid" in err
    assert read_log(two, sysid=2).vehicle == (2, 1)


def test_autopilot_clock(tmp_path: Path) -> None:
    """SERVO_OUTPUT_RAW's uint32 time_usec across its 2^32 us wrap, and VFR_HUD (no
    autopilot time) placed through the arrival clock, both land on the boot clock. The
    ground station's clock here runs 1000 s off the autopilot's and drifts by 100 ppm
    (20 ms over the 200 s) and is set back by 30 s halfway; the link's latency is 1 ms
    plus an exponential tail (mean 10 ms), as a serial or UDP link's is; five ATTITUDE
    frames' arrival stamps are corrupt (their checksums do not cover them)."""
    rng = np.random.default_rng(1)
    boot = 4200.0 + 0.1 * np.arange(2000)              # crosses 2^32 us = 4294.967 s
    latency = 0.001 + rng.exponential(0.01, size=boot.size)
    arrival = 1000.0 + boot * (1.0 + 1e-4) + latency - 30.0 * (np.arange(boot.size) >= 1043)
    stamp_error = np.zeros(boot.size)
    stamp_error[rng.choice(boot.size, size=5, replace=False)] = [3e5, -3e5, 3e5, -3e5, -3e5]
    records = [(arrival[0], (1, 1), _heartbeat(mav.MAV_TYPE_SUBMARINE))]
    for b, a, e in zip(boot, arrival, stamp_error, strict=True):
        records += [
            (a + e, (1, 1), mav.MAVLink_attitude_message(int(round(b * 1e3)), 0, 0, 0, 0, 0,
                                                         0)),
            (a, (1, 1), mav.MAVLink_servo_output_raw_message(
                int(round(b * 1e6)) & 0xFFFFFFFF, 0, *([1500] * 16))),
            (a, (1, 1), mav.MAVLink_vfr_hud_message(0, 0, 0, 0, -b, 0))]
    with pytest.warns(UserWarning, match=r"tared at 101325 Pa \(ASSUMED\)"):
        log = read_log(_write_tlog(tmp_path / "clock.tlog", records))
    servo = log.messages["SERVO_OUTPUT_RAW"]
    assert np.max(np.abs(servo.t - boot)) < 1e-6
    hud = log.messages["VFR_HUD"]
    order = np.argsort(-hud["alt"])                    # alt = -boot: the instant written
    error = hud.t[order] - boot
    # never placed before it was sampled (up to the drift within one 10 s window, 1 ms),
    # and late by no more than its own latency
    assert np.all(error > -0.001) and np.all(error < latency + 0.001)
    assert log.duration_s == pytest.approx(boot[-1] - boot[0], abs=0.01)


def test_plot_writes_the_sim_columns(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                     ) -> None:
    """``wievle log plot`` on the DataFlash log: the PNGs, and timeseries.csv with the
    columns ``wievle sim`` writes for the same quantities (t_s, the 6-DOF state, pwm_k,
    T_act_k) on the attitude grid; depth is the pressure's, yaw wrapped to (-pi, pi],
    thrust zero at neutral and of the PWM's sign."""
    path = _path(BIN)
    code, _, err = _cli(capsys, "log", "plot", str(path), "--out", str(tmp_path))
    assert code == 0, err
    for name in ("depth", "attitude", "rates", "velocity", "pwm", "thrust"):
        assert (tmp_path / f"{name}.png").stat().st_size > 0
    with open(tmp_path / "timeseries.csv") as f:
        header = f.readline().strip().split(",")
    assert header == ["t_s", *STATE_NAMES_6DOF, *(f"pwm_{k}" for k in range(1, 7)),
                      *(f"T_act_{k}" for k in range(1, 7))]
    data = np.loadtxt(tmp_path / "timeseries.csv", delimiter=",", skiprows=1)
    cols = dict(zip(header, data.T, strict=True))
    reader = DFReader.DFReader_binary(str(path), zero_time_base=False)
    att_yaw, att_t, rcou = [], [], []
    while (msg := reader.recv_match(type=["ATT", "RCOU"])) is not None:
        if msg.get_type() == "ATT":
            att_yaw.append(msg.Yaw)
            att_t.append(msg.TimeUS)
        else:
            rcou.append((msg.TimeUS, msg.C1))
    # motor 1's PWM held from each RCOU record to the next (channel 1 = motor 1)
    latest = [max((r for r in rcou if r[0] <= t), default=(0, np.nan))[1] for t in att_t]
    assert np.array_equal(cols["pwm_1"], np.array(latest, dtype=float), equal_nan=True)
    assert len(data) == len(att_yaw)
    assert np.allclose(np.exp(1j * cols["psi"]), np.exp(1j * np.radians(att_yaw)), atol=1e-6)
    assert np.all(np.abs(cols["psi"]) <= np.pi)
    z = _log(BIN).channels.depth["z"]
    assert np.nanmax(np.abs(cols["z"])) <= np.max(np.abs(z)) + 1e-9
    for k in range(1, 7):
        pwm, thrust = cols[f"pwm_{k}"], cols[f"T_act_{k}"]
        assert np.all(thrust[pwm == 1500] == 0.0)
        assert not np.any(np.sign(thrust) * np.sign(pwm - 1500) < 0)


@pytest.mark.parametrize("name", [TLOG_411, TLOG_2023, BIN])
def test_real_logs_have_no_usable_stretch(name: str, json_dir: Path) -> None:
    """None of the three vehicles dives (the README: depth at most 3.3 cm): info says so,
    with the surface as the reason for nearly all of the log."""
    info = _info(_path(name), json_dir)
    assert info["segments"] == []
    surface = sum(s["t1"] - s["t0"] for s in info["stretches"] if s["reason"] ==
                  "at the surface")
    assert surface > 0.95 * (info["stretches"][-1]["t1"] - info["stretches"][0]["t0"])


@pytest.mark.parametrize("name", [TLOG_411, TLOG_2023, BIN])
def test_identify_on_real_logs_is_one_error_line(name: str, json_dir: Path, tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    """`wievle identify` on each real log, through the same reader: without --motors, one
    line naming the log's motor count (8, 8, 6) and the preset's 4 thrusters; with
    --motors 1 2 3 4, one line saying no segment is usable and listing the stretches
    `wievle log info` finds, each with its reason ("at the surface" among them)."""
    path = _path(name)
    argv = ["identify", str(path), "--preset", "physical", "--fit", "drag.force_coefficient",
            "--out", str(tmp_path / "id")]
    code, _, err = _cli(capsys, *argv)
    assert code == 2 and err.count("\n") == 1 and err.startswith("wievle: error:"), err
    assert f"the log has {EXPECTED[name][2]} motors" in err and "4 thrusters" in err, err
    code, _, err = _cli(capsys, *argv, "--motors", "1", "2", "3", "4")
    assert code == 2 and err.count("\n") == 1 and err.startswith("wievle: error:"), err
    assert "no usable segment" in err and "at the surface" in err, err
    for s in _info(path, json_dir)["stretches"]:
        assert f"{s['t0']:.1f}..{s['t1']:.1f} s {s['reason']}" in err, (s, err)
    assert not (tmp_path / "id").exists()


def test_stretches_of_a_synthetic_dive(tmp_path: Path) -> None:
    """30 s of a vehicle: at the surface for 10 s, then at 1 m with its thrusters at
    neutral for 10 s, then thrusting: three stretches with their reasons, edges within one
    sample interval of the depth and PWM streams (2 Hz)."""
    params = {"BARO_PRIMARY": 1, "BARO2_GND_PRESS": 100000.0, "BARO_SPEC_GRAV": 1.0,
              "SERVO1_FUNCTION": 33, "MOT_PWM_MIN": 1100, "MOT_PWM_MAX": 1900}
    records = [(0.0, (1, 1), _heartbeat(mav.MAV_TYPE_SUBMARINE))]
    records += [(0.0, (1, 1), mav.MAVLink_param_value_message(k.encode(), v, 9, 6, i))
                for i, (k, v) in enumerate(params.items())]
    for k in range(301):
        t = 0.1 * k
        records.append((t, (1, 1), mav.MAVLink_attitude_message(100 * k, 0, 0, 0, 0, 0, 0)))
        if k % 5 == 0:
            depth = 0.0 if t < 10.0 else 1.0
            records.append((t, (1, 1), mav.MAVLink_scaled_pressure2_message(
                100 * k, (100000.0 + 1000.0 * 9.80665 * depth) / 100.0, 0.0, 2000)))
            records.append((t, (1, 1), mav.MAVLink_servo_output_raw_message(
                100_000 * k, 0, 1500 if t < 20.0 else 1600, *([1500] * 15))))
    log = read_log(_write_tlog(tmp_path / "dive.tlog", records))
    assert not log.warnings
    parts = stretches(log)
    assert [p.reason for p in parts] == ["at the surface", "PWM at neutral", ""]
    assert parts[0].t1 == pytest.approx(10.0, abs=0.5)
    assert parts[1].t1 == pytest.approx(20.0, abs=0.5)
    assert parts[2].t1 == pytest.approx(30.0, abs=1e-9)


@pytest.mark.parametrize("name", [TLOG_411, TLOG_2023])
def test_every_message_on_the_autopilot_clock(name: str) -> None:
    """Every message type, with or without its own autopilot time (VFR_HUD, HEARTBEAT, the
    2023 log's GPS_RAW_INT with time_usec 0), lies within the span of the vehicle's
    time_boot_ms as pymavlink reads it (+- 1 s: telemetry latency)."""
    ref = _oracle_tlog(_path(name))
    log = _log(name)
    t0, t1 = log.messages["ATTITUDE"].t[0], log.messages["ATTITUDE"].t[-1]
    assert t1 - t0 == pytest.approx(ref["duration_s"], abs=0.5)
    for kind, series in log.messages.items():
        assert series.t[0] > t0 - 1.0 and series.t[-1] < t1 + 1.0, kind


def _frame_v2(msgid: int, payload: bytes, system: int, component: int) -> bytes:
    """A MAVLink 2 frame by hand (for ids the dialect lacks), checksum 0."""
    return bytes([0xFD, len(payload), 0, 0, 0, system, component]) + \
        msgid.to_bytes(3, "little") + payload + b"\x00\x00"


def test_skips_counted_like_pymavlink(tmp_path: Path, json_dir: Path) -> None:
    """A frame of an unknown message id, one with a broken checksum and one from the ground
    station, among the vehicle's: each skipped under its reason and source, as pymavlink's
    robust parse sees them (UNKNOWN_n, BAD_DATA, another source)."""
    path = _write_tlog(tmp_path / "skips.tlog", [
        (0.0, (1, 1), _heartbeat(mav.MAV_TYPE_SUBMARINE)),
        (0.1, (1, 1), mav.MAVLink_attitude_message(100, 0, 0, 0, 0, 0, 0)),
        (0.2, (255, 190), mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS,
                                                         mav.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)),
        (0.3, (1, 1), mav.MAVLink_attitude_message(300, 0, 0, 0, 0, 0, 0))])
    data = bytearray(path.read_bytes())
    stamp = struct.pack(">Q", int(1.7e15))
    broken = bytearray(_write_tlog(tmp_path / "one.tlog", [
        (0.0, (1, 194), mav.MAVLink_distance_sensor_message(0, 20, 5000, 100, 0, 0, 0, 0))
    ]).read_bytes())
    broken[-1] ^= 0xFF                                      # its checksum
    data += stamp + _frame_v2(60000, b"\x01\x02\x03", 1, 1) + bytes(broken)
    path.write_bytes(bytes(data))
    ref = _oracle_tlog(path)
    with pytest.warns(UserWarning):
        log = read_log(path)
    skipped = {(k.reason, k.system, k.component, k.message): n for k, n in log.skipped.items()}
    assert skipped == {("unknown_message", 1, 1, "msgid 60000"): 1,
                       ("bad_crc", 1, 194, "DISTANCE_SENSOR"): 1,
                       ("other_source", 255, 190, "HEARTBEAT"): 1}
    assert (ref["unknown"], ref["bad"]) == (1, 1)
    assert dict(log.sources) == dict(ref["sources"])


@pytest.mark.filterwarnings("ignore:.*not in the log")
@pytest.mark.filterwarnings("ignore:.*no output channel is a motor")
def test_reboot_is_one_error_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The autopilot's clock running back (a reboot in the middle of the log) is refused
    with the instants, not mixed into one time axis."""
    records = [(0.0, (1, 1), _heartbeat(mav.MAV_TYPE_SUBMARINE))]
    records += [(0.1 * k, (1, 1), mav.MAVLink_attitude_message(
        (60_000 + 100 * k) if k < 50 else 100 * (k - 50), 0, 0, 0, 0, 0, 0)) for k in range(100)]
    path = _write_tlog(tmp_path / "reboot.tlog", records)
    code, _, err = _cli(capsys, "log", "info", str(path))
    _one_error_line(code, err, path)
    assert "runs back from 64.9 s to 0.0 s" in err


_EDITS = st.lists(st.tuples(st.sampled_from(["insert", "delete", "flip"]),
                            st.floats(0.0, 1.0), st.binary(min_size=1, max_size=64)),
                  min_size=1, max_size=12)


def _damage(data: bytes, edits: list[tuple[str, float, bytes]]) -> bytes:
    out = bytearray(data)
    for kind, where, junk in edits:
        at = int(where * (len(out) - 1))
        if kind == "insert":
            out[at:at] = junk
        elif kind == "delete":
            del out[at:at + len(junk)]
        else:
            out[at:at + len(junk)] = bytes(b ^ 0xA5 for b in out[at:at + len(junk)])
    return bytes(out)


@pytest.mark.parametrize("name, cut", [(TLOG_411, 150_000), (BIN, None)])
def test_damaged_logs_read_or_refused(name: str, cut: int | None, tmp_path: Path) -> None:
    """Bytes inserted, deleted or flipped anywhere (hypothesis): the log reads (with what
    was lost counted) or is refused with a LogError, never another exception."""
    data = _path(name).read_bytes()[:cut]
    path = tmp_path / name

    @settings(max_examples=12, deadline=None, derandomize=True)
    @given(edits=_EDITS)
    def check(edits: list[tuple[str, float, bytes]]) -> None:
        path.write_bytes(_damage(data, edits))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                log = read_log(path)
            except LogError as exc:
                assert str(exc).startswith(f"{path}: ") and "\n" not in str(exc)
                return
        summary(log)                      # the info summary is computable too

    check()
