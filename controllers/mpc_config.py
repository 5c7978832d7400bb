"""MPC and LQR settings per vehicle preset (``controllers/mpc/<preset>.toml``) or from a
user's own file (``[controller] mpc = FILE`` in a scenario, ``wievle sim --mpc-settings``)."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from wievle_ocp.models.validation import Fields, InputError, read_toml

MPC_DIR = Path(__file__).resolve().parent / "mpc"


@dataclass(frozen=True)
class MPCConfig:
    """Horizon, weights, soft constraints and solver options shared by the MPCs and LQR.

    Attributes
    ----------
    horizon : int
        Prediction steps N.
    dt_s : float
        Step of the prediction and the MPCs' call period [s].
    dof : int
        4 (surge, sway, heave, yaw) or 6 (full rigid body) prediction model (nmpc).
    q_position : tuple of 3 floats
        Weights on the x, y, z error [1/m^2].
    q_yaw : float
        Weight on 4 sin^2(e_psi / 2) (= e_psi^2 near zero, wraps at +-180 deg) [1/rad^2].
    q_velocity : tuple of 4 floats
        Weights on u, v, w [s^2/m^2] and r [s^2/rad^2].
    q_attitude : tuple of 4 floats
        Weights on phi, theta [1/rad^2] and p, q [s^2/rad^2] (6-DOF model only).
    r_effort : float
        Weight on (T - T_hover)^2 per thruster [1/N^2]; > 0.
    r_rate : float
        Weight on the thrust change between steps (and from the last command) [1/N^2].
    rate_limit_n : float
        Hard limit on the thrust change per step [N] (0: none).
    terminal_scale : float
        Terminal weight = scale x the discrete Riccati solution of the hover linearisation.
    slack_l1, slack_l2 : float
        Exact (L1) [1/m] and quadratic [1/m^2] penalties on constraint slack; slack_l2 > 0
        (with r_effort > 0 every MPC QP is strictly convex, as mpc-linear's active-set
        solver needs).
    depth_min_m : float
        Minimum depth kept when the scenario's is shallower [m].
    wall_margin_m : float
        Clearance kept between hull and walls [m].
    box_sharpness : float
        Sharpness kappa of the smooth maximum over a block's faces [1/m].
    max_iter : int
        SQP iterations of a full nmpc solve.
    tol_thrust_n, tol_state : float
        A full solve has converged when the SQP step is below these (inf-norm) [N], [SI].
    osqp_eps : float
        OSQP absolute and relative tolerance.
    osqp_max_iter : int
        OSQP ADMM iterations per QP.
    time_budget_ms : float
        A solve slower than this counts as failed and the fallback is used [ms]; nmpc also
        stops iterating at half of it, and the nonlinear MPCs cap each QP's ADMM iterations
        at what it leaves. 0 disables it (the default for simulation, where it would make
        results depend on the machine's load).
    disturbance_time_s : float
        Time constant of the disturbance observer that makes the MPCs and the LQR
        offset-free (:mod:`wievle_ocp.controllers.disturbance`) [s]; 0 switches it off.
    position_cap_m : float
        The position error is capped to this length [m] (the reference is moved towards the
        vehicle), in the LQR and both MPCs: a far target then asks for a steady saturated
        approach instead of trading depth for distance in the cost (measured on the 30 m
        move: uncapped MPCs lost up to 4.7 m of depth).
    """

    horizon: int
    dt_s: float
    dof: int
    q_position: tuple[float, float, float]
    q_yaw: float
    q_velocity: tuple[float, float, float, float]
    q_attitude: tuple[float, float, float, float]
    r_effort: float
    r_rate: float
    rate_limit_n: float
    terminal_scale: float
    slack_l1: float
    slack_l2: float
    depth_min_m: float
    wall_margin_m: float
    box_sharpness: float
    max_iter: int
    tol_thrust_n: float
    tol_state: float
    osqp_eps: float
    osqp_max_iter: int
    time_budget_ms: float
    disturbance_time_s: float
    position_cap_m: float


_LENGTHS = {"q_position": 3, "q_velocity": 4, "q_attitude": 4}
_INTEGERS = ("horizon", "dof", "max_iter", "osqp_max_iter")
FALLBACK = "physical"


class MPCConfigError(InputError):
    """An MPC settings file is invalid; the message names the file and the field."""


class SettingsFallbackWarning(UserWarning):
    """A preset without its own MPC settings file flies another preset's settings."""


def mpc_settings_path(preset_or_path: str | Path) -> Path:
    """The settings file of a preset name (``controllers/mpc/<name>.toml``) or a TOML path.

    A preset without its own file gets ``controllers/mpc/physical.toml``, with a
    :class:`SettingsFallbackWarning` naming the file used (a user's own vehicle would
    otherwise fly another vehicle's weights without a word).
    """
    candidate = Path(preset_or_path)
    if candidate.suffix == ".toml" or candidate.exists():
        return candidate
    path = MPC_DIR / f"{preset_or_path}.toml"
    if path.is_file():
        return path
    fallback = MPC_DIR / f"{FALLBACK}.toml"
    warnings.warn(f"no MPC settings for preset {str(preset_or_path)!r} ({path} does not "
                  f"exist): using {fallback}; name your own with `[controller] mpc = FILE` "
                  "or `wievle sim --mpc-settings FILE`", SettingsFallbackWarning, stacklevel=2)
    return fallback


def load_mpc_config(preset_or_path: str | Path) -> MPCConfig:
    """Settings for a preset name or from a settings TOML (:func:`mpc_settings_path`).

    Raises
    ------
    MPCConfigError
        Missing file, not TOML, unknown (with a "did you mean") or missing key, a wrong
        type (``horizon = 20.0`` is not an integer), a vector of the wrong length, NaN,
        inf or a negative value, ``horizon < 1``, ``dt_s <= 0``, ``dof`` not 4 or 6;
        naming the file and the field.
    """
    path = mpc_settings_path(preset_or_path)
    raw = read_toml(path, MPCConfigError)
    check = Fields(str(path), MPCConfigError)
    names = [f.name for f in fields(MPCConfig)]
    check.table(raw, "", names, required=names)
    values: dict[str, Any] = {}
    for name in names:
        if name in _LENGTHS:
            values[name] = tuple(float(v) for v in check.vector(
                raw[name], _LENGTHS[name], name, non_negative=True))
        else:
            values[name] = check.number(raw[name], name, non_negative=True,
                                        integer=name in _INTEGERS)
    for name in ("horizon", "max_iter", "osqp_max_iter"):
        if values[name] < 1:
            raise check.fail(name, f"must be >= 1, got {values[name]}")
    if values["dt_s"] <= 0.0:
        raise check.fail("dt_s", f"must be > 0 s, got {values['dt_s']}")
    for name in ("r_effort", "slack_l2"):
        if values[name] <= 0.0:
            raise check.fail(name, f"must be > 0 (it makes the MPC's QP strictly convex), "
                             f"got {values[name]}")
    if values["dof"] not in (4, 6):
        raise check.fail("dof", f"must be 4 or 6, got {values['dof']}")
    return MPCConfig(**values)
