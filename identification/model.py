"""The WIEVLE's equations of motion with chosen parameters as CasADi symbols.

:func:`wievle_ocp.models.dynamics.state_derivative` cannot take symbolic parameters: the derived
matrices of :class:`wievle_ocp.models.params.VehicleParams` (``M_RB``, ``M``) are filled into NumPy
float arrays and ``M`` is inverted with ``numpy.linalg.inv``. This module rebuilds the same
right-hand side (Fossen 2021 eq. 10.1 without current, fully submerged, as documented in
:mod:`wievle_ocp.models.dynamics`) from a lookup that returns either the preset's number or a CasADi
symbol for each fitted entry; ``tests/test_identification.py`` checks that with no symbols
it equals ``wievle_ocp.models.dynamics.state_derivative`` to rounding.

The identification state (:data:`STATE_NAMES`) drops the horizontal position (x, y do not
enter the dynamics without a current or walls) and appends the four thrusts the thrusters
give, which follow the output layer's target through the first-order lag of
``thrusters.lag_s`` (the plant's, :mod:`wievle_ocp.plant`)::

    s = [z, phi, theta, psi, u, v, w, p, q, r, T1, T2, T3, T4]
    T_dot = (T_target - T) / lag_s
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, fields, replace

import casadi as ca
import numpy as np

from wievle_ocp.models.dynamics import coriolis_from_mass
from wievle_ocp.models.kinematics import euler_rate_matrix, rotation_matrix, skew
from wievle_ocp.models.params import VehicleParams
from wievle_ocp.models.rotations import down_in_body
from wievle_ocp.models.thrusters import thruster_geometry
from wievle_ocp.models.validation import InputError

STATE_NAMES = ("z", "phi", "theta", "psi", "u", "v", "w", "p", "q", "r",
               "T1", "T2", "T3", "T4")
N_STATE = len(STATE_NAMES)

# Numeric parameters that can be fitted and their physical range (low, high): in SI, or,
# when the flag is True, as factors of the preset's value.
FITTABLE: dict[str, tuple[float, float, bool]] = {
    "mass.dry_mass_kg": (0.5, 1.5, True),
    "mass.entrained_water_kg": (0.0, 2.0, True),
    "mass.added_mass_kg": (0.0, 60.0, False),            # 0 .. ~8 x 0.5 rho V of the hull
    "mass.added_inertia_kgm2": (0.0, 0.5, False),
    "mass.cg_m": (-0.15, 0.15, False),                    # inside the hull radius
    "hydrostatics.rho_kg_m3": (990.0, 1040.0, False),     # fresh to sea water
    "hydrostatics.displaced_volume_m3": (0.5, 1.5, True),
    "hydrostatics.cb_m": (-0.15, 0.15, False),
    "drag.force_coefficient": (0.0, 5.0, False),          # sphere 0.1-0.5 (Hoerner), rough x10
    "drag.moment_coefficient": (0.0, 50.0, False),
    "drag.linear_damping": (0.0, 50.0, False),
    "thrusters.reaction_torque_m": (0.0, 0.2, False),
    "thrusters.lag_s": (0.005, 1.0, False),
}

# Scale of a parameter whose preset value is zero (a typical magnitude, for the optimiser's
# scaling and the relative identifiability test).
_ZERO_SCALE = {"mass.cg_m": 0.01, "hydrostatics.cb_m": 0.01, "mass.added_inertia_kgm2": 0.01,
               "drag.linear_damping": 0.1, "thrusters.reaction_torque_m": 0.01,
               "drag.moment_coefficient": 1.0, "drag.force_coefficient": 0.1,
               "mass.added_mass_kg": 1.0, "mass.entrained_water_kg": 1.0}

# Longest RK4 step [s]. The model's fastest eigenvalue is the thrust lag's -1 / lag_s:
# -20 /s on the preset (lag 0.05 s), -200 /s at FITTABLE's shortest lag (0.005 s); the rigid
# body's grow with the rotation rate through the moment drag, ~30 /s per rad/s of roll rate
# on the physical preset (6 /s at rest). RK4 is stable for h |lambda| < 2.78 on the negative
# real axis (2.83 on the imaginary one): 0.01 s keeps h |lambda| <= 2 at every admissible
# lag and rotations up to ~2.5 rad/s, and the preset's lag to h |lambda| = 0.2 (local error
# ~1e-6). A log sample is integrated in as many such steps as its interval needs, so the
# integration does not depend on the log's rate.
MAX_STEP_S = 0.01

_NAME = re.compile(r"^([a-z_]+)\.([a-z0-9_]+)(?:\[(\d+)\])?$")


class FitError(InputError):
    """A ``--fit`` name is not a fittable numeric parameter of the preset."""


@dataclass(frozen=True)
class FitParameter:
    """One scalar parameter to estimate.

    Attributes
    ----------
    path : str
        TOML path, e.g. ``"drag.force_coefficient"`` or ``"mass.added_mass_kg"``.
    index : int or None
        Component of a vector parameter (None for a scalar).
    initial : float
        The preset's value (SI), the starting point and the prior's centre.
    low, high : float
        Physical bounds (SI).
    scale : float
        Typical magnitude (SI): the optimiser works on value / scale.
    """

    path: str
    index: int | None
    initial: float
    low: float
    high: float
    scale: float

    @property
    def name(self) -> str:
        """``path`` or ``path[i]``: the key of report.json's ``estimates``."""
        return self.path if self.index is None else f"{self.path}[{self.index}]"


