"""Linearisation of the CasADi model at a trim point.

x_dot ~= A (x - x0) + B (T - T0), with A = df/dx and B = df/dT from CasADi's automatic
differentiation, for the 6-DOF (12 states) or 4-DOF (8 states) model. Available as a
python-control ``StateSpace`` and discretised with a zero-order hold.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import control
import numpy as np
from scipy.linalg import expm

from wievle_ocp.models.dynamics import (
    DOF4_IN_DOF6,
    STATE_NAMES_4DOF,
    STATE_NAMES_6DOF,
    state_derivative,
)
from wievle_ocp.models.params import VehicleParams

INPUT_NAMES = ("T1", "T2", "T3", "T4")


@dataclass(frozen=True)
class LinearModel:
    """Continuous linear model about an operating point.

    Attributes
    ----------
    A : (n, n) array
    B : (n, 4) array
        Per newton of thrust.
    x0 : (n,) array
        Operating state.
    u0 : (4,) array
        Operating thrust [N].
    state_names : tuple of str
    """

    A: np.ndarray
    B: np.ndarray
    x0: np.ndarray
    u0: np.ndarray
    state_names: tuple[str, ...]

    @property
    def n_states(self) -> int:
        """Number of states."""
        return self.A.shape[0]

    def to_statespace(self) -> control.StateSpace:
        """python-control StateSpace with full-state output (C = I, D = 0)."""
        n = self.n_states
        return control.ss(self.A, self.B, np.eye(n), np.zeros((n, 4)),
                          states=list(self.state_names), inputs=list(INPUT_NAMES),
                          outputs=list(self.state_names))

    def discretise(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Zero-order-hold discretisation (Ad, Bd) for sample time dt [s].

        Exact for piecewise-constant thrust: the matrix exponential of
        [[A, B], [0, 0]] dt (Van Loan 1978).
        """
        if not dt > 0.0:
            raise ValueError(f"dt: must be > 0 s, got {dt}")
        n = self.n_states
        block = np.zeros((n + 4, n + 4))
        block[:n, :n] = self.A
        block[:n, n:] = self.B
        phi = expm(block * dt)
        return phi[:n, :n], phi[:n, n:]


def linearise(params: VehicleParams, x0: np.ndarray, u0: np.ndarray, dof: int = 6
              ) -> LinearModel:
    """Jacobians of the nonlinear model at an operating point (usually a trim).

    Parameters
    ----------
    params : VehicleParams
    x0 : (12,) array
        6-DOF operating state, e.g. ``trim(...).x``; the 4-DOF model takes its
        x, y, z, psi, u, v, w, r entries.
    u0 : (4,) array
        Operating thrust [N], e.g. ``trim(...).thrust``.
    dof : {6, 4}

    Returns
    -------
    LinearModel
    """
    x0 = np.asarray(x0, dtype=float)
    u0 = np.asarray(u0, dtype=float)
    if x0.shape != (12,) or u0.shape != (4,):
        raise ValueError(f"x0, u0: expected shapes (12,) and (4,), got {x0.shape}, {u0.shape}")
    if dof == 6:
        n, names = 12, STATE_NAMES_6DOF
    elif dof == 4:
        n, names, x0 = 8, STATE_NAMES_4DOF, x0[list(DOF4_IN_DOF6)]
    else:
        raise ValueError(f"dof: must be 6 or 4, got {dof!r}")
    x = ca.SX.sym("x", n)
    thrust = ca.SX.sym("T", 4)
    f = state_derivative(params, x, thrust, ca.DM.zeros(3), dof)
    jac = ca.Function("linearisation", [x, thrust], [ca.jacobian(f, x), ca.jacobian(f, thrust)])
    A, B = (np.asarray(m) for m in jac(x0, u0))
    return LinearModel(A=A, B=B, x0=x0.copy(), u0=u0.copy(), state_names=tuple(names))
