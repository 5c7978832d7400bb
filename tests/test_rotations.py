"""wievle_ocp.models.rotations against independent references: SciPy's rotations and complex
numbers."""

import math

import casadi as ca
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from wievle_ocp.models.kinematics import rotation_matrix
from wievle_ocp.models.rotations import (
    body_to_ned,
    body_to_ned_rows,
    down_in_body,
    ned_to_yaw,
    rot_z,
    wrap_angle,
    yaw_to_ned,
)

RNG = np.random.default_rng(3)
ANGLES = RNG.uniform(-3.0, 3.0, (20, 3)) * [0.5, 0.45, 1.0]   # phi, theta, psi [rad]


def _scipy(phi, theta, psi):
    # Intrinsic z-y'-x'' = Rz(psi) Ry(theta) Rx(phi), Fossen 2021 eq. 2.18.
    return Rotation.from_euler("ZYX", [psi, theta, phi]).as_matrix()


def test_wrap_angle_lands_in_minus_pi_pi_and_keeps_the_direction():
    a = np.concatenate([RNG.uniform(-20.0, 20.0, 200), [math.pi, -math.pi, 3 * math.pi, 0.0]])
    w = wrap_angle(a)
    oracle = np.angle(np.exp(1j * a))             # the argument of e^{ia}, in (-pi, pi]
    assert np.allclose(w, oracle, atol=1e-12)
    assert np.all(np.abs(w) <= math.pi + 1e-12)    # (-pi, pi], -pi from sin(-pi) = -1e-16
    k = (a - w) / (2.0 * math.pi)
    assert np.allclose(k, np.round(k), atol=1e-9)   # a whole number of turns removed
    assert wrap_angle(math.radians(350.0)) == pytest.approx(math.radians(-10.0))
    assert isinstance(wrap_angle(1.0), float)
    assert wrap_angle(np.array([7.0])).shape == (1,)


@pytest.mark.parametrize("phi, theta, psi", ANGLES.tolist())
def test_body_to_ned_matches_scipy_for_floats_arrays_and_casadi(phi, theta, psi):
    oracle = _scipy(phi, theta, psi)
    assert np.allclose(np.array(body_to_ned_rows(phi, theta, psi)), oracle, atol=1e-12)
    assert np.allclose(body_to_ned(phi, theta, psi), oracle, atol=1e-12)
    assert np.allclose(np.asarray(rotation_matrix(phi, theta, psi)), oracle, atol=1e-12)
    s = ca.SX.sym("a", 3)
    f = ca.Function("R", [s], [rotation_matrix(s[0], s[1], s[2])])
    assert np.allclose(np.asarray(f([phi, theta, psi])), oracle, atol=1e-12)
    assert np.allclose(down_in_body(phi, theta), oracle.T @ [0.0, 0.0, 1.0], atol=1e-12)


def test_body_to_ned_broadcasts_over_arrays():
    R = body_to_ned(ANGLES[:, 0], ANGLES[:, 1], ANGLES[:, 2])
    assert R.shape == (len(ANGLES), 3, 3)
    for Ri, (phi, theta, psi) in zip(R, ANGLES, strict=True):
        assert np.allclose(Ri, _scipy(phi, theta, psi), atol=1e-12)


@pytest.mark.parametrize("psi", [-2.5, -0.3, 0.0, 1.0, 3.1])
def test_yaw_rotations_match_scipy_and_invert_each_other(psi):
    Rz = Rotation.from_euler("z", psi).as_matrix()
    assert np.allclose(rot_z(psi), Rz, atol=1e-12)
    v = np.array([0.7, -1.3])
    assert np.allclose(yaw_to_ned(psi, *v), Rz[0:2, 0:2] @ v, atol=1e-12)
    assert np.allclose(ned_to_yaw(psi, *v), Rz[0:2, 0:2].T @ v, atol=1e-12)
    assert np.allclose(ned_to_yaw(psi, *yaw_to_ned(psi, *v)), v, atol=1e-12)


def test_skew_is_the_cross_product_for_arrays_and_casadi():
    from wievle_ocp.models.rotations import skew

    a, b = RNG.normal(size=(6, 3)), RNG.normal(size=3)
    assert np.allclose(np.einsum("nij,j->ni", skew(a), b), np.cross(a, b), atol=1e-12)
    assert np.allclose(skew(a[0]) @ b, np.cross(a[0], b), atol=1e-12)
    s = ca.SX.sym("a", 3)
    f = ca.Function("S", [s], [skew(s)])
    assert np.allclose(np.asarray(f(a[0])) @ b, np.cross(a[0], b), atol=1e-12)