def preset_value(params: VehicleParams, path: str) -> float | tuple[float, ...]:
    """The value of a TOML path (``section.key``) in a parameter set."""
    section, key = path.split(".")
    return getattr(getattr(params, section), key)


def parse_fit(params: VehicleParams, names: list[str]) -> tuple[FitParameter, ...]:
    """The scalar parameters named by ``--fit``.

    A vector parameter without an index gives one estimate per component (``NAME[i]``,
    e.g. ``mass.added_mass_kg[0..2]``); ``NAME[i]`` picks one component.

    Raises
    ------
    FitError
        A name that is not of the form ``section.key[i]``, not numeric, not in
        :data:`FITTABLE`, an index out of range, or a parameter named twice.
    """
    out: list[FitParameter] = []
    for raw in names:
        m = _NAME.match(raw.strip())
        if m is None:
            raise FitError(f"--fit: {raw!r}: expected section.key or section.key[i]")
        path, index = f"{m[1]}.{m[2]}", (None if m[3] is None else int(m[3]))
        if path not in FITTABLE:
            raise FitError(f"--fit: {path}: not a fittable parameter (fittable: "
                           f"{', '.join(FITTABLE)})")
        value = preset_value(params, path)
        low, high, relative = FITTABLE[path]
        if isinstance(value, tuple):
            indices = range(len(value)) if index is None else [index]
            if index is not None and not 0 <= index < len(value):
                raise FitError(f"--fit: {raw}: index out of range 0..{len(value) - 1}")
            comps = [(i, float(value[i])) for i in indices]
        else:
            if index is not None:
                raise FitError(f"--fit: {raw}: {path} is a scalar, it takes no index")
            comps = [(None, float(value))]
        for i, v in comps:
            lo, hi = (low * v, high * v) if relative else (low, high)
            scale = abs(v) if v != 0.0 else _ZERO_SCALE.get(path, 1.0)
            out.append(FitParameter(path, i, v, lo, hi, scale))
    seen = [p.name for p in out]
    dupes = sorted({n for n in seen if seen.count(n) > 1})
    if dupes:
        raise FitError(f"--fit: {', '.join(dupes)}: named twice")
    return tuple(out)


def with_values(params: VehicleParams, fit: tuple[FitParameter, ...],
                values: np.ndarray) -> VehicleParams:
    """A copy of ``params`` with the fitted parameters set to ``values`` (SI)."""
    sections = {f.name: getattr(params, f.name) for f in fields(params)
                if f.name in {"hull", "mass", "hydrostatics", "drag", "thrusters"}}
    for p, v in zip(fit, values, strict=True):
        section, key = p.path.split(".")
        old = getattr(sections[section], key)
        if p.index is None:
            new = float(v)
        else:
            new = tuple(float(v) if i == p.index else c for i, c in enumerate(old))
        sections[section] = replace(sections[section], **{key: new})
    return replace(params, **sections)


