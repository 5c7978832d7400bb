"""Multiple-shooting least-squares estimation of vehicle parameters from flight logs.

Problem (weighted output-error least squares, direct multiple shooting, Bock & Plitt
1984): each log segment (:func:`wievle_ocp.identification.logs.segments`) is cut into shooting
intervals of ``steps_per_interval`` log samples; the state at the start of every interval
is a decision variable s_j, and inside an interval the model
(:func:`wievle_ocp.identification.model.state_derivative`) is integrated over each log sample
by RK4 steps of at most :data:`~wievle_ocp.identification.model.MAX_STEP_S`
(:func:`~wievle_ocp.identification.model.sample_step_function`; one step at 100 Hz, 50 at
2 Hz), so that the integration is stable and accurate whatever the log's rate, with the
logged thrust target held over the sample (zero-order hold, as the harness and an
autopilot apply it). With theta the fitted parameters (scaled by their preset
magnitude)::

    min  1/2 sum_k (y_k - C s(t_k))^T W (y_k - C s(t_k)) + 1/2 |(theta - theta_0) / sigma_p|^2
    s.t. Phi(s_j, u_j, theta) - s_{j+1} = 0  (continuity)   theta_low <= theta <= theta_high

W = diag(1 / sigma^2) from the sensor specs
(:class:`wievle_ocp.identification.logs.MeasurementNoise`),
missing samples weigh zero. The weak prior (sigma_p = ``prior_sigma`` x the parameter's
scale) only keeps a direction the data cannot see at the preset's value; it is left out of
the information matrix below. Solved with IPOPT (CasADi ``nlpsol("ipopt")``, exact
Hessian).

Uncertainty: the Gauss-Newton (Fisher) information of the data, F = J^T W J with J the
sensitivity of the residuals to (theta, the initial state of every segment) (Bard 1974,
Nonlinear Parameter Estimation, ch. 7; Ljung 1999, System Identification, 2nd ed., sec. 9.3:
with Gaussian noise of known covariance the estimate's asymptotic covariance is
(J^T W J)^-1). J is built by forward sensitivity through the shooting intervals; the
segments' initial states are nuisance parameters, removed by the Schur complement, so
Cov(theta) = (F_tt - F_tx F_xx^-1 F_xt)^-1 and the 95 % interval is theta +- 1.96 sigma.
Identifiability: the eigenvectors of the information in scaled units D F D (D = diag of the
scales) whose 1-sigma relative uncertainty 1 / sqrt(lambda) exceeds
``unidentifiable_rel_sigma`` are the directions the data cannot see; the parameters with a
component of at least ``participation`` in such a direction are named unidentifiable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from wievle_ocp.identification.flight_log import CHANNELS, FlightLog
from wievle_ocp.identification.logs import SURFACE_MARGIN_M, segments
from wievle_ocp.identification.model import (
    N_STATE,
    FitParameter,
    SymbolicVehicle,
    sample_step_function,
    substeps,
)
from wievle_ocp.models.output_layer import thrust_curve
from wievle_ocp.models.params import VehicleParams
from wievle_ocp.models.validation import InputError

N_Y = len(CHANNELS)
Z95 = 1.959963984540054


class IdentificationError(InputError):
    """Logs the estimation cannot use (no usable segment), or a model that diverges on
    them; the message says which and why."""


@dataclass(frozen=True)
class IdentifySettings:
    """Settings of the estimation.

    Attributes
    ----------
    steps_per_interval : int
        Log samples per shooting interval.
    prior_sigma : float
        Prior standard deviation of each parameter, in units of its scale.
    max_iter : int
        IPOPT iteration limit.
    tol : float
        IPOPT convergence tolerance.
    unidentifiable_rel_sigma : float
        A direction whose 1-sigma relative uncertainty exceeds this is unidentifiable.
    participation : float
        Smallest |component| of such a direction that names a parameter.
    """

    steps_per_interval: int = 5
    prior_sigma: float = 10.0
    max_iter: int = 300
    tol: float = 1e-8
    unidentifiable_rel_sigma: float = 0.5
    participation: float = 0.3


@dataclass(frozen=True)
class Estimate:
    """Result of :func:`identify`.

    Attributes
    ----------
    fit : tuple of FitParameter
    value : (p,) array
        Estimates [SI].
    covariance : (p, p) array
        Gauss-Newton covariance [SI].
    unidentifiable : tuple of str
        Names of the parameters in near-singular directions.
    directions : tuple of dict
        Each near-singular direction: ``rel_sigma`` and ``components`` {name: weight}.
    cost : float
        Final weighted sum of squared residuals (without the prior).
    n_residuals : int
        Number of weighted measurements.
    segments : int
        Log segments used.
    solver_status : str
        IPOPT's return status.
    """

    fit: tuple[FitParameter, ...]
    value: np.ndarray
    covariance: np.ndarray
    unidentifiable: tuple[str, ...]
    directions: tuple[dict, ...]
    cost: float
    n_residuals: int
    segments: int
    solver_status: str

    @property
    def sigma(self) -> np.ndarray:
        """Standard deviations [SI]."""
        return np.sqrt(np.maximum(np.diag(self.covariance), 0.0))

    @property
    def correlation(self) -> np.ndarray:
        """Correlation matrix of the estimates."""
        s = self.sigma
        with np.errstate(invalid="ignore", divide="ignore"):
            corr = self.covariance / np.outer(s, s)
        return np.nan_to_num(corr)


@dataclass(frozen=True)
class _Interval:
    """One shooting interval: its node, the inputs and the measurements of its samples."""

    node: int
    end_node: int
    u: np.ndarray      # (4, M) thrust targets [N]
    h: np.ndarray      # (M,) step lengths [s] (0 for padding)
    y: np.ndarray      # (10, M) measurements of samples node..node+M-1 (0 where missing)
    w: np.ndarray      # (10, M) weights 1/sigma^2 (0 where missing or padding)


def thrust_targets(log: FlightLog, params: VehicleParams) -> np.ndarray:
    """Thrust the thrusters settle to for the logged PWM (n, 4) [N]: the preset's
    thruster curve (models/output_layer.py), all thrusters healthy."""
    return thrust_curve(params).thrust(log.pwm)


def _intervals(log: FlightLog, params: VehicleParams, sigma: np.ndarray, M: int,
               first_node: int) -> tuple[list[_Interval], list[tuple[int, int]],
                                         list[tuple[int, np.ndarray, np.ndarray]],
                                         list[np.ndarray]]:
    """The intervals of one log, the node ranges of its segments, the measurement of each
    segment's last node and the node initial guesses."""
    target = thrust_targets(log, params)
    weight = 1.0 / sigma**2
    out, seg_nodes, last, guess = [], [], [], []
    node = first_node
    for a, b in segments(log, params.hull.radius_m):
        starts = list(range(a, b - 1, M))
        seg_nodes.append((node, node + len(starts)))
        for k, s in enumerate(starts):
            e = min(s + M, b - 1)
            n_steps = e - s
            u = np.zeros((4, M))
            h = np.zeros(M)
            y = np.zeros((N_Y, M))
            w = np.zeros((N_Y, M))
            u[:, :n_steps] = target[s:e].T
            h[:n_steps] = np.diff(log.t[s:e + 1])
            meas = log.y[s:e]
            ok = np.isfinite(meas)
            y[:, :n_steps] = np.where(ok, meas, 0.0).T
            w[:, :n_steps] = (ok * weight).T
            out.append(_Interval(node + k, node + k + 1, u, h, y, w))
            guess.append(_guess(log, target, s))
        end = b - 1
        meas = log.y[end]
        ok = np.isfinite(meas)
        last.append((node + len(starts), np.where(ok, meas, 0.0), ok * weight))
        guess.append(_guess(log, target, end))
        node += len(starts) + 1
    return out, seg_nodes, last, guess


