"""An ArduSub stand-in: the autopilot's side of MAVLink in MANUAL mode, over the WIEVLE plant.

What a companion computer sees of ArduSub, reproduced without sockets (the link and the
real-time loop are :mod:`wievle_ocp.bridge.mavlink_endpoint`): :meth:`AutopilotStandin.handle`
takes one received pymavlink message and returns the replies; :meth:`AutopilotStandin.tick`
advances the plant by one loop period and returns the telemetry due. It is NOT ArduSub: no
EKF, no modes but MANUAL, no arming checks, no RC receiver. The ArduSub facts it follows, and
where they were read (ArduPilot's repository):

- HEARTBEAT: MAV_TYPE_SUBMARINE, MAV_AUTOPILOT_ARDUPILOTMEGA; base_mode = STABILIZE_ENABLED |
  MANUAL_INPUT_ENABLED | CUSTOM_MODE_ENABLED, | SAFETY_ARMED when armed; custom_mode = the
  mode number, MANUAL = 19; system_status ACTIVE armed, STANDBY disarmed, CRITICAL in a
  failsafe (``ArduSub/GCS_MAVLink_Sub.cpp``: base_mode(), custom_mode(),
  vehicle_system_status(); pymavlink's ``mode_mapping_sub``).
- Telemetry streams and their default rates until SET_MESSAGE_INTERVAL asks otherwise: ArduSub's
  ``SRn_*`` defaults RAW_SENS 2 Hz (SCALED_IMU2, SCALED_PRESSURE2), EXT_STAT 2 Hz (SYS_STATUS),
  RC_CHAN 2 Hz (SERVO_OUTPUT_RAW), POSITION 3 Hz (LOCAL_POSITION_NED), EXTRA1 10 Hz
  (ATTITUDE) (``libraries/GCS_MAVLink/GCS_MAVLink_Parameters.cpp``,
  ``AP_MAV_DEFAULT_STREAM_RATE_*`` for ArduSub, and its ``STREAM_*_msgs`` tables); HEARTBEAT
  1 Hz. MAV_CMD_SET_MESSAGE_INTERVAL (511): param1 the message id, param2 the interval [us],
  0 the default, -1 off; answered with COMMAND_ACK, as ArduPilot's GCS_Common does.
- MANUAL_CONTROL (``ArduSub/joystick.cpp``, transform_manual_control_to_rc_override): x, y, r
  in -1000..1000 and z in 0..1000 (500 neutral) become RC overrides: forward RC5 = 1500 +
  0.4 gain x, lateral RC6 = 1500 + 0.4 gain y, yaw RC4 = 1500 + 0.4 gain r, throttle RC3 =
  1500 + 0.8 gain (z - 500), each limited to 1100..1900; ``gain`` is the pilot gain,
  ``JS_GAIN_DEFAULT`` 0.5 (``ArduSub/Parameters.cpp``) and the throttle gain
  ``JS_THR_GAIN`` 1. Only messages whose ``target`` is this system are taken, and, as for
  RC_CHANNELS_OVERRIDE, only from the system ``SYSID_MYGCS`` (255 by default)
  (``GCS_MAVLink_Sub.cpp``).
- RC_CHANNELS_OVERRIDE: channels 1..18; UINT16_MAX leaves a channel as it is (and 0 on
  chan9..18), 0 on chan1..8 and UINT16_MAX - 1 on chan9..18 release it (the message's
  definition); an override is used for ``RC_OVERRIDE_TIME`` (3 s default,
  ``libraries/RC_Channel/RC_Channels_VarInfo.h``) after the last one, then dropped.
- Both messages refresh the pilot-input failsafe: after ``FS_PILOT_TIMEOUT`` (3 s) with
  neither, armed or not and once per loss, ArduSub reports "Lost manual control", sets
  neutral controls (1500 us overrides on RC1..6, set_neutral_controls) and, with
  ``FS_PILOT_INPUT`` = 2 (its default, Disarm), disarms; the failsafe shows as
  MAV_STATE_CRITICAL until input returns (``ArduSub/failsafe.cpp``,
  failsafe_pilot_input_check; ``ArduSub/Parameters.cpp``).
- MAV_CMD_COMPONENT_ARM_DISARM (400): param1 1 arms, 0 disarms; COMMAND_ACK. Disarmed, the
  motor outputs are the neutral pulse (1500 us, ``MOT_SPIN_NEUTRAL`` of
  ``libraries/AP_Motors/AP_Motors6DOF.cpp``: ArduSub's thrusters are bidirectional).
- Outputs: ``SERVOn_FUNCTION`` 33..36 (Motor1..4) take the mixer's output; 51..66 (RCIN1..16)
  pass RC input k straight through (``libraries/SRV_Channel/SRV_Channel.h``), which is how a
  companion drives single thrusters (ArduPilot issue 9796: no per-thruster command). A
  pass-through output does not go through the motors library, so it ignores arming: disarmed,
  it still passes the override (the companion must provide the arming and failsafes).

Simplified, and said so in docs/bridge.md:

- The mixer. ArduSub's AP_Motors6DOF has no WIEVLE frame, so the normalised axes
  ((pwm - 1500) / 400 of RC5 forward, RC6 lateral, RC3 throttle, RC4 yaw, as ArduSub's
  norm_input does) scale the largest wrench the preset's thrusters can give along each axis
  alone (:func:`wievle_ocp.models.allocation.max_wrench`), and the preset's own box-constrained
  allocation (:class:`~wievle_ocp.models.allocation.ConstrainedAllocator`) turns the wrench into
  thrusts, the inverse thruster curve into pulses. Throttle up is a heave force up (body z is
  down); yaw stick right is a positive (clockwise) yaw moment. MANUAL has no depth hold: at
  neutral throttle the vehicle goes where its buoyancy takes it, as in ArduSub's MANUAL.
- A pass-through channel without a live override gives the neutral pulse (no RC receiver).
- The pilot-input failsafe runs at each loop step (ArduSub: 50 Hz).
- Telemetry is the plant's true state (ArduSub's EKF output stands in as ideal): attitude and
  rates, LOCAL_POSITION_NED position and NED velocity, SCALED_IMU2 the accelerometer's
  specific force [mG] (:meth:`~wievle_ocp.bridge.vehicle.SitlVehicle.accel_body`) and the gyro
  [mrad/s], SCALED_PRESSURE2 the Bar30's absolute pressure [hPa] = (``BARO2_GND_PRESS`` +
  rho g z) / 100, with ``BARO_SPEC_GRAV`` = rho g / 9800 so that ArduSub's own conversion
  (:mod:`wievle_ocp.vehicle_logs.params`) gives back the plant's depth.
- PARAM_SET is taken for the parameters listed (:func:`standin_parameters`) and answered with
  PARAM_VALUE; any other name is refused with a STATUSTEXT.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from wievle_ocp.bridge.vehicle import SitlVehicle
from wievle_ocp.models.allocation import ConstrainedAllocator, max_wrench
from wievle_ocp.models.rotations import body_to_ned
from wievle_ocp.models.thrusters import thruster_geometry
from wievle_ocp.provenance import installed_version
from wievle_ocp.vehicle_logs.params import ASSUMED_GROUND_PRESSURE_PA, WATER_PA_PER_M

MODE_MANUAL = 19                # ArduSub's Mode::Number::MANUAL
FRAME_CUSTOM = 7                # FRAME_CONFIG CUSTOM: the WIEVLE is none of ArduSub's frames
NEUTRAL_US = 1500
RC_RANGE_US = 400.0             # ArduSub's RC input 1100..1900: norm_input = (pwm - 1500) / 400
G0 = 9.80665                    # ArduPilot's GRAVITY_MSS, the mG of SCALED_IMU
JS_GAIN = 0.5                   # ArduSub's JS_GAIN_DEFAULT
JS_THR_GAIN = 1.0               # ArduSub's JS_THR_GAIN default
RCIN_FUNCTIONS = range(51, 67)  # SERVOn_FUNCTION RCIN1..RCIN16
MOTOR_FUNCTIONS = range(33, 37)  # Motor1..Motor4 (the WIEVLE has four thrusters)
N_OUTPUTS = 16                  # SERVO_OUTPUT_RAW servo1..16_raw

# The stand-in's telemetry and ArduSub's default rate of each [Hz] (module docstring)
DEFAULT_RATES_HZ = {
    mav.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mav.MAVLINK_MSG_ID_SYS_STATUS: 2.0,
    mav.MAVLINK_MSG_ID_SCALED_IMU2: 2.0,
    mav.MAVLINK_MSG_ID_SCALED_PRESSURE2: 2.0,
    mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 2.0,
    mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 3.0,
    mav.MAVLINK_MSG_ID_ATTITUDE: 10.0,
}


def standin_parameters(vehicle: SitlVehicle) -> dict[str, float]:
    """The parameters the stand-in holds, with their start values (ArduSub's defaults, the
    preset's ESC range, the Bar30 as the depth sensor, the vehicle's motor channels)."""
    params = vehicle.params
    rho_g = params.hydrostatics.rho_kg_m3 * params.hydrostatics.g_m_s2
    values: dict[str, float] = {f"SERVO{n}_FUNCTION": 0.0 for n in range(1, N_OUTPUTS + 1)}
    for k, channel in enumerate(vehicle.channels):
        values[f"SERVO{channel}_FUNCTION"] = 33.0 + k
    values.update({
        "FRAME_CONFIG": FRAME_CUSTOM,
        "MOT_PWM_MIN": params.thrusters.pwm_min_us,
        "MOT_PWM_MAX": params.thrusters.pwm_max_us,
        "FS_PILOT_INPUT": 2.0,       # Disarm
        "FS_PILOT_TIMEOUT": 3.0,     # s
        "RC_OVERRIDE_TIME": 3.0,     # s
        "JS_GAIN_DEFAULT": JS_GAIN,
        "SYSID_MYGCS": 255.0,
        "BARO_PRIMARY": 1.0,         # the Bar30, SCALED_PRESSURE2
        "BARO2_GND_PRESS": ASSUMED_GROUND_PRESSURE_PA,
        "BARO_SPEC_GRAV": rho_g / WATER_PA_PER_M,
    })
    return values


class ManualMixer:
    """Normalised forward, lateral, throttle and yaw inputs (-1..1) to the four pulses
    [us], through the preset's allocation (module docstring: the simplification)."""

    def __init__(self, vehicle: SitlVehicle) -> None:
        t = vehicle.params.thrusters
        self.b4 = thruster_geometry(vehicle.params).B4
        t_min, t_max = np.full(4, t.t_rev_n), np.full(4, t.t_fwd_n)
        self.allocator = ConstrainedAllocator(self.b4, t_min, t_max)
        self.curve = vehicle.curve
        # largest wrench along +-each axis alone, [X, Y, Z, N] (N, N, N, N m)
        eye = np.eye(4)
        self.reach_pos = np.array([max_wrench(self.b4, t_min, t_max, e) for e in eye])
        self.reach_neg = np.array([max_wrench(self.b4, t_min, t_max, -e) for e in eye])
        self._last: tuple[tuple[float, ...], list[int]] = ((), [])

    def pulses(self, forward: float, lateral: float, throttle: float, yaw: float
               ) -> list[int]:
        """Pulse widths [us] of motors 1..4 for the normalised axes (throttle > 0 up)."""
        key = (forward, lateral, throttle, yaw)
        if key == self._last[0]:  # inputs change at the pilot's rate, not the loop's
            return self._last[1]
        axes = np.clip([forward, lateral, -throttle, yaw], -1.0, 1.0)
        tau = np.where(axes >= 0.0, axes * self.reach_pos, axes * self.reach_neg)
        thrust = np.array(self.allocator.allocate(tau).thrust, dtype=float)
        # the solver's rounding (~1e-12 N) is no thrust: keep it off the curve's deadband edge
        thrust[np.abs(thrust) < 1e-6] = 0.0
        pulses = [int(round(p)) for p in self.curve.pwm(thrust)]
        self._last = (key, pulses)
        return pulses


