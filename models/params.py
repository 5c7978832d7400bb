"""Vehicle parameters: frozen dataclasses loaded and validated from TOML.

A parameter file has five tables, one per physical concern (hull, mass, hydrostatics, drag,
thrusters)::

    name = "thesis"
    [hull]          radius of the sphere
    [mass]          dry mass, entrained water, added mass, inertia, centre of gravity
    [hydrostatics]  water density, gravity, displaced volume, centre of buoyancy, surface model
    [drag]          drag law and coefficients (thesis eqs. 15-16)
    [thrusters]     nozzle geometry, spin, reaction torque, thrust limits, ESC map, lag

Every key is required (a preset is a complete, reviewable description of a vehicle);
unknown keys are rejected so that a typo cannot silently fall back to a default.
Built-in presets live in ``models/presets/*.toml``; ``load_params`` also accepts a path.

Units are SI throughout (N, m, kg, s, rad) except where a key name says ``_deg`` or ``_us``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from wievle_ocp.models.rotations import skew
from wievle_ocp.models.validation import Fields, InputError, did_you_mean, read_toml

PRESET_DIR = Path(__file__).resolve().parent / "presets"

DRAG_LAWS = ("quadratic", "linear")
BUOYANCY_MOMENTS = ("cross_product", "thesis_eq12")
SURFACE_MODELS = ("stop", "waterline")
REACTION_AXES = ("thrust", "body_z")
ESC_CURVES = ("linear", "t200_12v", "t200_16v")


class ParameterError(InputError):
    """A parameter file or override is invalid; the message names the file and the field."""


@dataclass(frozen=True)
class HullParams:
    """The spherical hull.

    Attributes
    ----------
    radius_m : float
        Outer radius [m] (thesis Table 1: 0.15 m).
    """

    radius_m: float


@dataclass(frozen=True)
class MassParams:
    """Inertial properties about the body origin CO (the geometric centre of the sphere).

    Attributes
    ----------
    dry_mass_kg : float
        Mass of the vehicle's structure; its weight acts at ``cg_m``.
    entrained_water_kg : float
        Water carried inside the free-flooding hull. It moves with the hull (inertia in
        translation) but weighs nothing in water (it is neutrally buoyant), so it adds to
        the rigid-body mass and not to the weight.
    added_mass_kg : tuple of 3 floats
        Hydrodynamic added mass in surge, sway, heave (diagonal of M_A, Fossen 2021 §6.3).
    added_inertia_kgm2 : tuple of 3 floats
        Hydrodynamic added inertia in roll, pitch, yaw.
    inertia_kgm2 : 3x3 tuple
        Rigid-body inertia tensor about CO [kg m^2]; must be symmetric positive definite.
    cg_m : tuple of 3 floats
        Centre of gravity of the dry mass in {B} [m] (z down).
    """

    dry_mass_kg: float
    entrained_water_kg: float
    added_mass_kg: tuple[float, float, float]
    added_inertia_kgm2: tuple[float, float, float]
    inertia_kgm2: tuple[tuple[float, float, float], ...]
    cg_m: tuple[float, float, float]


@dataclass(frozen=True)
class HydrostaticParams:
    """Weight, buoyancy and the water surface.

    Attributes
    ----------
    rho_kg_m3 : float
        Water density (thesis Appendix A uses 1026, Appendix C 997: erratum 7).
    g_m_s2 : float
        Gravitational acceleration.
    displaced_volume_m3 : float
        Volume whose displaced water gives the buoyancy B = rho g V.
    cb_m : tuple of 3 floats
        Centre of buoyancy in {B} [m].
    buoyancy_moment : {"cross_product", "thesis_eq12"}
        ``cross_product``: the moment is r_b x f_B (Fossen 2021 eq. 4.6). ``thesis_eq12``:
        the moment exactly as printed in thesis eq. 12, which does not follow from eqs. 8
        and 11 (erratum 4) and has a constant yaw moment; kept only to show the erratum.
    surface : {"stop", "waterline"}
        ``stop``: the thesis's saturation block, made smooth enough for fixed-step
        integration as a stiff, critically damped one-sided spring at z = 0.
        ``waterline``: buoyancy falls with the submerged volume of the spherical hull as it
        breaks the surface, so the vehicle floats at its own waterline.
    surface_stiffness_n_m : float
        Stiffness of the ``stop`` spring [N/m].
    """

    rho_kg_m3: float
    g_m_s2: float
    displaced_volume_m3: float
    cb_m: tuple[float, float, float]
    buoyancy_moment: str
    surface: str
    surface_stiffness_n_m: float


@dataclass(frozen=True)
class DragParams:
    """Drag of the sphere (thesis eqs. 15-16).

    Isotropic, as for a sphere: the force opposes the relative velocity vector v,
    F = -0.5 rho CdF A |v| v (``quadratic``) or -0.5 rho CdF A v (``linear``, thesis eq. 15
    as printed); the moment opposes the angular velocity w, M = -0.5 rho CdM r^3 A_s |w| w
    (thesis eq. 16), always quadratic; plus optional linear damping per axis. Not Fossen's
    per-axis diagonal D_n (2021 §6.4), which would push a tilted sphere sideways as it
    rises (:func:`wievle_ocp.models.dynamics.damping_force`).

    Attributes
    ----------
    law : {"quadratic", "linear"}
    force_coefficient : float
        CdF [-].
    force_area_m2 : float
        Reference area A for the force [m^2] (the thesis uses the surface area).
    moment_coefficient : float
        CdM [-].
    moment_area_m2 : float
        A_s in eq. 16 [m^2].
    linear_damping : tuple of 6 floats
        Extra linear damping [N s/m x3, N m s/rad x3], added to the above.
    """

    law: str
    force_coefficient: float
    force_area_m2: float
    moment_coefficient: float
    moment_area_m2: float
    linear_damping: tuple[float, float, float, float, float, float]


@dataclass(frozen=True)
class ThrusterParams:
    """Geometry and output layer of the four nozzle thrusters.

    The un-canted force direction of thruster i points from its nozzle at the top of the
    hull towards the centre C: horizontal azimuth ``azimuth_deg[i]`` (from +x towards +y),
    depressed ``elevation_deg`` below the horizontal (thesis eqs. 20-23). The nozzle sits
    on the hull at r_i = -radius * d_i (eqs. 24-27), so r_i x d_i = 0 (eq. 28). A nozzle
    cant turns d_i tangentially by ``cant_deg`` so that the thrust line misses C and gives a
    yaw moment with the same sign as the spin reaction torque.

    Attributes
    ----------
    elevation_deg, azimuth_deg, cant_deg : see above.
    spin : tuple of 4 ints
        +1 / -1 sign of each propeller's reaction torque (s_i of B, docs/design.md, Conventions).
    reaction_torque_m : float
        k_m: reaction torque per newton of thrust [N m / N].
    reaction_axis : {"thrust", "body_z"}
        ``thrust``: the reaction torque acts along the thrust direction (physical, as in
        PX4's rotor effectiveness). ``body_z``: it acts about body z only, the thesis's yaw
        coupling block (eq. 37, coefficient 0.1).
    t_fwd_n, t_rev_n : float
        Forward (> 0) and reverse (< 0) thrust limits [N].
    esc : {"linear", "t200_12v", "t200_16v"}
        Thrust-vs-PWM curve of the thruster: linear ArduSub-style map or the Blue Robotics
        T200 bollard tables.
    pwm_neutral_us, pwm_min_us, pwm_max_us : float
        ESC pulse widths [us].
    lag_s : float
        First-order thrust time constant [s] (0: instantaneous).
    """

    elevation_deg: float
    azimuth_deg: tuple[float, float, float, float]
    cant_deg: float
    spin: tuple[int, int, int, int]
    reaction_torque_m: float
    reaction_axis: str
    t_fwd_n: float
    t_rev_n: float
    esc: str
    pwm_neutral_us: float
    pwm_min_us: float
    pwm_max_us: float
    lag_s: float


@dataclass(frozen=True)
class VehicleParams:
    """Complete description of a WIEVLE variant. Build with :func:`load_params`."""

    name: str
    description: str
    hull: HullParams
    mass: MassParams
    hydrostatics: HydrostaticParams
    drag: DragParams
    thrusters: ThrusterParams

    # Derived quantities: properties, so they can never disagree with the inputs.
    @property
    def weight_n(self) -> float:
        """W = m_dry g [N] (thesis eq. 6)."""
        return self.mass.dry_mass_kg * self.hydrostatics.g_m_s2

    @property
    def buoyancy_n(self) -> float:
        """B = rho g V [N] when fully submerged (thesis eq. 5)."""
        h = self.hydrostatics
        return h.rho_kg_m3 * h.g_m_s2 * h.displaced_volume_m3

    @property
    def net_buoyancy_n(self) -> float:
        """B - W [N]: positive means the vehicle floats up without thrust."""
        return self.buoyancy_n - self.weight_n

    @property
    def rigid_body_mass_kg(self) -> float:
        """Mass that moves with the hull: dry mass plus entrained water [kg]."""
        return self.mass.dry_mass_kg + self.mass.entrained_water_kg

    @property
    def M_RB(self) -> np.ndarray:
        """Rigid-body inertia matrix about CO (Fossen 2021 eq. 3.44), 6x6.

        The entrained water is centred at CO, so the combined centre of gravity is the dry
        mass's, scaled by the mass ratio.
        """
        m = self.rigid_body_mass_kg
        r_g = np.asarray(self.mass.cg_m) * self.mass.dry_mass_kg / m
        S = skew(r_g)
        out = np.zeros((6, 6))
        out[:3, :3] = m * np.eye(3)
        out[:3, 3:] = -m * S
        out[3:, :3] = m * S
        out[3:, 3:] = np.asarray(self.mass.inertia_kgm2)
        return out

    @property
    def M_A(self) -> np.ndarray:
        """Added-mass matrix (diagonal, Fossen 2021 §6.3), 6x6."""
        return np.diag([*self.mass.added_mass_kg, *self.mass.added_inertia_kgm2])

    @property
    def M(self) -> np.ndarray:
        """System inertia matrix M = M_RB + M_A, 6x6."""
        return self.M_RB + self.M_A

    @property
    def force_drag_gain(self) -> float:
        """0.5 rho CdF A: N s^2/m^2 (quadratic law) or N s/m (linear law)."""
        d = self.drag
        return 0.5 * self.hydrostatics.rho_kg_m3 * d.force_coefficient * d.force_area_m2

    @property
    def moment_drag_gain(self) -> float:
        """0.5 rho CdM r^3 A_s [N m s^2] so that |M| = gain * w^2 (thesis eq. 16)."""
        d = self.drag
        r = self.hull.radius_m
        return 0.5 * self.hydrostatics.rho_kg_m3 * d.moment_coefficient * r**3 * d.moment_area_m2


# --------------------------------------------------------------------------- loading

_SECTIONS: dict[str, type] = {
    "hull": HullParams,
    "mass": MassParams,
    "hydrostatics": HydrostaticParams,
    "drag": DragParams,
    "thrusters": ThrusterParams,
}

_VECTOR_LENGTHS = {
    "added_mass_kg": 3,
    "added_inertia_kgm2": 3,
    "cg_m": 3,
    "cb_m": 3,
    "linear_damping": 6,
    "azimuth_deg": 4,
    "spin": 4,
}

_STRING_CHOICES = {
    "drag.law": DRAG_LAWS,
    "hydrostatics.buoyancy_moment": BUOYANCY_MOMENTS,
    "hydrostatics.surface": SURFACE_MODELS,
    "thrusters.reaction_axis": REACTION_AXES,
    "thrusters.esc": ESC_CURVES,
}

_POSITIVE = {
    "mass.dry_mass_kg",
    "hydrostatics.rho_kg_m3",
    "hydrostatics.g_m_s2",
    "hydrostatics.displaced_volume_m3",
    "hydrostatics.surface_stiffness_n_m",
    "drag.force_area_m2",
    "drag.moment_area_m2",
    "hull.radius_m",
}

_NON_NEGATIVE = {
    "mass.entrained_water_kg",
    "drag.force_coefficient",
    "drag.moment_coefficient",
    "thrusters.reaction_torque_m",
    "thrusters.lag_s",
}


def preset_names() -> list[str]:
    """Names of the built-in parameter presets."""
    return sorted(p.stem for p in PRESET_DIR.glob("*.toml"))


def load_params(
    name_or_path: str | Path, overrides: Mapping[str, Any] | None = None
) -> VehicleParams:
    """Load and validate vehicle parameters.

    Parameters
    ----------
    name_or_path : str or Path
        A built-in preset name (``"thesis"``, ``"physical"``) or the path to a TOML file with
        the same tables.
    overrides : mapping, optional
        Nested tables merged over the file before validation, e.g.
        ``{"hydrostatics": {"rho_kg_m3": 1026.0}}``.

    Returns
    -------
    VehicleParams

    Raises
    ------
    ParameterError
        Unknown preset, missing or unreadable file, not TOML, unknown (with a "did you
        mean") or missing key, wrong type or length, NaN or infinite value, non-positive
        mass/radius/density, an inertia that is not positive definite, ``t_fwd_n <= 0`` or
        ``t_rev_n >= 0``, PWM limits out of order. The message names the file and the field.
    """
    path = _resolve(name_or_path)
    raw = read_toml(path, ParameterError)
    if overrides:
        raw = _merge(raw, overrides, prefix="", check=Fields(f"{path} (overrides)",
                                                            ParameterError))
    return params_from_dict(raw, source=str(path))


def _resolve(name_or_path: str | Path) -> Path:
    candidate = Path(name_or_path)
    if candidate.suffix == ".toml" or candidate.exists():
        if not candidate.is_file():
            raise ParameterError(f"{candidate}: parameter file not found")
        return candidate
    preset = PRESET_DIR / f"{name_or_path}.toml"
    if not preset.is_file():
        raise ParameterError(
            f"unknown preset {str(name_or_path)!r}{did_you_mean(str(name_or_path), preset_names())}"
            f" (choose one of {preset_names()} or give a path to a .toml file)"
        )
    return preset


def _merge(base: Mapping[str, Any], over: Mapping[str, Any], prefix: str, check: Fields
           ) -> dict[str, Any]:
    out = dict(base)
    check.table(over, prefix.rstrip("."), list(base))
    for key, value in over.items():
        if isinstance(value, Mapping):
            if not isinstance(base[key], Mapping):
                raise check.fail(f"{prefix}{key}", "a value, not a table")
            out[key] = _merge(base[key], value, f"{prefix}{key}.", check)
        else:
            out[key] = value
    return out


def params_from_dict(raw: Mapping[str, Any], source: str = "<dict>") -> VehicleParams:
    """Build :class:`VehicleParams` from a nested mapping (the parsed TOML)."""
    check = Fields(source, ParameterError)
    check.table(raw, "", ["name", "description", *_SECTIONS], required=("name", *_SECTIONS))
    sections = {
        section: _build_section(section, cls, raw[section], check)
        for section, cls in _SECTIONS.items()
    }
    params = VehicleParams(
        name=check.text(raw["name"], "name"),
        description=check.text(raw.get("description", ""), "description"),
        **sections,
    )
    _check_physics(params, source)
    return params


def _build_section(section: str, cls: type, table: Any, check: Fields) -> Any:
    names = [f.name for f in fields(cls)]
    check.table(table, section, names, required=names)
    return cls(**{name: _coerce(f"{section}.{name}", name, table[name], check)
                  for name in names})


def _coerce(field: str, name: str, value: Any, check: Fields) -> Any:
    if field in _STRING_CHOICES:
        return check.choice(value, _STRING_CHOICES[field], field)
    if name == "inertia_kgm2":
        if not isinstance(value, list) or len(value) != 3:
            raise check.fail(field, f"expected a 3x3 matrix (3 rows of 3), got {value!r}")
        return tuple(tuple(float(v) for v in check.vector(row, 3, f"{field}[{i}]"))
                     for i, row in enumerate(value))
    if name in _VECTOR_LENGTHS:
        arr = check.vector(value, _VECTOR_LENGTHS[name], field)
        if name == "spin":
            if not np.all(np.isin(arr, (-1.0, 1.0))):
                raise check.fail(field, f"each spin must be +1 or -1, got {value!r}")
            return tuple(int(v) for v in arr)
        return tuple(float(v) for v in arr)
    return check.number(value, field, positive=field in _POSITIVE,
                        non_negative=field in _NON_NEGATIVE)


def _check_physics(p: VehicleParams, source: str) -> None:
    inertia = np.asarray(p.mass.inertia_kgm2)
    if not np.allclose(inertia, inertia.T, atol=1e-12):
        raise ParameterError(f"{source}: mass.inertia_kgm2: must be symmetric")
    eig = np.linalg.eigvalsh(inertia)
    if eig.min() <= 0.0:
        raise ParameterError(
            f"{source}: mass.inertia_kgm2: not positive definite (eigenvalues {eig.round(5)})"
        )
    if min(p.mass.added_mass_kg + p.mass.added_inertia_kgm2) < 0.0:
        raise ParameterError(f"{source}: mass.added_mass_kg / added_inertia_kgm2: must be >= 0")
    if min(p.drag.linear_damping) < 0.0:
        raise ParameterError(f"{source}: drag.linear_damping: must be >= 0")
    t = p.thrusters
    if not t.t_fwd_n > 0.0:
        raise ParameterError(f"{source}: thrusters.t_fwd_n: must be > 0 N, got {t.t_fwd_n}")
    if not t.t_rev_n < 0.0:
        raise ParameterError(f"{source}: thrusters.t_rev_n: must be < 0 N, got {t.t_rev_n}")
    if not t.pwm_min_us < t.pwm_max_us:
        raise ParameterError(f"{source}: thrusters.pwm_min_us: {t.pwm_min_us} us must be below "
                             f"pwm_max_us {t.pwm_max_us} us")
    if not t.pwm_min_us < t.pwm_neutral_us < t.pwm_max_us:
        raise ParameterError(f"{source}: thrusters.pwm_neutral_us: {t.pwm_neutral_us} us must "
                             f"lie between pwm_min_us and pwm_max_us")
    if not 0.0 < t.elevation_deg <= 90.0:
        raise ParameterError(f"{source}: thrusters.elevation_deg: must be in (0, 90] deg")
    if not -45.0 <= t.cant_deg <= 45.0:
        raise ParameterError(f"{source}: thrusters.cant_deg: must be within +-45 deg")
    if math.dist(p.mass.cg_m, (0.0, 0.0, 0.0)) >= p.hull.radius_m:
        raise ParameterError(f"{source}: mass.cg_m: must lie inside the hull radius")
    if math.dist(p.hydrostatics.cb_m, (0.0, 0.0, 0.0)) > p.hull.radius_m:
        raise ParameterError(f"{source}: hydrostatics.cb_m: must lie within the hull radius")
