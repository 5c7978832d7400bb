"""Parameter presets, thesis numbers (Table 1, eqs. 29-31) and parameter validation.

Every expected number is either printed in the thesis (cited) or computed here from first
principles (m g, rho g V, 4/3 pi r^3, ...), never read back from the library.
"""

import math
from pathlib import Path

import numpy as np
import pytest

from wievle_ocp.models.dynamics import dynamics
from wievle_ocp.models.params import PRESET_DIR, ParameterError, load_params, preset_names
from wievle_ocp.scenario import thrust_level

G = 9.81
R_HULL = 0.15
M_DRY = 2.26796  # Table 1
T_FWD = 53.2030  # Table 1
T_REV = -17.8487  # Table 1
V_SPHERE = 4.0 / 3.0 * math.pi * R_HULL**3  # 0.0141372 m^3
SIN45 = math.sin(math.radians(45.0))

# Printed in thesis eqs. 29-31 (rho = 1026, Appendix A).
THESIS_FB_1026 = 142.2914
THESIS_HOLD = 42.4313
THESIS_T_INCREASE = 10.7717
THESIS_T_DECREASE = 31.6596


def rho1026():
    return load_params("thesis", {"hydrostatics": {"rho_kg_m3": 1026.0}})


# --------------------------------------------------------------------------- presets

def test_both_presets_load():
    assert {"thesis", "physical"} <= set(preset_names())
    for name in ("thesis", "physical"):
        p = load_params(name)
        assert p.name == name
        # Both are also loadable by path.
        assert load_params(PRESET_DIR / f"{name}.toml") == p


def test_thesis_table1_numbers():
    p = load_params("thesis")
    assert p.mass.dry_mass_kg == pytest.approx(M_DRY, abs=1e-9)
    assert p.hull.radius_m == pytest.approx(R_HULL, abs=1e-12)
    # I = m r^2 = 0.0510291; the preset stores 6 significant digits -> 1e-6 abs.
    inertia = np.asarray(p.mass.inertia_kgm2)
    assert np.allclose(inertia, M_DRY * R_HULL**2 * np.eye(3), rtol=0, atol=1e-6)
    assert M_DRY * R_HULL**2 == pytest.approx(0.05103, abs=1e-5)
    # Erratum 1: V = 4/3 pi r^3 = 0.014137 (Table 1's 0.141 is ten times too big).
    assert p.hydrostatics.displaced_volume_m3 == pytest.approx(V_SPHERE, abs=1e-8)
    assert V_SPHERE == pytest.approx(0.014137, abs=1e-6)
    assert 0.141 / V_SPHERE == pytest.approx(10.0, rel=3e-3)
    assert p.hydrostatics.rho_kg_m3 == 997.0
    assert p.thrusters.t_fwd_n == pytest.approx(T_FWD, abs=1e-9)
    assert p.thrusters.t_rev_n == pytest.approx(T_REV, abs=1e-9)
    # Table 1's CG [0 0 0] and CB [0 0 -radius].
    assert p.mass.cg_m == (0.0, 0.0, 0.0)
    assert p.hydrostatics.cb_m == pytest.approx((0.0, 0.0, -R_HULL))


def test_eq29_static_depth_hold_at_rho_1026():
    p = rho1026()
    fb = 1026.0 * G * V_SPHERE  # eq. 5, independent of the library
    assert fb == pytest.approx(THESIS_FB_1026, abs=0.01)
    assert p.buoyancy_n == pytest.approx(fb, rel=1e-6)
    hold = thrust_level("static_depth_hold", p)
    assert hold == pytest.approx(1.1928 * THESIS_FB_1026 / 4.0, abs=0.01)
    assert hold == pytest.approx(THESIS_HOLD, abs=0.01)


def test_eq30_eq31_balanced_commands_at_rho_1026():
    p = rho1026()
    hold = thrust_level("static_depth_hold", p)
    t_increase = thrust_level("full", p) - hold
    assert thrust_level("full", p) == pytest.approx(T_FWD, abs=1e-9)
    assert t_increase == pytest.approx(THESIS_T_INCREASE, abs=0.01)  # eq. 30
    assert thrust_level("balance", p) == pytest.approx(THESIS_T_DECREASE, abs=0.01)  # eq. 31
    assert thrust_level("off", p) == 0.0
    assert thrust_level("reverse", p) == pytest.approx(T_REV, abs=1e-9)