def _guess(log: FlightLog, target: np.ndarray, k: int) -> np.ndarray:
    """Initial state at sample k: the measurements (nearest finite sample per channel)
    and the thrust target of the previous sample."""
    y = np.empty(N_Y)
    for c in range(N_Y):
        finite = np.flatnonzero(np.isfinite(log.y[:, c]))
        y[c] = log.y[finite[np.argmin(np.abs(finite - k))], c] if finite.size else 0.0
    return np.r_[y, target[max(k - 1, 0)]]


def _interval_function(step: ca.Function, M: int, n_theta: int, inline: bool) -> ca.Function:
    """Phi(s0, U, H, theta) -> states at the M + 1 instants of one interval (14, M + 1):
    ``step`` inlined into one SX expression, or called M times (MX)."""
    sym = ca.SX if inline else ca.MX
    s0 = sym.sym("s0", N_STATE)
    U = sym.sym("U", 4, M)
    H = sym.sym("H", 1, M)
    theta = sym.sym("theta", n_theta)
    cols = [s0]
    for m in range(M):
        cols.append(step(cols[-1], U[:, m], H[0, m], theta))
    return ca.Function("Phi", [s0, U, H, theta], [ca.horzcat(*cols)])


def identify(logs: list[FlightLog], noise: list[np.ndarray], params: VehicleParams,
             fit: tuple[FitParameter, ...],
             settings: IdentifySettings = IdentifySettings()) -> Estimate:
    """Estimate the parameters ``fit`` of ``params`` from the logs.

    Parameters
    ----------
    logs : list of FlightLog
    noise : list of (10,) arrays
        Measurement noise sigma per channel of each log (SI).
    params : VehicleParams
        The preset: the model, the starting point and every parameter not fitted.
    fit : tuple of FitParameter
        From :func:`wievle_ocp.identification.model.parse_fit`.
    settings : IdentifySettings

    Returns
    -------
    Estimate

    Raises
    ------
    IdentificationError
        No usable segment in the logs, or the model's states are not finite at the
        estimate (a diverging trajectory).
    """
    M = settings.steps_per_interval
    n_p = len(fit)
    intervals, seg_nodes, last, guess = _assemble(logs, noise, params, M)
    phi = _shooting(params, fit, M, intervals)
    n_int, n_nodes = len(intervals), len(guess)
    scale = np.array([p.scale for p in fit])
    th0 = np.array([p.initial for p in fit]) / scale

    X = ca.MX.sym("X", N_STATE, n_nodes)
    ths = ca.MX.sym("th", n_p)
    th_si = ths * ca.DM(scale)
    U = np.hstack([iv.u for iv in intervals])
    H = np.hstack([iv.h for iv in intervals])[None, :]
    Y = np.hstack([iv.y for iv in intervals])
    sqrt_w = np.sqrt(np.hstack([iv.w for iv in intervals]))
    starts = [iv.node for iv in intervals]
    ends = [iv.end_node for iv in intervals]
    states = phi.map(n_int, "thread", 2)(X[:, starts], U, H, ca.repmat(th_si, 1, n_int))
    # columns m of each interval block of M + 1: the M measured instants, then the end
    meas_cols = [j * (M + 1) + m for j in range(n_int) for m in range(M)]
    end_cols = [j * (M + 1) + M for j in range(n_int)]
    res = (ca.DM(Y) - states[0:N_Y, meas_cols]) * ca.DM(sqrt_w)
    last_nodes = [n for n, _, _ in last]
    y_last = np.column_stack([y for _, y, _ in last])
    sw_last = np.sqrt(np.column_stack([w for _, _, w in last]))
    res_last = (ca.DM(y_last) - X[0:N_Y, last_nodes]) * ca.DM(sw_last)
    data_cost = 0.5 * (ca.sumsqr(res) + ca.sumsqr(res_last))
    prior = 0.5 * ca.sumsqr((ths - ca.DM(th0)) / settings.prior_sigma)
    gap = states[:, end_cols] - X[:, ends]
    w = ca.veccat(X, ths)
    nlp = {"x": w, "f": data_cost + prior, "g": ca.vec(gap)}
    solver = ca.nlpsol("ident", "ipopt", nlp, {
        "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
        "ipopt.max_iter": settings.max_iter, "ipopt.tol": settings.tol})
    lbw = np.r_[np.full(N_STATE * n_nodes, -np.inf), [p.low for p in fit] / scale]
    ubw = np.r_[np.full(N_STATE * n_nodes, np.inf), [p.high for p in fit] / scale]
    w0 = np.r_[np.column_stack(guess).ravel(order="F"), th0]
    sol = solver(x0=w0, lbx=lbw, ubx=ubw, lbg=0.0, ubg=0.0)
    status = solver.stats()["return_status"]
    w_opt = np.asarray(sol["x"]).ravel()
    X_opt = w_opt[:N_STATE * n_nodes].reshape((N_STATE, n_nodes), order="F")
    value = w_opt[N_STATE * n_nodes:] * scale
    cost = float(ca.Function("c", [w], [data_cost])(w_opt)) * 2.0

    info = _information(phi, intervals, seg_nodes, last, X_opt, value, n_p)
    cov, unident, directions = covariance(info, fit, settings)
    n_res = int(np.count_nonzero(sqrt_w) + np.count_nonzero(sw_last))
    return Estimate(fit, value, cov, unident, directions, cost, n_res, len(seg_nodes),
                    status)


