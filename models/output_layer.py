"""Thruster output layer: thrust command [N] -> ESC PWM [us] -> thrust the thruster gives.

The chain a controller's command goes through before it reaches the plant::

    T_cmd --clip [T_REV, T_FWD]--> ESC map (autopilot's inverse curve) --> PWM [us]
          --> thruster curve (T200 table or linear) --> x health --> first-order lag (plant)

The lag is integrated together with the rigid body inside the plant step (see
:mod:`wievle_ocp.simulate`), so this module is purely static and vectorised.
"""

from __future__ import annotations

import csv
from bisect import bisect_right
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wievle_ocp.models.params import VehicleParams

DATA_DIR = Path(__file__).resolve().parent / "data"
KGF_TO_N = 9.80665


@dataclass(frozen=True)
class ThrustCurve:
    """Monotone thrust-vs-PWM curve of one thruster and ESC.

    Attributes
    ----------
    pwm_us : (n,) array
        Strictly increasing pulse widths [us].
    thrust_n : (n,) array
        Non-decreasing thrust at those pulse widths [N]; zero over the deadband.
    neutral_us : float
        Pulse width commanded for zero thrust [us].
    """

    pwm_us: np.ndarray
    thrust_n: np.ndarray
    neutral_us: float

    @property
    def t_max(self) -> float:
        """Largest forward thrust [N]."""
        return float(self.thrust_n[-1])

    @property
    def t_min(self) -> float:
        """Largest reverse thrust (negative) [N]."""
        return float(self.thrust_n[0])

    def thrust(self, pwm_us: np.ndarray) -> np.ndarray:
        """Thrust [N] produced at the given pulse widths (clipped to the curve's range)."""
        return np.interp(pwm_us, self.pwm_us, self.thrust_n)

    def thrust_at(self, pwm_us: float) -> float:
        """:meth:`thrust` of one pulse width [us] -> [N], on Python floats (same result)."""
        return interp_scalar(pwm_us, self._pwm_list, self._thrust_list)

    def __post_init__(self) -> None:
        # Inverse tables of the forward and reverse branches, built once. Each branch starts
        # at the deadband edge (its last zero-thrust point), not at the neutral pulse, so
        # any non-zero thrust maps outside the deadband.
        fwd = self.thrust_n > 0.0
        rev = self.thrust_n < 0.0
        i_fwd = int(np.argmax(fwd)) - 1
        i_rev = len(rev) - int(np.argmax(rev[::-1]))
        object.__setattr__(self, "_fwd_thrust", np.r_[0.0, self.thrust_n[fwd]])
        object.__setattr__(self, "_fwd_pwm", np.r_[self.pwm_us[i_fwd], self.pwm_us[fwd]])
        object.__setattr__(self, "_rev_thrust", np.r_[0.0, -self.thrust_n[rev][::-1]])
        object.__setattr__(self, "_rev_pwm", np.r_[self.pwm_us[i_rev], self.pwm_us[rev][::-1]])
        # The same tables as Python lists, for the scalar methods.
        for name in ("_fwd_thrust", "_fwd_pwm", "_rev_thrust", "_rev_pwm"):
            object.__setattr__(self, name + "_list", getattr(self, name).tolist())
        object.__setattr__(self, "_pwm_list", np.asarray(self.pwm_us, dtype=float).tolist())
        object.__setattr__(self, "_thrust_list", np.asarray(self.thrust_n, dtype=float).tolist())

    def pwm(self, thrust_n: np.ndarray) -> np.ndarray:
        """Pulse width [us] that produces the given thrust: the inverse of :meth:`thrust`.

        Zero thrust maps to ``neutral_us``; thrust beyond the curve saturates at its ends.
        Positive and negative branches are inverted separately so that the deadband (a
        flat piece of the curve) has a well-defined inverse.
        """
        thrust_n = np.asarray(thrust_n, dtype=float)
        pwm_fwd = np.interp(thrust_n, self._fwd_thrust, self._fwd_pwm)
        pwm_rev = np.interp(-thrust_n, self._rev_thrust, self._rev_pwm)
        out = np.where(thrust_n > 0.0, pwm_fwd, pwm_rev)
        out[thrust_n == 0.0] = self.neutral_us
        return out

    def pwm_at(self, thrust_n: float) -> float:
        """:meth:`pwm` of one thrust [N] -> [us], on Python floats (same result)."""
        if thrust_n > 0.0:
            return interp_scalar(thrust_n, self._fwd_thrust_list, self._fwd_pwm_list)
        if thrust_n == 0.0:
            return self.neutral_us
        return interp_scalar(-thrust_n, self._rev_thrust_list, self._rev_pwm_list)

    @classmethod
    def linear(cls, t_fwd_n: float, t_rev_n: float, neutral_us: float = 1500.0,
               min_us: float = 1100.0, max_us: float = 1900.0) -> ThrustCurve:
        """ArduSub-style map: thrust linear in PWM on each side of neutral, no deadband."""
        return cls(pwm_us=np.array([min_us, neutral_us, max_us]),
                   thrust_n=np.array([t_rev_n, 0.0, t_fwd_n]), neutral_us=neutral_us)

    @classmethod
    def t200(cls, voltage: str = "16v", neutral_us: float = 1500.0) -> ThrustCurve:
        """Blue Robotics T200 bollard curve (``"12v"`` or ``"16v"``) from ``models/data``.

        The published tables omit the deadband; zero-thrust points one table step (4 us)
        inside its last non-zero points are put back. The tables wobble by up to 0.03 kgf near full
        thrust; the curve is made monotone by a running maximum outward from neutral, so
        that it can be inverted.
        """
        path = DATA_DIR / f"t200_{voltage}.csv"
        if not path.is_file():
            raise ValueError(f"voltage: no T200 table for {voltage!r} (have 12v, 16v)")
        rows = [r for r in csv.reader(path.read_text().splitlines()) if r and r[0][0] != "#"]
        table = np.array([[float(a), float(b)] for a, b in rows[1:]])
        pwm, thrust = table[:, 0], table[:, 1] * KGF_TO_N
        rev = pwm < neutral_us
        thrust_rev = -np.maximum.accumulate(-thrust[rev][::-1])[::-1]
        thrust_fwd = np.maximum.accumulate(thrust[~rev])
        step = np.min(np.diff(pwm))
        pwm = np.r_[pwm[rev], pwm[rev][-1] + step, pwm[~rev][0] - step, pwm[~rev]]
        thrust = np.r_[thrust_rev, 0.0, 0.0, thrust_fwd]
        return cls(pwm_us=pwm, thrust_n=thrust, neutral_us=neutral_us)