@dataclass
class _Override:
    pwm: int
    t_s: float


@dataclass
class StandinStats:
    """What the stand-in did, for the one-line summary."""

    received: int = 0
    sent: int = 0
    overrides: int = 0
    manual_controls: int = 0
    failsafes: int = 0
    events: list[str] = field(default_factory=list)


class AutopilotStandin:
    """ArduSub's MAVLink side in MANUAL mode over a :class:`SitlVehicle` (module docstring).

    Parameters
    ----------
    vehicle : SitlVehicle
        The plant; its clock is the autopilot's (``time_boot_ms``).
    loop_hz : int
        Plant steps per simulated second (the stand-in's main loop).
    system, component : int
        This autopilot's MAVLink ids (ArduSub's defaults 1, 1).
    """

    def __init__(self, vehicle: SitlVehicle, loop_hz: int = 200, system: int = 1,
                 component: int = 1) -> None:
        self.vehicle = vehicle
        self.loop_hz = loop_hz
        self.system = system
        self.mav = mav.MAVLink(None, srcSystem=system, srcComponent=component)
        self.params = standin_parameters(vehicle)
        self.mixer = ManualMixer(vehicle)
        self.armed = False
        self.pilot_failsafe = False
        self.stats = StandinStats()
        self._overrides: dict[int, _Override] = {}   # RC channel (1-based) -> last override
        self._last_pilot_s = 0.0
        self._intervals_s = {m: 1.0 / hz for m, hz in DEFAULT_RATES_HZ.items()}
        self._next_s = dict.fromkeys(DEFAULT_RATES_HZ, 0.0)
        self._outputs = [NEUTRAL_US] * N_OUTPUTS
        self._banner_sent = False

    # --- the clock ---------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        """Autopilot time [s] (the plant's)."""
        return self.vehicle.time_s

    def _ms(self) -> int:
        return int(round(self.time_s * 1e3)) & 0xFFFFFFFF

    # --- inputs ------------------------------------------------------------------------
    def handle(self, msg: mav.MAVLink_message) -> list[mav.MAVLink_message]:
        """The replies to one received message (none for most)."""
        self.stats.received += 1
        kind = msg.get_type()
        replies: list[mav.MAVLink_message] = []
        if not self._banner_sent:  # ArduPilot sends its banner to a new link
            self._banner_sent = True
            replies.append(self.mav.statustext_encode(
                mav.MAV_SEVERITY_INFO,
                f"wievle-ocp {installed_version()} sim: ArduSub stand-in".encode()[:50]))
        now = self.time_s
        if kind == "COMMAND_LONG" and msg.target_system in (0, self.system):
            replies.append(self.mav.command_ack_encode(msg.command, self._command(msg)))
        elif kind == "PARAM_REQUEST_LIST" and msg.target_system in (0, self.system):
            names = list(self.params)
            replies.extend(self._param_value(n, names) for n in names)
        elif kind == "PARAM_REQUEST_READ" and msg.target_system in (0, self.system):
            names = list(self.params)
            name = _param_id(msg.param_id) if msg.param_index < 0 else (
                names[msg.param_index] if msg.param_index < len(names) else "")
            if name in self.params:
                replies.append(self._param_value(name, names))
        elif kind == "PARAM_SET" and msg.target_system in (0, self.system):
            name = _param_id(msg.param_id)
            if name in self.params and math.isfinite(msg.param_value):
                self.params[name] = float(msg.param_value)
                replies.append(self._param_value(name, list(self.params)))
            else:
                replies.append(self.mav.statustext_encode(
                    mav.MAV_SEVERITY_WARNING, f"stand-in: no parameter {name}".encode()[:50]))
        elif kind in ("RC_CHANNELS_OVERRIDE", "MANUAL_CONTROL") and \
                msg.get_srcSystem() != self.params["SYSID_MYGCS"]:
            pass  # ArduSub takes pilot input only from its GCS
        elif kind == "RC_CHANNELS_OVERRIDE" and msg.target_system in (0, self.system):
            self.stats.overrides += 1
            for ch in range(1, 19):
                pwm = getattr(msg, f"chan{ch}_raw")
                # ArduPilot's handle_rc_channels_override: UINT16_MAX leaves a channel as it
                # is (and 0 on chan9..18); 0 on chan1..8 and UINT16_MAX - 1 on chan9..18
                # release it
                if pwm == 0xFFFF or (ch > 8 and pwm == 0):
                    continue
                if pwm == 0 or (ch > 8 and pwm == 0xFFFE):
                    self._overrides.pop(ch, None)
                else:
                    self._overrides[ch] = _Override(int(pwm), now)
            self._pilot_input(now)
        elif kind == "MANUAL_CONTROL" and msg.target == self.system:
            self.stats.manual_controls += 1
            gain = self.params["JS_GAIN_DEFAULT"]
            rpy, thr = 0.4 * gain, 0.8 * gain * JS_THR_GAIN
            for ch, value in ((5, NEUTRAL_US + rpy * msg.x), (6, NEUTRAL_US + rpy * msg.y),
                              (3, NEUTRAL_US + thr * (msg.z - 500)),
                              (4, NEUTRAL_US + rpy * msg.r)):
                self._overrides[ch] = _Override(int(np.clip(value, 1100, 1900)), now)
            self._pilot_input(now)
        self.stats.sent += len(replies)
        return replies

    def _pilot_input(self, now: float) -> None:
        self._last_pilot_s = now
        self.pilot_failsafe = False

    def _command(self, msg: mav.MAVLink_message) -> int:
        if msg.command == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            arm = msg.param1 > 0.5
            self.armed = arm
            self.stats.events.append(f"{'armed' if arm else 'disarmed'} at {self.time_s:.3f} s")
            return mav.MAV_RESULT_ACCEPTED
        if msg.command == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            msg_id, interval_us = int(msg.param1), msg.param2
            if msg_id not in DEFAULT_RATES_HZ:
                return mav.MAV_RESULT_DENIED
            if interval_us == 0:
                self._intervals_s[msg_id] = 1.0 / DEFAULT_RATES_HZ[msg_id]
            elif interval_us < 0:
                self._intervals_s[msg_id] = math.inf
            else:
                self._intervals_s[msg_id] = interval_us * 1e-6
            self._next_s[msg_id] = self.time_s
            return mav.MAV_RESULT_ACCEPTED
        return mav.MAV_RESULT_UNSUPPORTED

    def _param_value(self, name: str, names: Sequence[str]) -> mav.MAVLink_message:
        return self.mav.param_value_encode(name.encode(), self.params[name],
                                           mav.MAV_PARAM_TYPE_REAL32, len(names),
                                           names.index(name))

    # --- the loop step -----------------------------------------------------------------
    def rc_input(self, channel: int) -> int | None:
        """The live override of RC channel ``channel`` [us], None when there is none
        (never set, timed out after ``RC_OVERRIDE_TIME``, or cleared by the failsafe)."""
        o = self._overrides.get(channel)
        timeout = self.params["RC_OVERRIDE_TIME"]
        if o is None or timeout == 0 or (0 < timeout <= self.time_s - o.t_s):
            return None
        return o.pwm

    def outputs_us(self) -> list[int]:
        """The 16 output pulses [us] now (module docstring: Motor1..4 from the mixer, RCINk
        pass-through, neutral while disarmed; 0 on an output with no function)."""
        def norm(ch: int) -> float:
            pwm = self.rc_input(ch)
            return 0.0 if pwm is None else (pwm - NEUTRAL_US) / RC_RANGE_US

        motors = self.mixer.pulses(norm(5), norm(6), norm(3), norm(4)) if self.armed \
            else [NEUTRAL_US] * 4
        out = []
        for n in range(1, N_OUTPUTS + 1):
            function = int(self.params[f"SERVO{n}_FUNCTION"])
            if function in MOTOR_FUNCTIONS:
                out.append(motors[function - 33])
            elif function in RCIN_FUNCTIONS:
                pwm = self.rc_input(function - 50)  # armed or not, as in ArduSub
                out.append(NEUTRAL_US if pwm is None else pwm)
            else:
                out.append(0)
        return out

    def _check_pilot_input(self) -> None:
        """ArduSub's failsafe_pilot_input_check: armed or not, once per loss of input."""
        if self.params["FS_PILOT_INPUT"] == 0:
            self.pilot_failsafe = False
            return
        if self.pilot_failsafe or \
                self.time_s - self._last_pilot_s < self.params["FS_PILOT_TIMEOUT"]:
            return
        self.pilot_failsafe = True
        self.stats.failsafes += 1
        self.stats.events.append(f"lost manual control at {self.time_s:.3f} s")
        # set_neutral_controls(): fresh 1500 us overrides on RC1..6
        for ch in range(1, 7):
            self._overrides[ch] = _Override(NEUTRAL_US, self.time_s)
        if self.params["FS_PILOT_INPUT"] == 2 and self.armed:
            self.armed = False
            self.stats.events.append(f"disarmed by the failsafe at {self.time_s:.3f} s")

    def tick(self) -> list[mav.MAVLink_message]:
        """One loop period: failsafe check, outputs, one plant step; the telemetry due."""
        self._check_pilot_input()
        self._outputs = self.outputs_us()
        self.vehicle.step(self._outputs, self.loop_hz)
        out = []
        now = self.time_s
        for msg_id, interval in self._intervals_s.items():
            if math.isfinite(interval) and now >= self._next_s[msg_id] - 1e-9:
                out.append(self._telemetry(msg_id))
                # the next one on the grid of the interval, skipping any missed
                self._next_s[msg_id] = max(self._next_s[msg_id] + interval, now + 1e-9)
        self.stats.sent += len(out)
        return out

    def _telemetry(self, msg_id: int) -> mav.MAVLink_message:
        x, ms, m = self.vehicle.x, self._ms(), self.mav
        if msg_id == mav.MAVLINK_MSG_ID_HEARTBEAT:
            base = (mav.MAV_MODE_FLAG_STABILIZE_ENABLED | mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
                    | mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                    | (mav.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0))
            status = mav.MAV_STATE_CRITICAL if self.pilot_failsafe else (
                mav.MAV_STATE_ACTIVE if self.armed else mav.MAV_STATE_STANDBY)
            return m.heartbeat_encode(mav.MAV_TYPE_SUBMARINE, mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                      base, MODE_MANUAL, status)
        if msg_id == mav.MAVLINK_MSG_ID_ATTITUDE:
            return m.attitude_encode(ms, *x[3:6].tolist(), *x[9:12].tolist())
        if msg_id == mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            v_ned = body_to_ned(x[3], x[4], x[5]) @ x[6:9]
            return m.local_position_ned_encode(ms, *x[0:3].tolist(), *v_ned.tolist())
        if msg_id == mav.MAVLINK_MSG_ID_SCALED_PRESSURE2:
            p_pa = self.params["BARO2_GND_PRESS"] + (
                WATER_PA_PER_M * self.params["BARO_SPEC_GRAV"] * x[2])
            return m.scaled_pressure2_encode(ms, p_pa / 100.0, 0.0, 2000)
        if msg_id == mav.MAVLINK_MSG_ID_SCALED_IMU2:
            acc = np.clip(np.round(self.vehicle.accel_body() / G0 * 1e3), -32768, 32767)
            gyro = np.clip(np.round(x[9:12] * 1e3), -32768, 32767)
            return m.scaled_imu2_encode(ms, *acc.astype(int).tolist(),
                                        *gyro.astype(int).tolist(), 0, 0, 0, 2000)
        if msg_id == mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW:
            return m.servo_output_raw_encode(int(round(self.time_s * 1e6)) & 0xFFFFFFFF, 0,
                                             *self._outputs)
        sensors = (mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                   | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                   | mav.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
        return m.sys_status_encode(sensors, sensors, sensors, 0, 0xFFFF, -1, -1, 0, 0, 0, 0,
                                   0, 0)


def _param_id(raw: str | bytes) -> str:
    text = raw.decode("ascii", "replace") if isinstance(raw, bytes) else raw
    return text.rstrip("\x00")