def _shooting(params: VehicleParams, fit: tuple[FitParameter, ...], M: int,
              intervals: list[_Interval]) -> ca.Function:
    """The interval map Phi of M log samples with the fitted parameters as its last input,
    each sample sub-stepped for the longest sample interval of ``intervals``."""
    theta = ca.SX.sym("theta", len(fit))
    n_sub = substeps(max(float(iv.h.max()) for iv in intervals))
    step = sample_step_function(SymbolicVehicle(params, fit, theta), len(fit), theta, n_sub)
    # one RK4 step per sample: inlined, the fastest to evaluate; sub-stepped samples stay
    # calls (M x 50 steps inlined at 2 Hz took CasADi ~20 s to build the Hessian)
    return _interval_function(step, M, len(fit), inline=n_sub == 1)


def _assemble(logs: list[FlightLog], noise: list[np.ndarray], params: VehicleParams,
              M: int) -> tuple[list[_Interval], list[tuple[int, int]], list, list[np.ndarray]]:
    """The shooting intervals, segment node ranges, last-node measurements and node
    guesses of all logs, nodes numbered across the logs.

    Raises
    ------
    IdentificationError
        No usable segment in the logs.
    """
    intervals, seg_nodes, last, guess = [], [], [], []
    for log, sigma in zip(logs, noise, strict=True):
        iv, sn, la, gu = _intervals(log, params, np.asarray(sigma), M, len(guess))
        intervals += iv
        seg_nodes += sn
        last += la
        guess += gu
    if not intervals:
        raise IdentificationError(
            f"{', '.join(log.source for log in logs)}: no usable segment: every piece is "
            f"shorter than 10 samples or within {SURFACE_MARGIN_M} m of breaking the surface")
    return intervals, seg_nodes, last, guess


