"""Condensing of the linear MPC's QP: the states eliminated, a dense QP in the inputs and slacks.

For the time-invariant prediction ``x_{k+1} = A x_k + B u_k + E d`` (k = 0..N-1, x_0 = e_0
given) the stacked states X = [x_1; ...; x_N] are an affine function of the inputs
U = [u_0; ...; u_{N-1}]::

    X = Phi e_0 + Gamma U + Psi d,   Phi_k = A^{k+1},  Gamma_{k,j} = A^{k-j} B (j <= k),
                                     Psi_k = sum_{i=0}^{k} A^i E

(Borrelli, Bemporad & Morari 2017, sec. 8.2, "batch approach"). Substituted into the cost
1/2 z'Pz + q'z of :class:`wievle_ocp.controllers.linear_mpc.StageQP` (z = [X, U, S]) this leaves, in
w = [U, S],

    1/2 w' H w + f' w,   H = blkdiag(Gamma' P_xx Gamma + P_uu, P_ss),
    f_U = Gamma' P_xx (Phi e_0 + Psi d) + q_U,   f_S = q_S,

plus a constant; a soft row ``G p_k + s >= g`` on the position p_k of x_k becomes
``G Gamma^p_k U + s >= g - G (Phi^p_k e_0 + Psi^p_k d)``. It is the same QP as the sparse
one, solved exactly: the constant parts (H, the maps of e_0 and d into f and into the
positions) are computed here once, the C step (``wv_daqp.c``) evaluates the rest each
step and solves it with DAQP (:file:`controllers/native/daqp/README.md`), a dense
dual active-set solver warm-started with the previous step's working set.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp


@dataclass(frozen=True)
class CondensedQP:
    """The constant data of the condensed QP (module docstring).

    Attributes
    ----------
    H : (nw, nw) array
        Hessian in w = [U, S] (OSQP's 1/2 convention, as the sparse QP's P).
    f_e0 : (N m, n) array
        Gamma' P_xx Phi: the gradient in U per unit of e_0.
    f_d : (N m, nd) array
        Gamma' P_xx Psi: the gradient in U per unit of d.
    pos_e0 : (N, 3, n) array
        Phi's position rows per stage (the predicted p_k per unit of e_0).
    pos_u : (N, 3, N m) array
        Gamma's position rows per stage.
    pos_d : (N, 3, nd) array
        Psi's position rows per stage.
    """

    H: np.ndarray
    f_e0: np.ndarray
    f_d: np.ndarray
    pos_e0: np.ndarray
    pos_u: np.ndarray
    pos_d: np.ndarray


def prediction_matrices(A: np.ndarray, B: np.ndarray, E: np.ndarray, N: int
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Phi (N n, n), Gamma (N n, N m) and Psi (N n, nd) of X = Phi e_0 + Gamma U + Psi d."""
    n, m = B.shape
    nd = E.shape[1]
    Phi = np.zeros((N * n, n))
    Gamma = np.zeros((N * n, N * m))
    Psi = np.zeros((N * n, nd))
    power = np.eye(n)           # A^k
    psi = np.zeros((n, nd))     # sum_{i<k} A^i E
    for k in range(N):
        psi = psi + power @ E
        power_B = power @ B
        for j in range(N - k):  # Gamma_{k+j, j} = A^k B
            Gamma[(k + j) * n:(k + j + 1) * n, j * m:(j + 1) * m] = power_B
        power = A @ power
        Phi[k * n:(k + 1) * n] = power
        Psi[k * n:(k + 1) * n] = psi
    return Phi, Gamma, Psi


def condense(P: sp.spmatrix, u0: int, s0: int, A: np.ndarray, B: np.ndarray, E: np.ndarray,
             N: int, pos_cols: tuple[int, int, int]) -> CondensedQP:
    """The condensed QP of a stage QP with Hessian ``P`` on z = [X, U, S] (blocks at 0,
    ``u0``, ``s0``) and the prediction (A, B, E) over N steps.

    Raises
    ------
    ValueError
        If P couples the states with the inputs or slacks (the batch form above assumes
        it does not), or H is not positive definite (DAQP needs a strictly convex QP: the
        effort and slack weights must be positive).
    """
    P = sp.csr_matrix(P)
    Pd = P.toarray()
    Pxx, Puu, Pss = Pd[:u0, :u0], Pd[u0:s0, u0:s0], Pd[s0:, s0:]
    if np.any(Pd[:u0, u0:]) or np.any(Pd[u0:s0, s0:]):
        raise ValueError("condense: the cost couples states, inputs and slacks")
    Phi, Gamma, Psi = prediction_matrices(A, B, E, N)
    H = np.zeros((Pd.shape[0] - u0, Pd.shape[0] - u0))
    nu = s0 - u0
    H[:nu, :nu] = Gamma.T @ Pxx @ Gamma + Puu
    H[nu:, nu:] = Pss
    H = 0.5 * (H + H.T)
    if np.linalg.eigvalsh(H).min() <= 0.0:
        raise ValueError("condense: the condensed Hessian is not positive definite "
                         "(r_effort and slack_l2 must be positive)")
    n = A.shape[0]
    rows = np.array([[k * n + c for c in pos_cols] for k in range(N)])   # (N, 3)
    return CondensedQP(H=H, f_e0=Gamma.T @ Pxx @ Phi, f_d=Gamma.T @ Pxx @ Psi,
                       pos_e0=Phi[rows], pos_u=Gamma[rows], pos_d=Psi[rows])
