"""The WIEVLE plant stepped frame by frame from the autopilot's pulse widths.

What a servo frame does to the vehicle: the pulse width on the output channel of motor k
(ArduPilot's ``SERVOn_FUNCTION`` = 33 + k for thruster k = 0..3, Motor1..Motor4) goes
through the preset's thruster curve (T200 table or linear, :mod:`wievle_ocp.models.output_layer`)
to the thrust the thruster is driven towards; the harness's plant
(:class:`wievle_ocp.plant.PlantStepper`: RK4 of the 6-DOF model with the first-order thrust
lag) advances over the frame's period; the accelerometer reads the specific force of the
new state (:func:`wievle_ocp.models.dynamics.specific_force`).

A pulse beyond the curve's ends gives the thrust at its end (the curve saturates, as an ESC
does: 1100 and 1900 us for the T200 tables and the shipped linear curve); 0 us, ArduPilot's
value on a disabled output, is the neutral pulse (an ESC without a signal gives no thrust).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import lru_cache

import casadi as ca
import numpy as np

from wievle_ocp.models.dynamics import specific_force
from wievle_ocp.models.output_layer import thrust_curve
from wievle_ocp.models.params import VehicleParams
from wievle_ocp.models.validation import InputError
from wievle_ocp.plant import PlantStepper

DEFAULT_CHANNELS = (1, 2, 3, 4)  # ArduSub's SERVO1..4_FUNCTION = 33..36, Motor1..Motor4


class BridgeError(InputError):
    """The bridge cannot go on: a channel map that does not fit, a vehicle that diverged."""


def parse_channels(text: str) -> tuple[int, int, int, int]:
    """``--channels 1,2,3,4``: the output channel (1-based) of thruster 1..4.

    Raises
    ------
    BridgeError
        Not four distinct integers within 1..32.
    """
    try:
        channels = tuple(int(c) for c in text.split(","))
    except ValueError:
        raise BridgeError(f"--channels: {text!r} is not four comma-separated integers "
                          "(e.g. 1,2,3,4)") from None
    if len(channels) != 4 or len(set(channels)) != 4 or not all(1 <= c <= 32
                                                                 for c in channels):
        raise BridgeError(f"--channels: {text!r}: need four distinct output channels "
                          "within 1..32, one per thruster")
    first, second, third, fourth = channels
    return first, second, third, fourth


@lru_cache(maxsize=8)
def _accelerometer(params: VehicleParams) -> ca.Function:
    x, thrust, current = ca.SX.sym("x", 12), ca.SX.sym("T", 4), ca.SX.sym("v_c", 3)
    return ca.Function("specific_force", [x, thrust, current],
                       [specific_force(params, x, thrust, current)])


class SitlVehicle:
    """The plant, its clock and its accelerometer, driven by servo frames.

    Parameters
    ----------
    params : VehicleParams
    initial_state : (12,) array
        The state a reset returns to (the scenario's ``[initial]``), SI.
    current : (3,) array
        NED water velocity [m/s].
    max_step_s : float
        Longest RK4 sub-step [s] (the scenario's 1 / ``plant_hz``): a frame of period dt
        is integrated in ceil(dt / max_step_s) sub-steps.
    channels : 4 ints
        Output channel (1-based) of thruster 1..4.

    """

    def __init__(self, params: VehicleParams, initial_state: np.ndarray,
                 current: Sequence[float] = (0.0, 0.0, 0.0), max_step_s: float = 1e-3,
                 channels: Sequence[int] = DEFAULT_CHANNELS) -> None:
        self.params = params
        self.initial_state = np.array(initial_state, dtype=float)
        self.current = np.array(current, dtype=float)
        self.max_step_s = max_step_s
        self.channels = tuple(channels)
        self.curve = thrust_curve(params)
        self._neutral = params.thrusters.pwm_neutral_us
        self._accel = _accelerometer(params)
        self._stepper: PlantStepper | None = None
        self._rate_hz = 0
        self.reset()

    def reset(self) -> None:
        """Back to the initial state at rest, thrusters stopped, clock at 0."""
        self._x = self.initial_state.copy()
        self._thrust = np.zeros(4)
        self._t0, self._steps = 0.0, 0   # time_s = t0 + steps / rate: no summed rounding
        if self._stepper is not None:
            self._stepper.x[:] = self._x
            self._stepper.thrust_act[:] = self._thrust

    @property
    def x(self) -> np.ndarray:
        """6-DOF state (12,), SI (a copy)."""
        return self._x.copy()

    @property
    def thrust_n(self) -> np.ndarray:
        """Thrust the thrusters give now (4,) [N] (a copy)."""
        return self._thrust.copy()

    @property
    def time_s(self) -> float:
        """Physics time [s] since the last reset."""
        return self._t0 + (self._steps / self._rate_hz if self._rate_hz else 0.0)

    def thrust_targets(self, pwm_us: Sequence[int]) -> np.ndarray:
        """Thrust (4,) [N] the thrusters are driven towards by a frame's outputs.

        Raises
        ------
        BridgeError
            A thruster's channel beyond the frame's outputs (channel 17..32 on a 16-channel
            frame: set ``SERVO_32_ENABLE = 1`` or map the motors to 1..16).
        """
        targets = np.empty(4)
        for k, channel in enumerate(self.channels):
            if channel > len(pwm_us):
                raise BridgeError(f"--channels: thruster {k + 1} on output {channel}, but the "
                                  f"frames carry {len(pwm_us)} outputs")
            pwm = pwm_us[channel - 1]
            targets[k] = self.curve.thrust_at(self._neutral if pwm == 0 else float(pwm))
        return targets

    def step(self, pwm_us: Sequence[int], frame_rate_hz: int) -> None:
        """Advance by one frame, 1 / ``frame_rate_hz`` [s], driven by the outputs ``pwm_us``.

        Raises
        ------
        BridgeError
            A channel beyond the frame (:meth:`thrust_targets`) or a non-finite state.
        """
        targets = self.thrust_targets(pwm_us)
        stepper = self._stepper_for(frame_rate_hz)
        stepper.thrust_old[:] = targets
        stepper.thrust_new[:] = targets
        stepper.step()
        if not np.isfinite(stepper.x).all():
            raise BridgeError(f"the vehicle's state became non-finite at t = "
                              f"{self.time_s:.4f} s: {stepper.x}")
        self._x[:] = stepper.x
        self._thrust[:] = stepper.thrust_act
        self._steps += 1

    def accel_body(self) -> np.ndarray:
        """Specific force (3,) [m/s^2] in body axes, of the state and thrust now."""
        return np.asarray(self._accel(self._x, self._thrust, self.current)).ravel()

    def _stepper_for(self, rate_hz: int) -> PlantStepper:
        if self._stepper is None or rate_hz != self._rate_hz:
            # a new frame rate: the clock goes on from here at the new period
            self._t0, self._steps = self.time_s, 0
            self._rate_hz = rate_hz
            dt = 1.0 / rate_hz
            n_sub = max(1, math.ceil(dt / self.max_step_s - 1e-9))
            self._stepper = PlantStepper(self.params, dt, n_sub)
            self._stepper.x[:] = self._x
            self._stepper.thrust_act[:] = self._thrust
            self._stepper.current[:] = self.current
        return self._stepper