def test_erratum6_gain_is_net_buoyancy_over_sin45():
    b = 1026.0 * G * V_SPHERE
    w = M_DRY * G
    gain = (b - w) / (4.0 * SIN45) / (b / 4.0)
    assert gain == pytest.approx(1.1928, abs=1e-3)  # 1.19309


def test_exact_hover_trim_at_rho_997():
    p = load_params("thesis")
    b = 997.0 * G * V_SPHERE
    w = M_DRY * G
    trim = (b - w) / (4.0 * SIN45)  # 41.02 N: heave row of eqs. 20-23 is sin 45 each
    assert trim == pytest.approx(41.02, abs=0.01)
    assert thrust_level("hover", p) == pytest.approx(trim, rel=1e-6)  # V stored to 7 digits
    f6 = dynamics(p, 6)
    x_hover = np.zeros(12)
    x_hover[2] = 5.0
    t_trim = np.full(4, thrust_level("hover", p))
    x_dot = np.asarray(f6(x_hover, t_trim)).ravel()
    assert np.max(np.abs(x_dot)) < 1e-9


def test_physical_preset_is_physical():
    p = load_params("physical")
    assert np.all(np.linalg.eigvalsh(np.asarray(p.mass.inertia_kgm2)) > 0.0)
    assert np.all(np.linalg.eigvalsh(p.M) > 0.0)
    rho = p.hydrostatics.rho_kg_m3
    net = rho * G * p.hydrostatics.displaced_volume_m3 - p.mass.dry_mass_kg * G
    assert 0.0 < net < 2.0  # "slightly positively buoyant" (thesis ch. III C)
    assert p.net_buoyancy_n == pytest.approx(net, rel=1e-9)
    assert p.mass.cg_m[2] > p.hydrostatics.cb_m[2]  # z down: CG below CB -> upright
    # Sphere added mass 0.5 rho V on the full 30 cm sphere; preset stores 5 digits.
    expected = 0.5 * rho * V_SPHERE
    assert np.allclose(p.mass.added_mass_kg, expected, rtol=1e-5)


# --------------------------------------------------------------------------- validation

def edited_preset(tmp_path: Path, old: str, new: str, preset: str = "thesis") -> Path:
    """Copy a preset's text with one edit into tmp_path and return the path."""
    text = (PRESET_DIR / f"{preset}.toml").read_text()
    assert old in text, f"test setup: {old!r} not in {preset}.toml"
    path = tmp_path / "edited.toml"
    path.write_text(text.replace(old, new, 1))
    return path


def test_unedited_copy_loads(tmp_path):
    assert load_params(edited_preset(tmp_path, "", "")) == load_params("thesis")


def test_unknown_top_level_key(tmp_path):
    path = edited_preset(tmp_path, 'name = "thesis"', 'name = "thesis"\ncolour = "yellow"')
    with pytest.raises(ParameterError, match="colour"):
        load_params(path)
    with pytest.raises(ParameterError, match="colour"):
        load_params("thesis", {"colour": "yellow"})


def test_unknown_key_inside_table(tmp_path):
    path = edited_preset(tmp_path, "[hull]\n", "[hull]\nradius_mm = 150.0\n")
    with pytest.raises(ParameterError, match=r"hull\.radius_mm"):
        load_params(path)
    with pytest.raises(ParameterError, match=r"drag\.cd"):
        load_params("thesis", {"drag": {"cd": 0.5}})


def test_missing_key(tmp_path):
    path = edited_preset(tmp_path, 'law = "quadratic"', "")
    with pytest.raises(ParameterError, match=r"drag\.law"):
        load_params(path)
    path = edited_preset(tmp_path, "lag_s = 0.0", "")
    with pytest.raises(ParameterError, match=r"thrusters\.lag_s"):
        load_params(path)


def test_missing_table(tmp_path):
    text = (PRESET_DIR / "thesis.toml").read_text()
    start = text.index("[drag]")
    end = text.index("[thrusters]")
    path = tmp_path / "no_drag.toml"
    path.write_text(text[:start] + text[end:])
    with pytest.raises(ParameterError, match="drag"):
        load_params(path)


@pytest.mark.parametrize("mass", [-1.0, 0.0])
def test_non_positive_dry_mass(tmp_path, mass):
    path = edited_preset(tmp_path, "dry_mass_kg = 2.26796", f"dry_mass_kg = {mass}")
    with pytest.raises(ParameterError, match=r"mass\.dry_mass_kg"):
        load_params(path)
    with pytest.raises(ParameterError, match=r"mass\.dry_mass_kg"):
        load_params("physical", {"mass": {"dry_mass_kg": mass}})


