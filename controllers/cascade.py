"""The PID cascades of thesis chapter IV: ``pid-thesis`` (as built) and ``pid`` (improved).

Both have the same two loops (thesis Figures 21-22 and 32-33)::

    pose reference [x, y, z, psi] --(outer pose PIDs)--> velocity command [u, v, w, r]
    velocity command --(inner velocity PIDs, eqs. 32-33)--> tau = [X, Y, Z, N]
    tau --(allocation)--> thruster forces T [N]

A velocity reference (thesis Figures 27-31) drives the inner loop alone.

``pid-thesis`` (:class:`ThesisCascade`) reproduces the thesis, weaknesses included:

- the earth-frame position error is rotated into {B} by the yaw angle only (eqs. 38-39).
  Eq. 38 prints R(psi), the body-to-earth rotation; the error needs the earth-to-body
  rotation R(psi)^T. With R(psi) as printed the position loop has gain R(2 psi) in {E} and
  diverges once the vehicle has turned past 45 deg (``eq38="as_printed"`` shows it);
- the yaw error is raw, ``psi_cmd - psi`` with no wrapping; commands beyond +-180 deg are
  mapped by the switch of eq. 43, so a 170 -> -170 deg step turns 340 deg the long way;
- no feedforward: the heave integrator has to build up the ~116 N of net buoyancy;
- no anti-windup and no limits on the velocity command;
- ``torque2thrust`` (Figure 23): T = A^-1 tau, negative thrusts set to 0, then saturated,
  so reverse thrust is never used and a saturated horizontal demand takes heave force
  away (the vehicle rises).

``pid`` (:class:`PIDCascade`) fixes each of these: the yaw error wrapped with atan2, the
restoring force at the current attitude as feedforward (hover trim), back-calculation
anti-windup fed with the wrench the allocation actually achieved, the constrained
allocation with reverse thrust and heave and yaw priority
(:class:`wievle_ocp.models.allocation.ConstrainedAllocator`), and velocity commands scaled down to
what the thrusters can hold against drag, so that a far target does not saturate them and
depth is kept.

Gains are per vehicle preset in ``controllers/gains/<preset>.toml`` (package data), or in a
user's own file (``[controller] gains = FILE``, ``wievle sim --gains FILE``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from wievle_ocp.controllers.pid import PID, PIDGains
from wievle_ocp.models.allocation import ConstrainedAllocator, torque2thrust_thesis
from wievle_ocp.models.codegen import Evaluator
from wievle_ocp.models.dynamics import damping_force
from wievle_ocp.models.params import VehicleParams
from wievle_ocp.models.rotations import body_to_ned_rows, ned_to_yaw, wrap_angle, yaw_to_ned
from wievle_ocp.models.thrusters import CONTROLLED_ROWS, thruster_geometry
from wievle_ocp.models.validation import Fields, InputError, read_toml

GAINS_DIR = Path(__file__).resolve().parent / "gains"
VELOCITY_AXES = ("u", "v", "w", "r")  # inner loop: body velocities -> X, Y, Z, N
POSE_AXES = ("x", "y", "z", "psi")    # outer loop: pose -> velocity command
EQ38_CHOICES = ("transpose", "as_printed")
TWO_PI = 2.0 * math.pi


# --------------------------------------------------------------------------- gains

@dataclass(frozen=True)
class CascadeGains:
    """PID gains of both loops.

    Attributes
    ----------
    velocity : tuple of 4 PIDGains
        Inner loop for u, v, w [N per m/s] and r [N m per rad/s] (thesis eqs. 32-33).
    pose : tuple of 4 PIDGains
        Outer loop for x, y, z [(m/s) per m] and psi [(rad/s) per rad].
    """

    velocity: tuple[PIDGains, PIDGains, PIDGains, PIDGains]
    pose: tuple[PIDGains, PIDGains, PIDGains, PIDGains]


@dataclass(frozen=True)
class CommandLimits:
    """How ``pid`` limits its velocity commands and weights its allocation.

    Attributes
    ----------
    force_margin : float
        Fraction (0, 1] of the room each thruster has between its trim thrust and its
        limits that holding a velocity command against drag may use; the rest is kept for
        acceleration and disturbances.
    speed_max_m_s : float
        Upper bound on the translational speed |(u, v, w)| [m/s], whatever the thrusters
        could hold (the ``physical`` preset rolls and pitches at high thrust).
    yaw_rate_max_rad_s : float
        Upper bound on the yaw-rate command [rad/s].
    wrench_weights : tuple of 4 floats
        ConstrainedAllocator weights on the X, Y, Z, N errors; heave and yaw highest keep
        depth and heading when a demand saturates the thrusters.
    """

    force_margin: float
    speed_max_m_s: float
    yaw_rate_max_rad_s: float
    wrench_weights: tuple[float, float, float, float]

    def __post_init__(self) -> None:
        if not 0.0 < self.force_margin <= 1.0:
            raise ValueError(f"force_margin: must be in (0, 1], got {self.force_margin}")
        for name in ("speed_max_m_s", "yaw_rate_max_rad_s"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)}")
        if len(self.wrench_weights) != 4 or min(self.wrench_weights) <= 0.0:
            raise ValueError(f"wrench_weights: need 4 positive weights, got {self.wrench_weights}")


class GainsError(InputError):
    """A gains file is invalid; the message names the file and the field."""


_GAIN_KEYS = [f.name for f in fields(PIDGains)]
_LIMIT_KEYS = ("force_margin", "speed_max_m_s", "yaw_rate_max_rad_s", "wrench_weights")
_TABLES = {"pid-thesis": ("velocity", "pose"), "pid": ("velocity", "pose", "limits")}


def gains_path(preset_or_path: str | Path) -> Path:
    """File holding the gains: ``controllers/gains/<preset>.toml`` for a preset name, else
    the TOML path itself (``[controller] gains = FILE``, ``wievle sim --gains FILE``)."""
    candidate = Path(preset_or_path)
    if candidate.suffix == ".toml" or candidate.exists():
        return candidate
    return GAINS_DIR / f"{preset_or_path}.toml"


def _read_gains(preset_or_path: str | Path) -> tuple[dict[str, Any], Fields]:
    path = gains_path(preset_or_path)
    if not path.is_file() and path.parent == GAINS_DIR:
        have = sorted(p.stem for p in GAINS_DIR.glob("*.toml"))
        raise GainsError(f"gains: no file for preset {str(preset_or_path)!r} ({path}); have "
                         f"{have}; name your own with `[controller] gains = FILE` or "
                         "`wievle sim --gains FILE`")
    raw = read_toml(path, GainsError)
    check = Fields(str(path), GainsError)
    check.table(raw, "", _TABLES)
    return raw, check


def _controller_table(preset_or_path: str | Path, controller: str
                      ) -> tuple[Mapping[str, Any], Fields]:
    raw, check = _read_gains(preset_or_path)
    if controller not in raw:
        raise check.fail(f"[{controller}]", "missing")
    return check.table(raw[controller], controller, _TABLES[controller],
                       required=_TABLES[controller]), check


def _cascade_gains(table: Mapping[str, Any], where: str, check: Fields) -> CascadeGains:
    loops = {}
    for loop, axes in (("velocity", VELOCITY_AXES), ("pose", POSE_AXES)):
        sub = check.table(table[loop], f"{where}.{loop}", axes, required=axes)
        loops[loop] = tuple(_pid_gains(sub[a], f"{where}.{loop}.{a}", check) for a in axes)
    return CascadeGains(**loops)


def _pid_gains(table: Any, where: str, check: Fields) -> PIDGains:
    check.table(table, where, _GAIN_KEYS, required=("kp",))
    for key, value in table.items():
        if key == "derivative_on":
            check.text(value, f"{where}.{key}")
        else:
            check.number(value, f"{where}.{key}", finite=key not in ("u_min", "u_max"))
    try:
        return PIDGains.from_mapping(table, where)
    except ValueError as exc:
        raise check.fail(where, str(exc).removeprefix(f"{where}: ")) from None


def load_thesis_gains(preset_or_path: str | Path) -> CascadeGains:
    """Gains of ``pid-thesis`` (table ``[pid-thesis]``) of a preset name or gains TOML.

    Raises
    ------
    GainsError
        No such file, not TOML, unknown (with a "did you mean") or missing table or key, a
        wrong type, NaN or inf, an invalid gain; naming the file and the field.
    """
    table, check = _controller_table(preset_or_path, "pid-thesis")
    return _cascade_gains(table, "pid-thesis", check)


def load_pid_gains(preset_or_path: str | Path) -> tuple[CascadeGains, CommandLimits]:
    """Gains and command limits of ``pid`` (table ``[pid]``) of a preset name or gains
    TOML.

    Raises
    ------
    GainsError
        As :func:`load_thesis_gains`.
    """
    table, check = _controller_table(preset_or_path, "pid")
    limits = check.table(table["limits"], "pid.limits", _LIMIT_KEYS, required=_LIMIT_KEYS)
    values = {k: check.number(limits[k], f"pid.limits.{k}") for k in _LIMIT_KEYS[:3]}
    weights = check.vector(limits["wrench_weights"], 4, "pid.limits.wrench_weights")
    try:
        command_limits = CommandLimits(**values, wrench_weights=tuple(float(w) for w in weights))
    except ValueError as exc:
        raise check.fail("pid.limits", str(exc)) from None
    return _cascade_gains(table, "pid", check), command_limits


def check_gains_file(preset_or_path: str | Path) -> None:
    """Validate every controller table a gains file has (a file may hold only ``[pid]``).

    Raises
    ------
    GainsError
        As :func:`load_thesis_gains`.
    """
    raw, _ = _read_gains(preset_or_path)
    for controller, load in (("pid-thesis", load_thesis_gains), ("pid", load_pid_gains)):
        if controller in raw:
            load(preset_or_path)


# --------------------------------------------------------------------------- helpers

def eq43_yaw_command(psi_cmd: float) -> float:
    """Thesis eq. 43: map a yaw command beyond +-180 deg into [-180, 180] deg [rad].

    psi_cmd > 180 deg becomes -(360 deg - psi_cmd), e.g. 270 -> -90 deg; below -180 deg
    the mirror image, 360 deg + psi_cmd. Nothing else: the error is then raw.
    """
    if psi_cmd > math.pi:
        return -(TWO_PI - psi_cmd)
    if psi_cmd < -math.pi:
        return TWO_PI + psi_cmd
    return psi_cmd


def first_crossing(a: float, b: float, c: float, upper: bool) -> float:
    """Smallest s >= 0 at which the load f(s) = a s^2 + b s passes the bound c: upwards
    (``upper``, c >= 0) or downwards (c <= 0), for a load that starts at f(0) = 0 on the
    allowed side and is past the bound at s = 1.

    For c != 0 the root 2c / (b + sign(c) sqrt(b^2 + 4ac)), which stays exact when a or b
    is 0. For c = 0 (a thruster whose trim already uses its whole range, e.g. at reduced
    health) the load starts on the bound: it passes it at once when its slope b points
    past it (or is 0), else at its other root -b/a, in (0, 1) since f(1) is past.
    """
    if c != 0.0:
        root = math.sqrt(max(b * b + 4.0 * a * c, 0.0))
        return 2.0 * c / (b + math.copysign(root, c))
    if (b >= 0.0) if upper else (b <= 0.0):
        return 0.0
    return -b / a


def _inner_loop(gains: CascadeGains, dt: float) -> list[PID]:
    return [PID(g, dt) for g in gains.velocity]


def _outer_loop(gains: CascadeGains, dt: float) -> list[PID]:
    return [PID(g, dt) for g in gains.pose]


def _check_kind(name: str, reference_kind: str) -> None:
    if reference_kind not in ("pose", "velocity"):
        raise ValueError(f"controller: {name!r} follows pose or velocity references, "
                         f"not {reference_kind!r}")


# --------------------------------------------------------------------------- pid-thesis

class ThesisCascade:
    """``pid-thesis``: the chapter IV cascade as the thesis built it.

    Parameters
    ----------
    params : VehicleParams
    dt : float
        Control period [s].
    reference_kind : {"pose", "velocity"}
    gains : CascadeGains, optional
        Default: ``[pid-thesis]`` of ``controllers/gains/<params.name>.toml``.
    eq38 : {"transpose", "as_printed"}
        Rotation of the earth-frame error into {B}: R(psi)^T (earth to body, what works) or
        R(psi) exactly as eq. 38 prints it (diverges once |psi| > 45 deg).
    """

    name = "pid-thesis"

    def __init__(self, params: VehicleParams, dt: float, reference_kind: str,
                 gains: CascadeGains | None = None, eq38: str = "transpose") -> None:
        _check_kind(self.name, reference_kind)
        if eq38 not in EQ38_CHOICES:
            raise ValueError(f"eq38: {eq38!r} is not one of {list(EQ38_CHOICES)}")
        self.dt = dt
        self.pose_reference = reference_kind == "pose"
        self.gains = gains or load_thesis_gains(params.name)
        self._rotate38 = ned_to_yaw if eq38 == "transpose" else yaw_to_ned
        self._A = thruster_geometry(params).B4
        t = params.thrusters
        self._t_min = np.full(4, t.t_rev_n)
        self._t_max = np.full(4, t.t_fwd_n)
        self.inner = _inner_loop(self.gains, dt)
        self.outer = _outer_loop(self.gains, dt)

    def reset(self, x0: np.ndarray) -> None:
        """Zero every integrator (the thesis starts its Simulink PIDs from rest)."""
        for pid in (*self.inner, *self.outer):
            pid.reset()

    def velocity_command(self, x_hat: np.ndarray, reference: np.ndarray) -> list[float]:
        """Outer loop: body-frame velocity command [u, v, w, r] for a pose reference.

        Eqs. 38-39: ^B e = R^T(psi) ^E e on x, y (z is common to both frames); yaw error
        psi_cmd - psi, raw, after the eq. 43 switch.
        """
        x, y, z, _, _, psi = x_hat[0:6].tolist()
        x_ref, y_ref, z_ref, psi_ref = reference.tolist()
        ex, ey, ez = x_ref - x, y_ref - y, z_ref - z
        bx, by = self._rotate38(psi, ex, ey)
        errors = (bx, by, ez, eq43_yaw_command(psi_ref) - psi)
        # A body-frame error has no measurement of its own: -e stands in for it, so a D term
        # acts on de/dt, as eq. 33 prints it.
        return [pid.step(e, -e) for pid, e in zip(self.outer, errors, strict=True)]

    def step(self, t: float, x_hat: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """Thruster forces [N] (4,): inner PIDs (eqs. 32-33) then torque2thrust (Fig. 23)."""
        nu_ref = (self.velocity_command(x_hat, reference) if self.pose_reference
                  else reference.tolist())
        u, v, w, _, _, r = x_hat[6:12].tolist()
        tau = [pid.step(ref - meas, meas)
               for pid, ref, meas in zip(self.inner, nu_ref, (u, v, w, r), strict=True)]
        return torque2thrust_thesis(self._A, tau, self._t_min, self._t_max)


# --------------------------------------------------------------------------- pid

class PIDCascade:
    """``pid``: the improved cascade.

    Per step::

        outer (pose): v_E = PID(p_ref - p) in {E}, r_cmd = PID(wrap(psi_ref - psi))
        nu_c = [R(phi, theta, psi)^T v_E, r_cmd]               (Fossen 2021 eq. 2.18)
        nu_c <- s nu_c, s in (0, 1]: what the thrusters can hold (see below)
        inner: tau = g_B(eta) + PID(nu_c - nu)                 (restoring-force feedforward)
        T = allocation(tau); every PID tracks the wrench A T actually achieved

    Command limit: the thrust that would hold nu_c at steady state is
    T_ff + A^-1 D(nu_c) nu_c, with T_ff = A^-1 g_B(eta) the trim at the current attitude and
    D(nu) nu the drag of :func:`wievle_ocp.models.dynamics.damping_force` (the plant's own law). The
    scale s is the largest for which that thrust keeps within ``force_margin`` of the room
    each thruster has between T_ff and its limits (and the speed and yaw-rate caps hold);
    drag is quadratic in speed, so a thruster's load is a s^2 + b s (quadratic plus
    linear damping) and s has a closed form (:func:`first_crossing`). Scaling the whole
    command [u, v, w, r] keeps the path straight in {E} and shares the thrust between
    translation and turning; the rest of the room is left for acceleration. With the thesis
    geometry at hover and per-axis drag this is the speed sqrt(F_avail / k) of each axis.

    Allocation: T = A^-1 tau when that lies inside the thrust box (then it is the
    constrained optimum, at the cost of a 4x4 product); otherwise the ConstrainedAllocator
    with reverse thrust and heave and yaw weighted highest, so that a saturated demand
    gives up surge and sway first, not depth.

    Parameters
    ----------
    params : VehicleParams
    dt : float
        Control period [s].
    reference_kind : {"pose", "velocity"}
    gains : CascadeGains, optional
    limits : CommandLimits, optional
        Default for both: ``[pid]`` of ``controllers/gains/<params.name>.toml``.
    """

    name = "pid"

    def __init__(self, params: VehicleParams, dt: float, reference_kind: str,
                 gains: CascadeGains | None = None, limits: CommandLimits | None = None
                 ) -> None:
        _check_kind(self.name, reference_kind)
        self.dt = dt
        self.pose_reference = reference_kind == "pose"
        if gains is None or limits is None:
            file_gains, file_limits = load_pid_gains(params.name)
            gains, limits = gains or file_gains, limits or file_limits
        self.gains, self.limits = gains, limits
        self._A = thruster_geometry(params).B4
        self._A_inv = np.linalg.inv(self._A)
        # The per-step arithmetic runs on Python floats: four-element NumPy operations
        # cost about a microsecond each, more than the arithmetic.
        self._A_inv_rows = self._A_inv.tolist()
        t = params.thrusters
        self._t_min = np.full(4, t.t_rev_n)
        self._t_max = np.full(4, t.t_fwd_n)
        self._t_rev, self._t_fwd = t.t_rev_n, t.t_fwd_n
        # per-thruster limits [N] (x health), as Python floats for the per-step arithmetic
        self._t_lo, self._t_hi = [t.t_rev_n] * 4, [t.t_fwd_n] * 4
        hover = params.net_buoyancy_n / float(self._A[2].sum())
        self._allocator = ConstrainedAllocator(
            self._A, self._t_min, self._t_max, wrench_weights=limits.wrench_weights,
            preferred_thrust=np.full(4, hover))
        self._net_buoyancy = params.net_buoyancy_n
        self._drag = _DragEvaluator(params)
        self.inner = _inner_loop(gains, dt)
        self.outer = _outer_loop(gains, dt)

    def reset(self, x0: np.ndarray) -> None:
        """Zero every integrator: the feedforward carries the hover trim from the start."""
        for pid in (*self.inner, *self.outer):
            pid.reset()

    def set_health(self, health: np.ndarray) -> None:
        """Thruster health factors 0..1 (a known failure): the limits of the command scale,
        of the fast path and of the constrained allocation shrink with them."""
        h = np.clip(np.asarray(health, dtype=float), 0.0, 1.0)
        self._t_lo = (self._t_rev * h).tolist()
        self._t_hi = (self._t_fwd * h).tolist()
        self._allocator.set_limits(self._t_rev * h, self._t_fwd * h)

    def command_scale(self, nu_c: tuple[float, float, float, float],
                      thrust_ff: Sequence[float]) -> float:
        """Scale s in [0, 1] that makes the velocity command [u, v, w, r] holdable.

        Parameters
        ----------
        nu_c : (u, v, w, r)
            Body velocity command [m/s, rad/s].
        thrust_ff : sequence of 4 floats
            Trim thrust at the current attitude [N].
        """
        lim = self.limits
        u, v, w, r = nu_c
        s = 1.0
        speed = math.sqrt(u * u + v * v + w * w)
        if speed > lim.speed_max_m_s:
            s = lim.speed_max_m_s / speed
        if abs(r) * s > lim.yaw_rate_max_rad_s:
            s = lim.yaw_rate_max_rad_s / abs(r)
        if s == 0.0:
            return s
        quad, lin = self._drag.split((s * u, s * v, s * w, s * r))
        a = _matvec(self._A_inv_rows, quad)
        b = _matvec(self._A_inv_rows, lin)
        margin = lim.force_margin
        sigma = 1.0
        for ai, bi, ff, t_lo, t_hi in zip(a, b, thrust_ff, self._t_lo, self._t_hi,
                                          strict=True):
            if t_hi <= t_lo:
                continue  # a dead thruster carries nothing: the allocation shares its load
            hi_i = margin * max(t_hi - ff, 0.0)
            lo_i = margin * min(t_lo - ff, 0.0)
            load = sigma * (ai * sigma + bi)
            if load > hi_i:
                sigma = first_crossing(ai, bi, hi_i, upper=True)
            elif load < lo_i:
                sigma = first_crossing(ai, bi, lo_i, upper=False)
        return s * sigma

    def step(self, t: float, x_hat: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """Thruster forces [N] (4,), within [T_REV, T_FWD]."""
        x, y, z, phi, theta, psi, u, v, w, _, _, r = x_hat.tolist()
        # R = R_b^n (Fossen 2021 eq. 2.18), rows of the body-to-NED rotation.
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = body_to_ned_rows(phi, theta, psi)
        if self.pose_reference:
            x_ref, y_ref, z_ref, psi_ref = reference.tolist()
            ox, oy, oz, oyaw = self.outer
            v_e = (ox.output(x_ref - x, x), oy.output(y_ref - y, y), oz.output(z_ref - z, z))
            r_c = oyaw.output(wrap_angle(psi_ref - psi), psi)
            vx, vy, vz = v_e
            u_c = r00 * vx + r10 * vy + r20 * vz
            v_c = r01 * vx + r11 * vy + r21 * vz
            w_c = r02 * vx + r12 * vy + r22 * vz
        else:
            u_c, v_c, w_c, r_c = reference.tolist()
        # Restoring force g(eta) in {B} (thesis eqs. 5-10): (B - W) R^T e_z, no yaw moment.
        nb = self._net_buoyancy
        ff = (nb * r20, nb * r21, nb * r22, 0.0)
        thrust_ff = _matvec(self._A_inv_rows, ff)
        scale = self.command_scale((u_c, v_c, w_c, r_c), thrust_ff)
        if scale < 1.0:
            u_c, v_c, w_c, r_c = u_c * scale, v_c * scale, w_c * scale, r_c * scale
        if self.pose_reference:
            # Back-calculation for the outer loop: the limited command, back in {E}.
            ox.update(r00 * u_c + r01 * v_c + r02 * w_c)
            oy.update(r10 * u_c + r11 * v_c + r12 * w_c)
            oz.update(r20 * u_c + r21 * v_c + r22 * w_c)
            oyaw.update(r_c)
        inner = self.inner
        tau_pid = [inner[0].output(u_c - u, u), inner[1].output(v_c - v, v),
                   inner[2].output(w_c - w, w), inner[3].output(r_c - r, r)]
        thrust = [f + t for f, t in zip(thrust_ff, _matvec(self._A_inv_rows, tau_pid),
                                        strict=True)]
        if any(t < lo or t > hi for t, lo, hi in zip(thrust, self._t_lo, self._t_hi,
                                                    strict=True)):
            wrench = np.add(ff, tau_pid)
            thrust = self._allocator.allocate(wrench).thrust
            achieved = (self._A @ thrust - ff).tolist()
        else:
            achieved = tau_pid
        for pid, a in zip(inner, achieved, strict=True):
            pid.update(a)
        return np.array(thrust)


def _matvec(rows: list[list[float]], v: Sequence[float]) -> list[float]:
    """M v for a 4x4 matrix given by its rows, on Python floats."""
    v0, v1, v2, v3 = v
    return [m[0] * v0 + m[1] * v1 + m[2] * v2 + m[3] * v3 for m in rows]


class _DragEvaluator:
    """The plant's drag D(nu) nu (:func:`wievle_ocp.models.dynamics.damping_force`) for a command.

    Evaluated through a bound CasADi buffer (:class:`wievle_ocp.models.codegen.Evaluator`, about
    1 us). :meth:`split` returns the surge, sway, heave and yaw rows in two parts: the drag
    law's (quadratic in speed, or linear for ``drag.law = "linear"``) and the extra linear
    damping.
    """

    def __init__(self, params: VehicleParams) -> None:
        nu = ca.SX.sym("nu", 6)
        self._drag = Evaluator(ca.Function("drag", [nu], [damping_force(params, nu)]))
        self._linear = np.asarray(params.drag.linear_damping)[list(CONTROLLED_ROWS)].tolist()
        self._quadratic = params.drag.law == "quadratic"

    def split(self, nu_c: tuple[float, float, float, float]
              ) -> tuple[list[float], list[float]]:
        """(law part, linear part) of the drag wrench [X, Y, Z, N] at nu_c = (u, v, w, r)."""
        u, v, w, r = nu_c
        self._drag.args[0][:] = (u, v, w, 0.0, 0.0, r)
        self._drag()
        out = self._drag.res[0].tolist()
        total = [out[i] for i in CONTROLLED_ROWS]
        linear = [d * n for d, n in zip(self._linear, nu_c, strict=True)]
        if self._quadratic:
            return [t - d for t, d in zip(total, linear, strict=True)], linear
        return [0.0] * 4, total
