"""Controllability, observability and actuator-authority analysis of a linear model.

- Kalman rank: singular values of [B, AB, ..., A^(n-1) B] computed on a time-scaled model
  (A -> A / a, B -> B / a with a = ||A||, which leaves the rank unchanged but keeps the
  powers of A within floating point), rank = count of singular values above
  ``RANK_RTOL`` times the largest.
- PBH test: for each distinct eigenvalue lambda, rank [lambda I - A, B] < n means the mode is
  uncontrollable; the left null vectors name it in states.
- Finite-horizon Gramian W(T) = int_0^T e^(A t) B B^T e^(A^T t) dt by Van Loan's
  matrix-exponential method; reaching x_f from 0 in T seconds costs at least
  x_f^T W(T)^-1 x_f [N^2 s] of thrust energy.
- Observability: the same tests on (A^T, C^T) for a set of sensors' output rows (the IMU's
  from the model here, the others given by the caller).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.linalg import expm, null_space

from wievle_ocp.models.dynamics import specific_force
from wievle_ocp.models.linearise import LinearModel
from wievle_ocp.models.params import VehicleParams

RANK_RTOL = 1e-9
# Eigenvalues closer than this (relative to ||A||) are one mode; real parts within it of
# zero are marginal.
EIG_RTOL = 1e-7

_AXIS_OF_STATE = {"x": "surge", "u": "surge", "y": "sway", "v": "sway", "z": "heave",
                  "w": "heave", "phi": "roll", "p": "roll", "theta": "pitch", "q": "pitch",
                  "psi": "yaw", "r": "yaw"}
_AXES = ("surge", "sway", "heave", "roll", "pitch", "yaw")


@dataclass(frozen=True)
class Mode:
    """One distinct eigenvalue of A and what the PBH test says of it.

    Attributes
    ----------
    eigenvalue : complex
    multiplicity : int
        Algebraic multiplicity.
    states : tuple of str
        States that dominate the mode (components >= 30 % of the largest).
    label : str
        Name of the mode ("roll pendulum", "heave integrator", ...).
    controllable : bool
    uncontrollable_dim : int
        Dimension of the PBH left null space (0 when controllable).
    stability : str
        "asymptotically stable", "marginally stable" or "unstable".
    """

    eigenvalue: complex
    multiplicity: int
    states: tuple[str, ...]
    label: str
    controllable: bool
    uncontrollable_dim: int
    stability: str


@dataclass(frozen=True)
class ControllabilityReport:
    """Kalman rank, PBH modes and the controllable subspace.

    Attributes
    ----------
    n_states, rank : int
    singular_values : (n,) array
        Of the time-scaled Kalman matrix.
    modes : tuple of Mode
    controllable_subspace : (n, rank) array
        Orthonormal basis, rows in ``state_names`` order.
    stabilisable : bool
        No uncontrollable mode is unstable (stable in Lyapunov's sense).
    strictly_stabilisable : bool
        Every uncontrollable mode is asymptotically stable (the textbook linear definition).
    """

    n_states: int
    rank: int
    singular_values: np.ndarray
    modes: tuple[Mode, ...]
    controllable_subspace: np.ndarray
    state_names: tuple[str, ...]
    stabilisable: bool
    strictly_stabilisable: bool

    @property
    def uncontrollable_modes(self) -> list[Mode]:
        """Modes the thrusters cannot move."""
        return [m for m in self.modes if not m.controllable]

    def uncontrollable_states(self) -> list[str]:
        """States with a component outside the controllable subspace (> 1e-6)."""
        proj = np.eye(self.n_states) - self.controllable_subspace @ self.controllable_subspace.T
        return [n for n, v in zip(self.state_names, np.linalg.norm(proj, axis=0), strict=True)
                if v > 1e-6]


def _stability(lam: complex, scale: float) -> str:
    if lam.real < -EIG_RTOL * scale:
        return "asymptotically stable"
    if lam.real > EIG_RTOL * scale:
        return "unstable"
    return "marginally stable"


def _dominant(vectors: np.ndarray, names: tuple[str, ...]) -> tuple[str, ...]:
    weight = np.linalg.norm(np.atleast_2d(vectors.T).T, axis=1)
    if weight.max() == 0.0:
        return ()
    return tuple(n for n, w in zip(names, weight, strict=True) if w >= 0.3 * weight.max())


def _label(states: tuple[str, ...], lam: complex, scale: float) -> str:
    """Name a mode by its axes and its kind, e.g. "roll/pitch pendulum"."""
    axes = {_AXIS_OF_STATE[s] for s in states}
    name = "/".join(a for a in _AXES if a in axes) or "?"
    if abs(lam) <= EIG_RTOL * scale:
        kind = "integrator"
    elif abs(lam.imag) > EIG_RTOL * scale:
        kind = "pendulum" if axes <= {"roll", "pitch"} else "oscillation"
    else:
        kind = "damping" if lam.real < 0 else "divergence"
    return f"{name} {kind}"


def _distinct_eigenvalues(A: np.ndarray, scale: float) -> list[tuple[complex, int]]:
    out: list[tuple[complex, int]] = []
    for lam in np.linalg.eigvals(A):
        for i, (mu, k) in enumerate(out):
            if abs(lam - mu) <= 1e-5 * scale:
                out[i] = (mu, k + 1)
                break
        else:
            out.append((complex(lam), 1))
    return out


def _rank(M: np.ndarray) -> tuple[int, np.ndarray]:
    sv = np.linalg.svd(M, compute_uv=False)
    return int(np.sum(sv > RANK_RTOL * sv[0])) if sv.size and sv[0] > 0 else 0, sv


def _kalman(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    scale = max(np.linalg.norm(A, 2), 1e-12)
    As, Bs = A / scale, B / max(np.linalg.norm(B, 2), 1e-300)
    blocks, block = [], Bs
    for _ in range(A.shape[0]):
        blocks.append(block)
        block = As @ block
    return np.hstack(blocks)


def controllability(model: LinearModel) -> ControllabilityReport:
    """Kalman rank and PBH test of a linear model (see the module docstring)."""
    return _structure(model.A, model.B, model.state_names)


def _structure(A: np.ndarray, B: np.ndarray, names: tuple[str, ...]) -> ControllabilityReport:
    n = A.shape[0]
    scale = max(np.linalg.norm(A, 2), 1.0)
    K = _kalman(A, B)
    rank, sv = _rank(K)
    U = np.linalg.svd(K)[0]
    basis = U[:, :rank]
    modes = []
    for lam, mult in _distinct_eigenvalues(A, scale):
        pencil = np.hstack([lam * np.eye(n) - A, B / max(np.linalg.norm(B, 2), 1e-300)])
        left = null_space(pencil.conj().T, rcond=1e-8)
        right = null_space(lam * np.eye(n) - A, rcond=1e-8)
        uncontrollable = left.shape[1] > 0
        # Name an uncontrollable mode by the directions the inputs cannot reach (left null
        # vectors); a controllable one by its eigenvectors.
        states = _dominant(left if uncontrollable else right, names)
        modes.append(Mode(eigenvalue=lam, multiplicity=mult, states=states,
                          label=_label(states, lam, scale), controllable=not uncontrollable,
                          uncontrollable_dim=left.shape[1],
                          stability=_stability(lam, scale)))
    unc = [m for m in modes if not m.controllable]
    return ControllabilityReport(
        n_states=n, rank=rank, singular_values=sv, modes=tuple(modes),
        controllable_subspace=basis, state_names=names,
        stabilisable=all(m.stability != "unstable" for m in unc),
        strictly_stabilisable=all(m.stability == "asymptotically stable" for m in unc),
    )


# --------------------------------------------------------------------------- Gramian

@dataclass(frozen=True)
class GramianReport:
    """Finite-horizon controllability Gramian.

    Attributes
    ----------
    horizon_s : float
    singular_values : (n,) array
        Eigenvalues of W(T), descending [state unit^2 per (N^2 s)].
    condition_number : float
        Largest over smallest non-zero singular value (on the controllable subspace).
    hardest_direction : (n,) array
        Unit state direction of the smallest non-zero singular value.
    hardest_energy_n2s : float
        Least thrust energy int |T|^2 dt [N^2 s] to move a unit step along it.
    unit_step_energy_n2s : dict
        The same for a unit step in each single state (inf if unreachable).
    """

    horizon_s: float
    singular_values: np.ndarray
    condition_number: float
    hardest_direction: np.ndarray
    hardest_energy_n2s: float
    unit_step_energy_n2s: dict[str, float]


def gramian(model: LinearModel, horizon_s: float = 5.0) -> GramianReport:
    """Finite-horizon controllability Gramian (Van Loan 1978) and its minimum energies."""
    if not horizon_s > 0.0:
        raise ValueError(f"horizon_s: must be > 0 s, got {horizon_s}")
    A, B = model.A, model.B
    n = A.shape[0]
    block = np.zeros((2 * n, 2 * n))
    block[:n, :n] = -A
    block[:n, n:] = B @ B.T
    block[n:, n:] = A.T
    phi = expm(block * horizon_s)
    W = phi[n:, n:].T @ phi[:n, n:]
    W = 0.5 * (W + W.T)
    eigval, eigvec = np.linalg.eigh(W)
    order = np.argsort(eigval)[::-1]
    eigval, eigvec = eigval[order], eigvec[:, order]
    nonzero = eigval > RANK_RTOL * eigval[0]
    k = int(np.nonzero(nonzero)[0][-1])
    W_pinv = (eigvec[:, nonzero] / eigval[nonzero]) @ eigvec[:, nonzero].T
    reach = eigvec[:, nonzero] @ eigvec[:, nonzero].T
    unit = {}
    for i, name in enumerate(model.state_names):
        e = np.zeros(n)
        e[i] = 1.0
        reachable = np.linalg.norm(reach @ e - e) < 1e-6
        unit[name] = float(e @ W_pinv @ e) if reachable else float("inf")
    return GramianReport(
        horizon_s=horizon_s, singular_values=eigval,
        condition_number=float(eigval[0] / eigval[k]), hardest_direction=eigvec[:, k],
        hardest_energy_n2s=float(1.0 / eigval[k]), unit_step_energy_n2s=unit,
    )


# --------------------------------------------------------------------------- observability

def imu_output_matrix(params: VehicleParams, model: LinearModel) -> np.ndarray:
    """Linearised output rows (6, 12) of the IMU on a 6-DOF model: gyro [p, q, r] and
    accelerometer specific force f = nu1_dot + omega x nu1 - R^T g (NED gravity), so the
    accelerometer sees the tilt through gravity."""
    if model.n_states != 12:
        raise ValueError("model: sensor models need the 6-DOF linearisation (12 states)")
    x = ca.SX.sym("x", 12)
    thrust = ca.SX.sym("T", 4)
    f_b = specific_force(params, x, thrust, ca.DM.zeros(3))
    C = ca.Function("imu_output_jacobian", [x, thrust],
                    [ca.jacobian(ca.vertcat(x[9:12], f_b), x)])
    return np.asarray(C(model.x0, model.u0))


@dataclass(frozen=True)
class ObservabilityReport:
    """Observability of one set of sensors.

    Attributes
    ----------
    sensors : tuple of str
    n_outputs : int
        Rows of the output matrix C (all the sensors' rows).
    rank : int
        Of the observability matrix.
    n_states : int
    unobservable_states : tuple of str
    """

    sensors: tuple[str, ...]
    n_outputs: int
    rank: int
    n_states: int
    unobservable_states: tuple[str, ...]


def observability(model: LinearModel, outputs: Mapping[str, np.ndarray]
                  ) -> ObservabilityReport:
    """Rank of the observability matrix of a set of sensors and the states outside the
    observable subspace (the controllability tests on (A^T, C^T)).

    Parameters
    ----------
    model : LinearModel
    outputs : mapping
        Sensor name -> its rows (k, n) of the linearised output matrix C on the model's
        state (:func:`imu_output_matrix` for the IMU; the aiding sensors' rows come from
        their definitions in ``wievle_ocp.estimation.aiding``, which the controllability study
        passes in: this layer knows no sensor).

    Raises
    ------
    ValueError
        A sensor's rows are not (k, n) with k >= 1.
    """
    n = model.n_states
    rows = []
    for name, C_s in outputs.items():
        C_s = np.atleast_2d(np.asarray(C_s, dtype=float))
        if C_s.ndim != 2 or C_s.shape[1] != n or C_s.shape[0] < 1:
            raise ValueError(f"outputs[{name!r}]: expected rows of {n} columns, got shape "
                             f"{np.shape(C_s)}")
        rows.append(C_s)
    if not rows:
        raise ValueError("outputs: no sensor")
    C = np.vstack(rows)
    dual = _structure(model.A.T, C.T, model.state_names)
    return ObservabilityReport(sensors=tuple(outputs), n_outputs=C.shape[0], rank=dual.rank,
                               n_states=dual.n_states,
                               unobservable_states=tuple(dual.uncontrollable_states()))