def test_zero_radius(tmp_path):
    path = edited_preset(tmp_path, "radius_m = 0.15", "radius_m = 0.0")
    with pytest.raises(ParameterError, match=r"hull\.radius_m"):
        load_params(path)


@pytest.mark.parametrize("rho", [0.0, -997.0])
def test_non_positive_density(rho):
    with pytest.raises(ParameterError, match=r"hydrostatics\.rho_kg_m3"):
        load_params("thesis", {"hydrostatics": {"rho_kg_m3": rho}})


def test_appendix_inertia_tensor_is_rejected(tmp_path):
    # Erratum 3: [[I,-I,-I],[-I,I,-I],[-I,-I,I]] has eigenvalues -I, 2I, 2I.
    i = M_DRY * R_HULL**2
    tensor = [[i, -i, -i], [-i, i, -i], [-i, -i, i]]
    assert np.linalg.eigvalsh(np.array(tensor)).min() == pytest.approx(-i)
    old = "inertia_kgm2 = [[0.051029, 0.0, 0.0], [0.0, 0.051029, 0.0], [0.0, 0.0, 0.051029]]"
    path = edited_preset(tmp_path, old, f"inertia_kgm2 = {tensor}")
    with pytest.raises(ParameterError, match=r"mass\.inertia_kgm2"):
        load_params(path)
    with pytest.raises(ParameterError, match=r"mass\.inertia_kgm2"):
        load_params("thesis", {"mass": {"inertia_kgm2": tensor}})


@pytest.mark.parametrize("t_fwd", [0.0, -5.0])
def test_forward_limit_must_be_positive(tmp_path, t_fwd):
    path = edited_preset(tmp_path, "t_fwd_n = 53.2030", f"t_fwd_n = {t_fwd}")
    with pytest.raises(ParameterError, match=r"thrusters\.t_fwd_n"):
        load_params(path)


@pytest.mark.parametrize("t_rev", [0.0, 5.0])
def test_reverse_limit_must_be_negative(t_rev):
    with pytest.raises(ParameterError, match=r"thrusters\.t_rev_n"):
        load_params("thesis", {"thrusters": {"t_rev_n": t_rev}})


def test_nan_value(tmp_path):
    path = edited_preset(tmp_path, "rho_kg_m3 = 997.0", "rho_kg_m3 = nan")
    with pytest.raises(ParameterError, match=r"hydrostatics\.rho_kg_m3"):
        load_params(path)
    with pytest.raises(ParameterError, match=r"mass\.cg_m"):
        load_params("thesis", {"mass": {"cg_m": [0.0, float("nan"), 0.0]}})


def test_infinite_value(tmp_path):
    path = edited_preset(tmp_path, "radius_m = 0.15", "radius_m = inf")
    with pytest.raises(ParameterError, match=r"hull\.radius_m"):
        load_params(path)
    with pytest.raises(ParameterError, match=r"thrusters\.t_fwd_n"):
        load_params("thesis", {"thrusters": {"t_fwd_n": float("inf")}})


def test_unknown_preset_name():
    with pytest.raises(ParameterError, match="preset"):
        load_params("no-such-preset")


def test_wrong_string_choice(tmp_path):
    path = edited_preset(tmp_path, 'law = "quadratic"', 'law = "cubic"')
    with pytest.raises(ParameterError, match=r"drag\.law"):
        load_params(path)
    with pytest.raises(ParameterError, match=r"hydrostatics\.surface"):
        load_params("thesis", {"hydrostatics": {"surface": "wall"}})


def test_wrong_vector_length():
    with pytest.raises(ParameterError, match=r"mass\.cg_m"):
        load_params("thesis", {"mass": {"cg_m": [0.0, 0.0]}})


def test_string_instead_of_number():
    with pytest.raises(ParameterError, match=r"hull\.radius_m"):
        load_params("thesis", {"hull": {"radius_m": "0.15"}})


def test_boolean_inside_vector_is_rejected():
    # Regression: a bool inside a vector used to be coerced silently to 1.0 (cb_m =
    # [true, 0, 0] loaded as (1.0, 0.0, 0.0)); fixed in models/params.py _numbers.
    with pytest.raises(ParameterError, match=r"hydrostatics\.cb_m"):
        load_params("thesis", {"hydrostatics": {"cb_m": [True, 0.0, 0.0]}})