def interp_scalar(x: float, xp: list[float], fp: list[float]) -> float:
    """``numpy.interp(x, xp, fp)`` for one float, bit for bit, without NumPy's call cost.

    The operations of NumPy's ``arr_interp`` (numpy/_core/src/multiarray/compiled_base.c):
    fp[0] left of xp[0], fp[-1] from xp[-1] on, fp[j] at a knot, else
    slope (x - xp[j]) + fp[j] with slope = (fp[j+1] - fp[j]) / (xp[j+1] - xp[j]) on the
    interval xp[j] <= x < xp[j+1]; NaN stays NaN.

    Parameters
    ----------
    x : float
    xp : list of float
        Strictly increasing knots.
    fp : list of float
        Values at the knots (same length).
    """
    if x != x:
        return x
    j = bisect_right(xp, x) - 1
    if j < 0:
        return fp[0]
    if j >= len(xp) - 1 or xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    return slope * (x - xp[j]) + fp[j]


def thrust_curve(params: VehicleParams) -> ThrustCurve:
    """The thrust curve named by ``params.thrusters.esc``."""
    t = params.thrusters
    if t.esc == "linear":
        return ThrustCurve.linear(t.t_fwd_n, t.t_rev_n, t.pwm_neutral_us, t.pwm_min_us,
                                  t.pwm_max_us)
    return ThrustCurve.t200(t.esc.removeprefix("t200_"), t.pwm_neutral_us)


@dataclass(frozen=True)
class OutputSample:
    """One pass through the output layer (all shape (4,))."""

    thrust_cmd_n: np.ndarray  # after clipping to [T_REV, T_FWD]
    pwm_us: np.ndarray
    thrust_target_n: np.ndarray  # what the thrusters settle to (before the lag)


class OutputLayer:
    """Static part of the thruster output layer, with per-thruster health.

    Parameters
    ----------
    params : VehicleParams
        Gives the thrust limits and the thruster curve.
    esc_map : ThrustCurve, optional
        Curve the autopilot inverts to turn newtons into PWM. Defaults to the thruster's
        own curve (a perfectly calibrated autopilot); pass ``ThrustCurve.linear(...)`` to
        model an autopilot that assumes a linear ESC while the thruster follows the T200
        table.
    """

    def __init__(self, params: VehicleParams, esc_map: ThrustCurve | None = None) -> None:
        t = params.thrusters
        self.curve = thrust_curve(params)
        if t.t_fwd_n > self.curve.t_max + 1e-9 or t.t_rev_n < self.curve.t_min - 1e-9:
            raise ValueError(
                f"thrusters.t_fwd_n/t_rev_n: limits [{t.t_rev_n}, {t.t_fwd_n}] N exceed the "
                f"{t.esc} curve's range [{self.curve.t_min:.3f}, {self.curve.t_max:.3f}] N"
            )
        self.esc_map = esc_map or self.curve
        self.t_min = t.t_rev_n
        self.t_max = t.t_fwd_n
        self.health = np.ones(4)

    def set_health(self, thruster: int, health: float) -> None:
        """Set the health factor (0 failed .. 1 nominal) of thruster index 0..3."""
        if not 0 <= thruster < 4:
            raise ValueError(f"thruster: index must be 0..3, got {thruster}")
        if not 0.0 <= health <= 1.0:
            raise ValueError(f"health: must be within [0, 1], got {health}")
        self.health[thruster] = health

    def apply(self, thrust_cmd_n: np.ndarray) -> OutputSample:
        """Pass a command (4,) [N] through clip -> PWM -> thruster curve -> health.

        Evaluated per thruster on Python floats (:func:`interp_scalar`), several times
        faster than the array methods for four values, with the same results.
        """
        lo, hi = self.t_min, self.t_max
        pwm_at, thrust_at = self.esc_map.pwm_at, self.curve.thrust_at
        cmd, pwm, target = [], [], []
        for c, h in zip(np.asarray(thrust_cmd_n, dtype=float).tolist(), self.health.tolist(),
                        strict=True):
            c = min(max(c, lo), hi)
            p = pwm_at(c)
            cmd.append(c)
            pwm.append(p)
            target.append(thrust_at(p) * h)
        return OutputSample(thrust_cmd_n=np.array(cmd), pwm_us=np.array(pwm),
                            thrust_target_n=np.array(target))