def expected_information(logs: list[FlightLog], noise: list[np.ndarray],
                         params: VehicleParams, fit: tuple[FitParameter, ...],
                         settings: IdentifySettings = IdentifySettings()) -> np.ndarray:
    """Fisher information [SI] that noise-free logs would carry about ``fit`` (experiment
    design, :mod:`wievle_ocp.identification.excite`).

    The information :func:`identify` reports, F = J^T W J with the segments' initial states
    eliminated (:func:`_information`), evaluated at the preset's values and at the logged
    states instead of the fitted ones: the shooting nodes are the logged channels with the
    thrust state at the previous sample's target (:func:`_guess`; off by the thrust lag's
    transient, which moves the linearisation point, not the structure). With noise of
    ``noise`` sigma, (F)^-1 is the Cramer-Rao bound of the estimate's covariance (Ljung 1999,
    sec. 9.3; Goodwin & Payne 1977, Dynamic System Identification, ch. 6).

    Raises
    ------
    IdentificationError
        No usable segment in the logs, or the model diverges on them.
    """
    M = settings.steps_per_interval
    intervals, seg_nodes, last, guess = _assemble(logs, noise, params, M)
    return _information(_shooting(params, fit, M, intervals), intervals, seg_nodes, last,
                        np.column_stack(guess), np.array([p.initial for p in fit]), len(fit))


