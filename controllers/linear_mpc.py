"""Linear MPC (``mpc-linear``) and the sparse QP the MPCs share.

Both MPCs pose, per iteration, the same sparse multiple-shooting QP (Rawlings, Mayne &
Diehl 2017, ch. 8.8) in the stacked variables z = [x_1..x_N, u_0..u_{N-1}, s_1..s_N]::

    min  1/2 z^T P z + q^T z
    s.t. -x_{k+1} + A_k x_k + B_k u_k = c_k          (x_0 given: A_0 x_0 is in c_0)
         G_k x_{k+1} + s_{k+1} >= g_k                (soft depth and wall rows, s >= 0)
         -rate <= u_k - u_{k-1} <= rate              (only with a rate limit)
         z_lo <= z <= z_hi                           (thrust box, slack >= 0, ...)

:class:`StageQP` holds its sparsity pattern and constant data. The nonlinear MPCs' step
fills in the values and solves it with OSQP in C (:mod:`wievle_ocp.controllers.native`,
``wv_osqp.c``), passing OSQP only vectors, plus the values of P and A when they change
(their sparsity is fixed, so the KKT pattern is too).

``mpc-linear`` predicts with the zero-order-hold discretisation of the 4-DOF hover
linearisation (:mod:`wievle_ocp.models.linearise`). Its state is the error in the current-yaw frame
(thesis eq. 39 style): e = [R(psi)^T (p - p_ref) horizontally, z - z_ref, wrap(psi - psi_ref),
u, v, w, r], so the yaw-0 linearisation holds at any heading and the matrices, P and q are
constant. Its prediction is therefore time-invariant, and its step solves the QP condensed
(:mod:`wievle_ocp.controllers.condensing`: the states eliminated, a dense QP in the inputs and
slacks with a constant Hessian) with DAQP, a dense active-set solver warm-started with the last
working set: a step forms only the gradient, the bounds and the soft rows. Walls are
half-planes in the earth frame; in the rotated error coordinates their rows are
(R^T n) . e_xy >= ..., so with walls or blocks the soft rows change every step too.

Failure handling is shared by every MPC (:class:`wievle_ocp.controllers.horizon.HorizonController`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import scipy.sparse as sp
from scipy.linalg import solve_discrete_are

from wievle_ocp.controllers.condensing import condense
from wievle_ocp.controllers.horizon import N_THRUST, HorizonController
from wievle_ocp.controllers.mpc_config import MPCConfig, load_mpc_config
from wievle_ocp.controllers.native import NativeProblem, OSQPProblem, merge_data
from wievle_ocp.models.dynamics import DOF4_IN_DOF6
from wievle_ocp.models.environment import Environment
from wievle_ocp.models.linearise import linearise
from wievle_ocp.models.params import VehicleParams
from wievle_ocp.models.rotations import ned_to_yaw, wrap_angle
from wievle_ocp.models.trim import HOVER_DEPTH_M, trim


def error_state(x: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """4-DOF error in the current-yaw frame (thesis eq. 39 style) from the 6-DOF state.

    Returns [R(psi)^T (p - p_ref)_xy, z - z_ref, wrap(psi - psi_ref), u, v, w, r] [SI].
    """
    x4 = x[list(DOF4_IN_DOF6)]
    ex, ey = ned_to_yaw(float(x4[3]), x4[0] - reference[0], x4[1] - reference[1])
    return np.r_[ex, ey, x4[2] - reference[2], wrap_angle(float(x4[3] - reference[3])),
                 x4[4:8]]


@dataclass(frozen=True)
class QPLayout:
    """Where each stage's variables sit in z = [x_1..x_N, u_0..u_{N-1}, s_1..s_N].

    Attributes
    ----------
    n, m, ns, N : int
        States, inputs, soft rows per stage, horizon.
    """

    n: int
    m: int
    ns: int
    N: int

    @property
    def u0(self) -> int:
        """Offset of u_0."""
        return self.N * self.n

    @property
    def s0(self) -> int:
        """Offset of s_1."""
        return self.N * (self.n + self.m)

    @property
    def nz(self) -> int:
        """Number of variables."""
        return self.N * (self.n + self.m + self.ns)

    def split(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Views (N, n), (N, m), (N, ns) of the states x_1..x_N, inputs and slacks."""
        return (z[:self.u0].reshape(self.N, self.n), z[self.u0:self.s0].reshape(self.N, self.m),
                z[self.s0:].reshape(self.N, self.ns))

    def join(self, X: np.ndarray, U: np.ndarray, S: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`split`."""
        return np.r_[X.ravel(), U.ravel(), S.ravel()]


@dataclass(frozen=True)
class SoftRows:
    """Soft constraint rows G x_pos + s >= g of all stages (x_pos = [x, y, z] [m]).

    Attributes
    ----------
    G : (N, ns, 3) array
    g : (N, ns) array
    """

    G: np.ndarray
    g: np.ndarray


def soft_rows(env: Environment, xy: np.ndarray, depth_min: float, margin: float,
              kappa: float) -> SoftRows:
    """Depth, wall and block rows in earth coordinates, blocks linearised at ``xy``.

    Rows: z >= depth_min, -z >= -depth_max, n . (p - p_0) >= margin per wall, and per block
    a smooth maximum of its face distances f_i = n_i . p - c_i, h = logsumexp(kappa f) /
    kappa >= margin + log(4) / kappa (h exceeds max f by at most log(4)/kappa, so the true
    maximum keeps the margin), linearised: h(xy_k) + grad h . (p - xy_k).

    Parameters
    ----------
    xy : (N, 2) array
        Horizontal positions of the stages where the block rows are linearised [m].
    depth_min, margin : float
        [m].
    kappa : float
        Smooth-max sharpness [1/m].
    """
    N = xy.shape[0]
    rows_G, rows_g = [np.tile([0.0, 0.0, 1.0], (N, 1)), np.tile([0.0, 0.0, -1.0], (N, 1))], [
        np.full(N, depth_min), np.full(N, -env.depth_max_m)]
    for wall in env.walls:
        nrm = np.asarray(wall.normal)
        rows_G.append(np.tile([nrm[0], nrm[1], 0.0], (N, 1)))
        rows_g.append(np.full(N, margin + nrm @ np.asarray(wall.point)))
    for box in env.boxes:
        normals = np.array([f[0] for f in box.faces()])          # (4, 2)
        offsets = np.array([f[1] for f in box.faces()])          # (4,)
        a = kappa * (xy @ normals.T - offsets)                    # (N, 4)
        a_max = a.max(axis=1, keepdims=True)
        e = np.exp(a - a_max)
        h = (a_max[:, 0] + np.log(e.sum(axis=1))) / kappa
        grad = (e / e.sum(axis=1, keepdims=True)) @ normals       # (N, 2)
        rows_G.append(np.c_[grad, np.zeros(N)])
        rows_g.append(margin + math.log(4.0) / kappa - h + np.sum(grad * xy, axis=1))
    return SoftRows(G=np.stack(rows_G, axis=1), g=np.stack(rows_g, axis=1))


def n_soft(env: Environment) -> int:
    """Soft rows per stage: two depth rows, one per wall and one per block."""
    return 2 + len(env.walls) + len(env.boxes)


class StageQP:
    """The sparse MPC QP of the module docstring: its pattern and constant data.

    Parameters
    ----------
    layout : QPLayout
    stage_weight : (n,) array
        Diagonal Hessian of the cost on x_1..x_{N-1} (OSQP's 1/2 z'Pz convention).
    terminal_weight : (n, n) array
        Hessian of the cost on x_N.
    input_weight : float
        Hessian diagonal on every u_k.
    rate_weight : float
        Hessian of the rate cost: 1/2 rate_weight |u_k - u_{k-1}|^2 (and |u_0 - u_prev|^2,
        whose linear part the caller adds to q).
    slack_weight : float
        Hessian diagonal on the slacks.
    pos_cols : tuple of 3 int
        State indices of x, y, z (the soft rows act on them).
    rate_limit : bool
        Add the rows -rate <= u_k - u_{k-1} <= rate (k >= 1).
    eps : float
        OSQP absolute and relative tolerance.
    max_iter : int
        OSQP iteration limit.
    """

    def __init__(self, layout: QPLayout, stage_weight: np.ndarray, terminal_weight: np.ndarray,
                 input_weight: float, rate_weight: float, slack_weight: float,
                 pos_cols: tuple[int, int, int], rate_limit: bool, eps: float, max_iter: int
                 ) -> None:
        self.layout = L = layout
        n, m, ns, N = L.n, L.m, L.ns, L.N
        # --- Hessian: diagonal stages, dense terminal block, banded rate cost.
        P = sp.lil_matrix((L.nz, L.nz))
        for k in range(N - 1):
            P[k * n:(k + 1) * n, k * n:(k + 1) * n] = np.diag(stage_weight)
        P[(N - 1) * n:N * n, (N - 1) * n:N * n] = terminal_weight
        for k in range(N):
            i = L.u0 + k * m
            P[i:i + m, i:i + m] = (input_weight + rate_weight * (2.0 if k < N - 1 else 1.0)
                                   ) * np.eye(m)
            if k > 0:
                P[i - m:i, i:i + m] = -rate_weight * np.eye(m)
                P[i:i + m, i - m:i] = -rate_weight * np.eye(m)
        P[L.s0:, L.s0:] = slack_weight * sp.eye(N * ns)
        self.P_full = P.tocsr()
        P_upper = sp.triu(P, format="csc")
        P_upper.sort_indices()
        self._P_rows = P_upper.indices.copy()
        self._P_cols = np.repeat(np.arange(L.nz), np.diff(P_upper.indptr))
        self._P_base = P_upper.data.copy()
        # --- Constraint pattern, entries in the order of :meth:`matrix_values`.
        rows: list[np.ndarray] = []
        cols: list[np.ndarray] = []
        ii, jj = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
        iu, ju = np.meshgrid(np.arange(n), np.arange(m), indexing="ij")
        k_idx = np.arange(N)
        rows.append((k_idx[:, None] * n + np.arange(n)).ravel())              # -x_{k+1}
        cols.append((k_idx[:, None] * n + np.arange(n)).ravel())
        for k in range(1, N):                                                 # A_k x_k
            rows.append((k * n + ii).ravel())
            cols.append(((k - 1) * n + jj).ravel())
        for k in range(N):                                                    # B_k u_k
            rows.append((k * n + iu).ravel())
            cols.append((L.u0 + k * m + ju).ravel())
        r_soft = N * n
        ig, jg = np.meshgrid(np.arange(ns), np.arange(3), indexing="ij")
        for k in range(N):                                                    # G_k x_{k+1}
            rows.append((r_soft + k * ns + ig).ravel())
            cols.append((k * n + np.asarray(pos_cols)[jg]).ravel())
        rows.append(r_soft + np.arange(N * ns))                               # + s_{k+1}
        cols.append(L.s0 + np.arange(N * ns))
        r_rate = r_soft + N * ns
        n_rate = (N - 1) * m if rate_limit else 0
        if n_rate:
            rows += [r_rate + np.arange(n_rate)] * 2
            cols += [L.u0 + m + np.arange(n_rate), L.u0 + np.arange(n_rate)]
        r_box = r_rate + n_rate
        rows.append(r_box + np.arange(L.nz))
        cols.append(np.arange(L.nz))
        rows_a, cols_a = np.concatenate(rows), np.concatenate(cols)
        self.n_rows = r_box + L.nz
        self._row_split = (r_soft, r_rate, r_box)
        self._perm = np.lexsort((rows_a, cols_a))    # entry order -> CSC order
        self._const_head = -np.ones(N * n)
        self._const_tail = np.r_[np.ones(N * ns), np.ones(n_rate), -np.ones(n_rate),
                                 np.ones(L.nz)]
        self._shape = (self.n_rows, L.nz)
        self._rows_a, self._cols_a = rows_a, cols_a
        self._n_rate = n_rate
        self._eps, self._max_iter = eps, max_iter

    def matrix_values(self, A: np.ndarray, B: np.ndarray, G: np.ndarray) -> np.ndarray:
        """Constraint values in OSQP's CSC order for A_k (N, n, n), B_k (N, n, m), G (N, ns, 3).

        A_0 is not used (x_0 is data).
        """
        v = np.concatenate([self._const_head, A[1:].ravel(), B.ravel(), G.ravel(),
                            self._const_tail])
        return v[self._perm]

    def hessian_values(self, d: np.ndarray) -> np.ndarray:
        """Upper-triangular values of D P D for a diagonal scaling d (nz,) (CSC order)."""
        return self._P_base * d[self._P_rows] * d[self._P_cols]

    def bounds(self, c: np.ndarray, g: np.ndarray, rate: float, z_lo: np.ndarray,
               z_hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Row bounds (l, u) from the dynamics constants c (N, n), soft bounds g (N, ns),
        the rate limit [N] and the variable bounds."""
        r_soft, r_rate, r_box = self._row_split
        lo, hi = np.empty(self.n_rows), np.empty(self.n_rows)
        lo[:r_soft] = hi[:r_soft] = c.ravel()
        lo[r_soft:r_rate] = g.ravel()
        hi[r_soft:r_rate] = np.inf
        lo[r_rate:r_box] = -rate
        hi[r_rate:r_box] = rate
        lo[r_box:], hi[r_box:] = z_lo, z_hi
        return lo, hi

    def osqp_problem(self, q: np.ndarray, lo: np.ndarray, hi: np.ndarray, Ax: np.ndarray,
                     Px: np.ndarray, scaling: int = 10) -> OSQPProblem:
        """The QP with these values, as OSQP is set up with it (the initial data), with
        ``scaling`` Ruiz iterations (OSQP's default 10)."""
        A = sp.csc_matrix((Ax, (self._rows_a[self._perm], self._cols_a[self._perm])),
                          shape=self._shape)
        P = sp.csc_matrix((Px, (self._P_rows, self._P_cols)),
                          shape=(self.layout.nz, self.layout.nz))
        return OSQPProblem(P, q, A, lo, hi, self._eps, self._max_iter, scaling)

    def native_data(self) -> tuple[dict[str, int | float], dict[str, tuple[str, np.ndarray]]]:
        """Sizes and pattern arrays of the QP for the C step (``wv_data.h``)."""
        L = self.layout
        r_soft, r_rate, r_box = self._row_split
        P = self.P_full.tocsr()
        P.sort_indices()
        defines: dict[str, int | float] = {
            "WV_N": L.N, "WV_NX": L.n, "WV_NS": L.ns, "WV_NZ": L.nz, "WV_NROWS": self.n_rows,
            "WV_NA": self._perm.size, "WV_NP": self._P_base.size, "WV_R_SOFT": r_soft,
            "WV_R_RATE": r_rate, "WV_R_BOX": r_box, "WV_N_RATE": self._n_rate}
        arrays = {"wv_perm": ("int", self._perm), "wv_P_base": ("double", self._P_base),
                  "wv_P_rows": ("int", self._P_rows), "wv_P_cols": ("int", self._P_cols),
                  "wv_Pf_ptr": ("int", P.indptr), "wv_Pf_idx": ("int", P.indices),
                  "wv_Pf_val": ("double", P.data)}
        return defines, arrays


#: DAQP's iteration limit for mpc-linear's condensed QP (a step at the limit falls back; the
#: warm-started QP of pose-fig35 needs a few, a cold one tens: docs/mpc.md).
DAQP_ITER_LIMIT = 1000

#: How far inside the allowed depths a target outside them is placed [m] (wievle_ctrl.c,
#: govern: the vehicle then rests off the soft limit instead of on its kink).
REF_DEPTH_MARGIN_M = 0.05


def environment_data(env: Environment, depth_min: float, margin: float
                     ) -> tuple[dict[str, int | float], dict[str, tuple[str, np.ndarray]]]:
    """Depth limits, walls and blocks of the soft rows (:func:`soft_rows`) for the C step."""
    faces = [box.faces() for box in env.boxes]
    defines: dict[str, int | float] = {
        "WV_DEPTH_MIN": depth_min, "WV_DEPTH_MAX": env.depth_max_m, "WV_MARGIN": margin,
        "WV_REF_DEPTH_MARGIN": REF_DEPTH_MARGIN_M,
        "WV_NWALLS": len(env.walls), "WV_NBOXES": len(env.boxes),
        "WV_STATIC_ROWS": int(not env.boxes)}
    arrays = {
        "wv_wall_normal": ("double", np.array([w.normal for w in env.walls], dtype=float)),
        "wv_wall_point": ("double", np.array([w.point for w in env.walls], dtype=float)),
        "wv_box_normal": ("double", np.array([[f[0] for f in fs] for fs in faces])),
        "wv_box_offset": ("double", np.array([[f[1] for f in fs] for fs in faces]))}
    return defines, arrays


@lru_cache(maxsize=32)
def hover_model(params: VehicleParams, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """ZOH discretisation (Ad, Bd) of the 4-DOF linearisation at hover (yaw 0).

    Computed once per process for each vehicle and step; the arrays are read-only.
    """
    point = trim(params, HOVER_DEPTH_M).require()
    return _read_only(*linearise(params, point.x, point.thrust, 4).discretise(dt))


@lru_cache(maxsize=32)
def riccati_terminal(params: VehicleParams, config: MPCConfig) -> np.ndarray:
    """Terminal weight on the 4-DOF error: the discrete Riccati solution P at hover.

    With the unconstrained LQR as the terminal control law, x^T P x is its cost-to-go,
    the standard choice for stability (Rawlings, Mayne & Diehl 2017, sec. 2.5). Computed
    once per process for each vehicle and settings; the array is read-only.
    """
    Ad, Bd = hover_model(params, config.dt_s)
    Q = np.diag([*config.q_position, config.q_yaw, *config.q_velocity])
    P = solve_discrete_are(Ad, Bd, Q, config.r_effort * np.eye(N_THRUST))
    return _read_only(config.terminal_scale * 0.5 * (P + P.T))[0]


def _read_only(*arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    for a in arrays:
        a.setflags(write=False)
    return arrays


class LinearMPC(HorizonController):
    """``mpc-linear``: linear MPC on the hover linearisation, condensed QP on DAQP.

    Cost (the 1/2 of OSQP absorbed: weights double)::

        sum_{k=1}^{N-1} |e_k|^2_Q + |e_N|^2_P + sum_k r |u_k - u_ref|^2 + r_rate |du_k|^2
        + sum_k l1 s_k + l2 |s_k|^2,   u = T - T_hover, e as in the module docstring,

    with e_{k+1} = A e_k + B u_k + E d_hat and u_ref = T_ref - T_hover, the thrust that cancels
    the disturbance estimate (:mod:`wievle_ocp.controllers.disturbance`; zero with the observer
    off). The step runs in C (``wievle_ctrl.c``, with the QP of ``wv_daqp.c``).

    Parameters
    ----------
    params : VehicleParams
    config : MPCConfig, optional
        Default: ``controllers/mpc/<preset>.toml``.
    environment : Environment, optional
        Depth limits, walls, blocks (scenario ``[constraints]``).
    """

    def __init__(self, params: VehicleParams, config: MPCConfig | None = None,
                 environment: Environment | None = None) -> None:
        super().__init__(params, config or load_mpc_config(params.name))
        cfg = self.config
        self.name = "mpc-linear"
        self.env = environment or Environment()
        self.layout = QPLayout(8, N_THRUST, n_soft(self.env), cfg.horizon)
        self._Ad, self._Bd = hover_model(params, cfg.dt_s)
        # ZOH of a body force: the thrust input's discretisation is linear in B, so
        # E = B_d B4^-1 (B4 is square and invertible for the WIEVLE's four thrusters).
        self._Ed = self._Bd @ np.linalg.inv(self._B4)
        stage = 2.0 * np.array([*cfg.q_position, cfg.q_yaw, *cfg.q_velocity])
        self.qp = StageQP(self.layout, stage, 2.0 * riccati_terminal(params, cfg),
                          2.0 * cfg.r_effort, 2.0 * cfg.r_rate, 2.0 * cfg.slack_l2, (0, 1, 2),
                          cfg.rate_limit_n > 0, cfg.osqp_eps, cfg.osqp_max_iter)
        self._margin = params.hull.radius_m + cfg.wall_margin_m
        self._depth_min = max(self.env.depth_min_m, cfg.depth_min_m)
        self._start()

    def _problem(self) -> NativeProblem:
        """The C step's data: the condensed QP's constant parts
        (:mod:`wievle_ocp.controllers.condensing`)."""
        cfg, L = self.config, self.layout
        P = self.qp.P_full
        dense = condense(P, L.u0, L.s0, self._Ad, self._Bd, self._Ed, L.N, (0, 1, 2))
        n_rate = (L.N - 1) * L.m if cfg.rate_limit_n > 0 else 0
        nw = L.N * (L.m + L.ns)
        own = ({"WV_LINEAR": 1, "WV_N": L.N, "WV_NS": L.ns, "WV_N_RATE": n_rate, "WV_NW": nw,
                "WV_NGEN": L.N * L.ns + n_rate, "WV_QP_ITER_LIMIT": DAQP_ITER_LIMIT},
               {"wv_H": ("double", dense.H), "wv_f_e0": ("double", dense.f_e0),
                "wv_f_d": ("double", dense.f_d), "wv_pos_e0": ("double", dense.pos_e0),
                "wv_pos_u": ("double", dense.pos_u), "wv_pos_d": ("double", dense.pos_d)})
        defines, arrays = merge_data(self._common_data(),
                                     environment_data(self.env, self._depth_min, self._margin),
                                     own)
        return NativeProblem(defines, arrays, self._model_code("mpc-linear"), None,
                             f"mpc-linear for the {self.params.name!r} vehicle")