class SymbolicVehicle:
    """Parameter lookup: the preset's number, or the symbol of a fitted entry.

    Parameters
    ----------
    params : VehicleParams
        The preset (every parameter not fitted keeps its value).
    fit : tuple of FitParameter
    theta : casadi.SX
        Symbols of the fitted parameters in SI, in the order of ``fit``.
    """

    def __init__(self, params: VehicleParams, fit: tuple[FitParameter, ...],
                 theta: ca.SX) -> None:
        self.params = params
        self._sym = {(p.path, p.index): theta[k] for k, p in enumerate(fit)}

    def get(self, path: str, index: int | None = None) -> ca.SX | float:
        """Entry ``path`` (component ``index`` of a vector) as a symbol or a float."""
        if (path, index) in self._sym:
            return self._sym[(path, index)]
        value = preset_value(self.params, path)
        return float(value if index is None else value[index])

    def vec(self, path: str, n: int) -> ca.SX:
        """A vector parameter of length n as a CasADi column."""
        return ca.vertcat(*[self.get(path, i) for i in range(n)])

    def mass_matrix(self) -> tuple[ca.SX, ca.SX]:
        """M_RB and M_A (Fossen 2021 eq. 3.44 and §6.3), as VehicleParams.M_RB and .M_A."""
        m_dry = self.get("mass.dry_mass_kg")
        m = m_dry + self.get("mass.entrained_water_kg")
        r_g = self.vec("mass.cg_m", 3) * m_dry / m
        S = skew(r_g)
        inertia = ca.DM(np.asarray(self.params.mass.inertia_kgm2))
        M_RB = ca.vertcat(ca.horzcat(m * ca.DM.eye(3), -m * S), ca.horzcat(m * S, inertia))
        M_A = ca.diag(ca.vertcat(self.vec("mass.added_mass_kg", 3),
                                 self.vec("mass.added_inertia_kgm2", 3)))
        return M_RB, M_A

    def effectiveness(self) -> ca.SX:
        """B (6x4) with a possibly symbolic reaction torque: B is affine in k_m
        (models/thrusters.py), B = B(0) + k_m (B(1) - B(0))."""
        tp = self.params.thrusters
        r = self.params.hull.radius_m
        B0 = thruster_geometry(replace(tp, reaction_torque_m=0.0), r).B
        B1 = thruster_geometry(replace(tp, reaction_torque_m=1.0), r).B
        return ca.DM(B0) + self.get("thrusters.reaction_torque_m") * ca.DM(B1 - B0)


_DRAG_EPS = 1e-9   # as wievle_ocp.models.dynamics._DRAG_EPS


def _smooth_norm(v: ca.SX) -> ca.SX:
    return ca.sqrt(ca.dot(v, v) + _DRAG_EPS**2) - _DRAG_EPS