def _information(phi: ca.Function, intervals: list[_Interval],
                 seg_nodes: list[tuple[int, int]], last: list, X: np.ndarray,
                 value: np.ndarray, n_p: int) -> np.ndarray:
    """Fisher information of theta (SI) with the segments' initial states eliminated."""
    s0, U, H, th = (ca.MX.sym("s0", N_STATE), ca.MX.sym("U", *intervals[0].u.shape),
                    ca.MX.sym("H", 1, intervals[0].h.size), ca.MX.sym("th", n_p))
    out = ca.vec(phi(s0, U, H, th))
    jac = ca.Function("sens", [s0, U, H, th], [ca.jacobian(out, s0), ca.jacobian(out, th)])
    M = intervals[0].h.size
    n_int = len(intervals)
    jmap = jac.map(n_int, "thread", 2)
    A, B = jmap(X[:, [iv.node for iv in intervals]], np.hstack([iv.u for iv in intervals]),
                np.hstack([iv.h for iv in intervals])[None, :], np.repeat(value[:, None],
                                                                          n_int, axis=1))
    # horizontally concatenated (rows, n_int * cols) blocks -> (rows, n_int, cols)
    A = np.asarray(A).reshape(N_STATE * (M + 1), n_int, N_STATE)
    B = np.asarray(B).reshape(N_STATE * (M + 1), n_int, n_p)
    _require_finite(A, B, X, value, intervals)
    by_node = {iv.node: j for j, iv in enumerate(intervals)}
    last_by_node = {n: wt for n, _, wt in last}
    info = np.zeros((n_p, n_p))
    # the sensitivities were checked finite; their products along a segment of many
    # intervals can still overflow (a near-unstable trajectory): checked per segment
    with np.errstate(over="ignore", invalid="ignore"):
        for first, end in seg_nodes:
            info += _segment_information(A, B, intervals, by_node, last_by_node, first, end,
                                         M, n_p)
    return 0.5 * (info + info.T)


def _require_finite(A: np.ndarray, B: np.ndarray, X: np.ndarray, value: np.ndarray,
                    intervals: list[_Interval]) -> None:
    """Raise a clear error where the model's states or sensitivities are not finite."""
    if np.all(np.isfinite(X)) and np.all(np.isfinite(A)) and np.all(np.isfinite(B)):
        return
    bad = [j for j in range(len(intervals))
           if not (np.all(np.isfinite(A[:, j])) and np.all(np.isfinite(B[:, j])))]
    where = f"shooting interval {bad[0]} of {len(intervals)}" if bad else "a shooting node"
    raise IdentificationError(
        f"identification: the model diverges at the parameters {np.round(value, 6).tolist()}"
        f" (non-finite states or sensitivities from {where}): the trajectory leaves any "
        "physical range; check the preset, the fitted parameters' bounds and the log")


def _segment_information(A: np.ndarray, B: np.ndarray, intervals: list[_Interval],
                         by_node: dict[int, int], last_by_node: dict[int, np.ndarray],
                         first: int, end: int, M: int, n_p: int) -> np.ndarray:
    """Fisher information of theta from one segment, its initial state eliminated."""
    n_x = N_STATE
    F = np.zeros((n_x + n_p, n_x + n_p))
    S = np.hstack([np.eye(n_x), np.zeros((n_x, n_p))])
    for node in range(first, end):
        j = by_node[node]
        a = A[:, j, :].reshape(M + 1, n_x, n_x)     # rows: instant m, state i
        b = B[:, j, :].reshape(M + 1, n_x, n_p)
        Sm = np.einsum("mik,kl->mil", a, S)
        Sm[:, :, n_x:] += b
        wt = intervals[j].w.T                        # (M, 10)
        Sy = Sm[:M, :N_Y, :]
        F += np.einsum("mil,mi,mik->lk", Sy, wt, Sy)
        S = Sm[M]
    wt = last_by_node[end]
    F += S[:N_Y].T @ (wt[:, None] * S[:N_Y])
    if not np.all(np.isfinite(F)):
        raise IdentificationError(
            f"identification: the Fisher information overflows in the segment of shooting "
            f"nodes {first}..{end}: the states' sensitivities grow without bound along it "
            "(a model that diverges on this log; check the preset and the fitted bounds)")
    Fxx, Fxt, Ftt = F[:n_x, :n_x], F[:n_x, n_x:], F[n_x:, n_x:]
    return Ftt - Fxt.T @ np.linalg.pinv(Fxx, rcond=1e-13) @ Fxt


def covariance(info: np.ndarray, fit: tuple[FitParameter, ...],
               settings: IdentifySettings = IdentifySettings()
               ) -> tuple[np.ndarray, tuple[str, ...], tuple[dict, ...]]:
    """Covariance (J^T W J)^-1 [SI] and the near-singular directions of the information
    ``info`` [SI]: the unidentifiable parameter names and the directions (module
    docstring)."""
    D = np.diag([p.scale for p in fit])
    lam, V = np.linalg.eigh(D @ info @ D)
    floor = max(float(lam.max()), 1.0) * 1e-16
    lam_c = np.maximum(lam, floor)
    cov_scaled = (V / lam_c) @ V.T
    cov = D @ cov_scaled @ D
    names: list[str] = []
    directions = []
    for k in np.argsort(lam):
        rel_sigma = 1.0 / np.sqrt(lam_c[k])
        if rel_sigma <= settings.unidentifiable_rel_sigma:
            continue
        v = V[:, k] / np.max(np.abs(V[:, k])) * np.sign(V[np.argmax(np.abs(V[:, k])), k])
        comps = {p.name: round(float(c), 3) for p, c in zip(fit, v, strict=True)
                 if abs(c) >= settings.participation}
        directions.append({"rel_sigma": float(rel_sigma), "components": comps})
        names += [n for n in comps if n not in names]
    return cov, tuple(names), tuple(directions)


def log_det_criterion(info: np.ndarray, fit: tuple[FitParameter, ...],
                      settings: IdentifySettings = IdentifySettings()) -> float:
    """D-optimality criterion log det(D F D + I / prior_sigma^2) of an information ``info``
    [SI] in scaled units (D = diag of the scales; Goodwin & Payne 1977, sec. 6.4).

    The prior term is the information of the estimator's weak prior: it keeps the
    criterion finite, and comparable between designs, when a direction is not excited.
    """
    D = np.diag([p.scale for p in fit])
    sign, logdet = np.linalg.slogdet(D @ info @ D + np.eye(len(fit)) / settings.prior_sigma**2)
    return float(logdet) if sign > 0 else -math.inf


def replay(log: FlightLog, params: VehicleParams) -> np.ndarray:
    """Free-run prediction of the channels over a log with the given parameters (n, 10).

    Each segment starts from its first measured sample (the thrusts at their target) and
    is integrated sample by sample (sub-stepped as in :func:`identify`) on the logged
    thrust targets, without correction from the measurements; samples outside the
    segments are NaN.
    """
    theta = ca.SX.sym("theta", 0)
    pieces = segments(log, params.hull.radius_m)
    longest = max((float(np.diff(log.t[a:b]).max()) for a, b in pieces), default=0.0)
    step = sample_step_function(SymbolicVehicle(params, (), theta), 0, theta,
                                substeps(longest))
    target = thrust_targets(log, params)
    pred = np.full((len(log.t), N_Y), np.nan)
    for a, b in pieces:
        n = b - a - 1
        run = step.mapaccum("run", n)
        s0 = _guess(log, target, a)
        s0[10:14] = target[a]
        traj = np.asarray(run(s0, target[a:b - 1].T, np.diff(log.t[a:b])[None, :],
                              ca.DM.zeros(0, n)))
        pred[a] = s0[:N_Y]
        pred[a + 1:b] = traj[:N_Y].T
    return pred