def rigid_body_derivative(veh: SymbolicVehicle, x6: ca.SX, thrust: ca.SX) -> ca.SX:
    """x_dot of the 6-DOF state (12,) for thrusts T (4,) [N], no current, submerged.

    The terms of :func:`wievle_ocp.models.dynamics.generalized_force`: B T - C_RB(nu) nu - C_A(nu)
    nu
    - D(nu) nu - g(eta) (Fossen 2021 eq. 10.1 with Theorem 3.2 for the Coriolis terms, thesis
    eqs. 15-16 for the drag along the velocity vector, eq. 4.6 for g), solved for nu_dot;
    eta_dot = J(eta) nu (Fossen 2021 eq. 2.40).
    """
    p = veh.params
    eta, nu = x6[0:6], x6[6:12]
    M_RB, M_A = veh.mass_matrix()
    rho, g = veh.get("hydrostatics.rho_kg_m3"), p.hydrostatics.g_m_s2
    R = rotation_matrix(eta[3], eta[4], eta[5])
    weight = veh.get("mass.dry_mass_kg") * g
    buoy = rho * g * veh.get("hydrostatics.displaced_volume_m3")
    f_w = R.T @ ca.vertcat(0, 0, weight)
    f_b = R.T @ ca.vertcat(0, 0, -buoy)
    r_g, r_b = veh.vec("mass.cg_m", 3), veh.vec("hydrostatics.cb_m", 3)
    if p.hydrostatics.buoyancy_moment == "thesis_eq12":
        phi, theta = eta[3], eta[4]
        m_b = buoy * p.hull.radius_m * ca.vertcat(*down_in_body(phi, theta))
    else:
        m_b = ca.cross(r_b, f_b)
    restoring = -ca.vertcat(f_w + f_b, ca.cross(r_g, f_w) + m_b)
    d = p.drag
    k_f = 0.5 * rho * veh.get("drag.force_coefficient") * d.force_area_m2
    k_m = 0.5 * rho * veh.get("drag.moment_coefficient") * p.hull.radius_m**3 * d.moment_area_m2
    v, w = nu[0:3], nu[3:6]
    force = k_f * _smooth_norm(v) * v if d.law == "quadratic" else k_f * v
    damping = ca.vertcat(force, k_m * _smooth_norm(w) * w) + veh.vec("drag.linear_damping",
                                                                     6) * nu
    rhs = (veh.effectiveness() @ thrust - coriolis_from_mass(M_RB, nu)
           - coriolis_from_mass(M_A, nu) - damping - restoring)
    nu_dot = ca.solve(M_RB + M_A, rhs)
    T = euler_rate_matrix(eta[3], eta[4])
    return ca.vertcat(R @ nu[0:3], T @ nu[3:6], nu_dot)


def state_derivative(veh: SymbolicVehicle, s: ca.SX, target: ca.SX) -> ca.SX:
    """s_dot of the identification state (:data:`STATE_NAMES`) for thrust targets (4,) [N].

    The thrusts follow the target with T_dot = (T_target - T) / lag_s (with a fixed
    lag_s = 0 the target acts at once and the thrust states stay constant); x and y are set
    to zero inside (they do not enter the dynamics).
    """
    x6 = ca.vertcat(0, 0, s[0:10])
    lag = veh.get("thrusters.lag_s")
    if isinstance(lag, float) and lag == 0.0:
        return ca.vertcat(rigid_body_derivative(veh, x6, target)[2:12], ca.DM.zeros(4))
    x6_dot = rigid_body_derivative(veh, x6, s[10:14])
    return ca.vertcat(x6_dot[2:12], (target - s[10:14]) / lag)


def rk4_step_function(veh: SymbolicVehicle, n_theta: int, theta: ca.SX) -> ca.Function:
    """One classical RK4 step ``F(s, T_target, h, theta) -> s(t + h)`` (h may be 0)."""
    s = ca.SX.sym("s", N_STATE)
    u = ca.SX.sym("u", 4)
    h = ca.SX.sym("h")
    f = ca.Function("f", [s, u, theta], [state_derivative(veh, s, u)])
    k1 = f(s, u, theta)
    k2 = f(s + h / 2 * k1, u, theta)
    k3 = f(s + h / 2 * k2, u, theta)
    k4 = f(s + h * k3, u, theta)
    return ca.Function("rk4", [s, u, h, theta], [s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])


def substeps(interval_s: float) -> int:
    """RK4 steps per sample so that none is longer than :data:`MAX_STEP_S` for a sample
    interval of ``interval_s`` [s] (at least 1)."""
    return max(1, math.ceil(interval_s / MAX_STEP_S - 1e-9))


def sample_step_function(veh: SymbolicVehicle, n_theta: int, theta: ca.SX,
                         n_sub: int) -> ca.Function:
    """One log sample ``F(s, T_target, h, theta) -> s(t + h)``: ``n_sub`` RK4 steps of
    h / n_sub with the target held (h may be 0); choose ``n_sub`` by :func:`substeps` for
    the longest interval of the log. An SX function, the steps inlined.
    """
    rk4 = rk4_step_function(veh, n_theta, theta)
    s, u, h = ca.SX.sym("s", N_STATE), ca.SX.sym("u", 4), ca.SX.sym("h")
    x = s
    for _ in range(n_sub):
        x = rk4(x, u, h / n_sub, theta)
    return ca.Function("sample_step", [s, u, h, theta], [x])
