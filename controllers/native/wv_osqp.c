/* The nonlinear MPCs' QP solver part (wv_step.h): the SQP of controllers/nmpc.py (its
 * module docstring has the method). Gauss-Newton SQP on the multiple-shooting QP, one
 * iteration (real-time iteration) or up to WV_MAX_ITER with a line search; each QP on
 * OSQP's embedded code (wv_workspace.h: OSQP's generated memory as one instance per
 * controller, controllers/native.py, instance_workspace).
 */
#include "wv_step.h"

#include "osqp.h"
#include "wv_stages.h"
#include "wv_workspace.h"

#define MAX_HALVINGS 4
#define U0 (WV_N * WV_NX)
#define S0 (WV_N * (WV_NX + NU))

/* The buffers of one step's SQP (the plan's iterate and the QP's data). */
typedef struct {
  double x0[WV_NX], z[WV_NZ], z_ref[WV_NZ], z_lo[WV_NZ], z_hi[WV_NZ], q_extra[WV_NZ];
  double F[WV_N * WV_NX], Ak[WV_N * WV_NX * WV_NX], Bk[WV_N * WV_NX * NU];
  double F0[WV_N * WV_NX], A[WV_N * WV_NX * WV_NX], B[WV_N * WV_NX * NU];
  double cdyn[WV_N * WV_NX], G[WV_N * WV_NS * 3], g[WV_N * WV_NS], xy[WV_N * 2];
  double lo[WV_NROWS], hi[WV_NROWS], d[WV_NZ], rho[WV_NZ], tmp[WV_NZ], q[WV_NZ];
  double Px[WV_NP], Ax[WV_NA], z_new[WV_NZ], y_new[WV_NROWS], trial[WV_NZ], y[WV_NROWS];
  double l_c[WV_NROWS], u_c[WV_NROWS], values[WV_NA];           /* qp_solve, matrix_values */
  double xs[WV_N * WV_NX], mF[WV_N * WV_NX], mrho[WV_NZ], mP[WV_NZ];   /* stages, merit */
  double shifted[WV_NZ];                                          /* discard */
} sqp_buffers;

struct wv_solver {
  wv_osqp_memory *mem;                     /* OSQP's memory, this controller's */
  OSQPSolver *s;
  /* what OSQP holds: the matrices of its last QP (when known), and as generated the
     ADMM step size (adaptive rho changes it) and iteration limit */
  double Ax_last[WV_NA], Px_last[WV_NP], rho_setup;
  int mats_known;
  OSQPInt max_iter_setup;
  /* accepted solution z, y (warm start) and the candidate of this step */
  double z[WV_NZ], y[WV_NROWS];
  int has_y, fresh;
  double cand_z[WV_NZ], cand_y[WV_NROWS];
  int qp_status;                           /* OSQP's status of the last QP */
  double admm_ms_per_iter;                 /* measured (time budget only; 0: unknown) */
  wv_stages *stages;
  sqp_buffers b;
};

/* ------------------------------------------------------------------ the sparse QP (OSQP) */
/* Row bounds from the dynamics constants c (N, nx), soft bounds g and variable bounds. */
static void row_bounds(const double *cdyn, const double *g, const double *z_lo,
                       const double *z_hi, double *lo, double *hi) {
  for (int i = 0; i < WV_R_SOFT; ++i) lo[i] = hi[i] = cdyn[i];
  for (int i = WV_R_SOFT; i < WV_R_RATE; ++i) { lo[i] = g[i - WV_R_SOFT]; hi[i] = INFINITY; }
  for (int i = WV_R_RATE; i < WV_R_BOX; ++i) { lo[i] = -WV_RATE_LIMIT_N; hi[i] = WV_RATE_LIMIT_N; }
  for (int i = 0; i < WV_NZ; ++i) { lo[WV_R_BOX + i] = z_lo[i]; hi[WV_R_BOX + i] = z_hi[i]; }
}

/* Constraint values in OSQP's CSC order: [-1 (head), A_1..A_{N-1}, B_0..B_{N-1}, G, tail]
   permuted (controllers/linear_mpc.py, StageQP.matrix_values). A, B, G row-major; v:
   scratch of WV_NA. */
static void matrix_values(const double *A, const double *B, const double *G, double *v,
                          double *Ax) {
  int p = 0;
  for (int i = 0; i < WV_N * WV_NX; ++i) v[p++] = -1.0;
  for (int i = WV_NX * WV_NX; i < WV_N * WV_NX * WV_NX; ++i) v[p++] = A[i];
  for (int i = 0; i < WV_N * WV_NX * NU; ++i) v[p++] = B[i];
  for (int i = 0; i < WV_N * WV_NS * 3; ++i) v[p++] = G[i];
  for (int i = 0; i < WV_N * WV_NS; ++i) v[p++] = 1.0;
  for (int i = 0; i < WV_N_RATE; ++i) v[p++] = 1.0;
  for (int i = 0; i < WV_N_RATE; ++i) v[p++] = -1.0;
  for (int i = 0; i < WV_NZ; ++i) v[p++] = 1.0;
  for (int i = 0; i < WV_NA; ++i) Ax[i] = v[wv_perm[i]];
}

/* OSQP's solve of the QP it holds; with a time budget, the time per ADMM iteration is
   recorded for the iteration cap of the next QPs. */
static void admm_solve(struct wv_solver *qp) {
  if (!(WV_BUDGET_MS > 0.0)) {
    osqp_solve(qp->s);
    return;
  }
  double tic = now_ms();
  osqp_solve(qp->s);
  if (qp->s->info->iter > 0)
    qp->admm_ms_per_iter = (now_ms() - tic) / (double)qp->s->info->iter;
}

/* OSQP's update of the matrix values (NULL: one it keeps); with WV_TEST_HOOKS,
   c->fail_next_update makes it refuse the next one. */
static OSQPInt mat_update(wievle_ctrl *c, const double *Px, const double *Ax) {
#ifdef WV_TEST_HOOKS
  if (c->fail_next_update) { c->fail_next_update = 0; return 1; }
#endif
  return osqp_update_data_mat(c->qp->s, Px, OSQP_NULL, WV_NP, Ax, OSQP_NULL, WV_NA);
}

/* The QP's data into OSQP: the vectors, and the matrices where they are not those it
   holds. Returns 0 when OSQP refuses them (NaN, l > u: it would then solve the previous
   QP). */
static int qp_load(wievle_ctrl *c, const double *q, const double *lo, const double *hi,
                   const double *Ax, const double *Px) {
  struct wv_solver *qp = c->qp;
  double *l_c = qp->b.l_c, *u_c = qp->b.u_c;
  for (int i = 0; i < WV_NROWS; ++i) {   /* OSQP's infinity, as its Python interface does */
    l_c[i] = fmax(lo[i], -OSQP_INFTY);
    u_c[i] = fmin(hi[i], OSQP_INFTY);
  }
  if (osqp_update_data_vec(qp->s, q, l_c, u_c) != 0) return 0;
  int new_A = !qp->mats_known || memcmp(Ax, qp->Ax_last, sizeof(double) * WV_NA) != 0;
  int new_P = !qp->mats_known || memcmp(Px, qp->Px_last, sizeof(double) * WV_NP) != 0;
  if (!new_A && !new_P) return 1;
  if (!all_finite(Ax, WV_NA) || !all_finite(Px, WV_NP)) return 0;
  /* the record follows what OSQP holds, once it holds it: a refused update may have
     changed part of its data, so after one the next QP sends both matrices */
  qp->mats_known = 0;
  if (mat_update(c, new_P ? Px : OSQP_NULL, new_A ? Ax : OSQP_NULL) != 0) return 0;
  memcpy(qp->Ax_last, Ax, sizeof(double) * WV_NA);
  memcpy(qp->Px_last, Px, sizeof(double) * WV_NP);
  qp->mats_known = 1;
  return 1;
}

/* With a time budget no QP may run far past it, and OSQP's generated code has no time
   limit: its iterations are capped at what the budget leaves, at the measured time per
   iteration. A capped QP ends at OSQP's limit (the SQP keeps its iterate; otherwise the
   step fails), and the budget check then decides whether the step was in time. */
static void cap_iterations(wievle_ctrl *c) {
  struct wv_solver *qp = c->qp;
  qp->s->settings->max_iter = qp->max_iter_setup;
  if (WV_BUDGET_MS > 0.0 && qp->admm_ms_per_iter > 0.0) {
    double left = WV_BUDGET_MS - (now_ms() - c->step_tic);
    double fits = floor(left / qp->admm_ms_per_iter);
    if (fits < (double)qp->max_iter_setup)
      qp->s->settings->max_iter = fits < 1.0 ? 1 : (OSQPInt)fits;
  }
}

/* One QP solve warm-started at (z, y) when there is one; returns 1 on success. */
static int qp_solve(wievle_ctrl *c, const double *q, const double *lo, const double *hi,
                    const double *Ax, const double *Px, const double *z_warm,
                    const double *y_warm, double *z_out, double *y_out, int *iters) {
  struct wv_solver *qp = c->qp;
  OSQPSolver *s = qp->s;
  qp->qp_status = OSQP_UNSOLVED;   /* until OSQP has run on this QP's data */
  memcpy(y_out, s->solution->y, sizeof(double) * WV_NROWS);
  *iters = 0;
  if (!qp_load(c, q, lo, hi, Ax, Px)) return 0;
  if (z_warm != NULL && y_warm != NULL && osqp_warm_start(s, z_warm, y_warm) != 0) return 0;
  cap_iterations(c);
  admm_solve(qp);
  *iters = (int)s->info->iter;
  memcpy(y_out, s->solution->y, sizeof(double) * WV_NROWS);
  int st = (int)s->info->status_val;
  qp->qp_status = st;
  if (st != OSQP_SOLVED && st != OSQP_SOLVED_INACCURATE) return 0;
  if (!all_finite(s->solution->x, WV_NZ)) return 0;
  memcpy(z_out, s->solution->x, sizeof(double) * WV_NZ);
  return 1;
}

/* qp_solve, its time added to the step's QP time and its iterations to the step's. */
static int qp_solve_timed(wievle_ctrl *c, const double *y_warm) {
  sqp_buffers *b = &c->qp->b;
  int iters = 0;
  double tic = now_ms();
  int ok = qp_solve(c, b->q, b->lo, b->hi, b->Ax, b->Px, b->z, y_warm, b->z_new, b->y_new,
                    &iters);
  c->qp_ms += now_ms() - tic;
  c->qp_iterations += iters;
  return ok;
}

/* z = [x_1..x_N, u_0..u_{N-1}, s_1..s_N]: every block moved one stage earlier, the last
   stage repeated (the warm start of the next step). */
static void shift_blocks(const double *z, double *out) {
  const int width[3] = {WV_NX, NU, WV_NS};
  int off = 0;
  for (int b = 0; b < 3; ++b) {
    int w = width[b];
    memcpy(out + off, z + off + w, sizeof(double) * (WV_N - 1) * w);
    memcpy(out + off + (WV_N - 1) * w, z + off + (WV_N - 1) * w, sizeof(double) * w);
    off += WV_N * w;
  }
}

/* ------------------------------------------------------------------ the SQP's pieces */
static void eval_stages(wievle_ctrl *c, int jac, const double *z, double *F, double *A,
                        double *B, double *F0) {
  sqp_buffers *b = &c->qp->b;
  wv_eval_stages(c->qp->stages, &c->work, jac, b->x0, z, c->d_hat, b->xs, F, A, B, F0,
                 &c->model_ms);
}

static void residual(const double *z, const double *z_ref, double ref_yaw, double *rho) {
  for (int i = 0; i < WV_NZ; ++i) rho[i] = z[i] - z_ref[i];
  for (int k = 0; k < WV_N; ++k) {
    int i = k * WV_NX + WV_YAW;
    rho[i] = 2.0 * sin((z[i] - ref_yaw) / 2.0);
  }
}

static void pfull_times(const double *v, double *out) {
  for (int i = 0; i < WV_NZ; ++i) {
    double s = 0.0;
    for (int p = wv_Pf_ptr[i]; p < wv_Pf_ptr[i + 1]; ++p) s += wv_Pf_val[p] * v[wv_Pf_idx[p]];
    out[i] = s;
  }
}

/* L1 merit of z: cost + mu |defects|_1 (Nocedal & Wright 2006, eq. 18.27). */
static double merit(wievle_ctrl *c, const double *z, double ref_yaw, double mu) {
  sqp_buffers *b = &c->qp->b;
  eval_stages(c, 0, z, b->mF, NULL, NULL, NULL);
  residual(z, b->z_ref, ref_yaw, b->mrho);
  pfull_times(b->mrho, b->mP);
  double cost = 0.0, lin = 0.0, defects = 0.0;
  for (int i = 0; i < WV_NZ; ++i) { cost += b->mrho[i] * b->mP[i]; lin += b->q_extra[i] * z[i]; }
  for (int i = 0; i < WV_N * WV_NX; ++i) defects += fabs(b->mF[i] - z[i]);
  return 0.5 * cost + lin + mu * defects;
}

/* The model state (yaw within pi of the reference, velocities within the bounds) and the
   first iterate: the last solution, shifted unless fresh, turned to the state's yaw. */
static void sqp_start(wievle_ctrl *c, const double x[12], const double ref[4]) {
  struct wv_solver *qp = c->qp;
  sqp_buffers *b = &qp->b;
  const int n = WV_NX;
  for (int i = 0; i < n; ++i) b->x0[i] = x[wv_model_states[i]];
  b->x0[WV_YAW] = ref[3] + remainder(b->x0[WV_YAW] - ref[3], TWO_PI);
  for (int i = 0; i < n; ++i) b->x0[i] = clip(b->x0[i], -wv_x_hi[i], wv_x_hi[i]);
  if (qp->fresh) memcpy(b->z, qp->z, sizeof b->z); else shift_blocks(qp->z, b->z);
  double turns = nearbyint((b->x0[WV_YAW] - b->z[WV_YAW]) / TWO_PI);
  if (turns != 0.0)
    for (int k = 0; k < WV_N; ++k) b->z[k * n + WV_YAW] += TWO_PI * turns;
}

/* The cost's reference, the variables' bounds (thrust box with health, rate window) and
   the linear cost term; the iterate brought inside the thrust box. */
static void sqp_bounds(wievle_ctrl *c, const double ref[4]) {
  sqp_buffers *b = &c->qp->b;
  const int n = WV_NX;
  memset(b->z_ref, 0, sizeof b->z_ref);
  for (int k = 0; k < WV_N; ++k) {
    for (int j = 0; j < 3; ++j) b->z_ref[k * n + j] = ref[j];
    for (int j = 0; j < NU; ++j) b->z_ref[U0 + k * NU + j] = c->effort_ref[j];
  }
  double lo_t[NU], hi_t[NU];
  thrust_bounds(c, lo_t, hi_t);
  memcpy(b->z_lo, wv_z_lo, sizeof b->z_lo);
  memcpy(b->z_hi, wv_z_hi, sizeof b->z_hi);
  for (int k = 0; k < WV_N; ++k)
    for (int j = 0; j < NU; ++j) {
      b->z_lo[U0 + k * NU + j] = lo_t[j];
      b->z_hi[U0 + k * NU + j] = hi_t[j];
    }
  if (WV_RATE_LIMIT_N > 0.0)
    for (int j = 0; j < NU; ++j) rate_window(c->t_prev[j], &b->z_lo[U0 + j], &b->z_hi[U0 + j]);
  /* the iterates start inside the thrust box (a health change moves it): a line-search
     step from the start then stays inside it too, so any accepted iterate is a plan */
  for (int i = U0; i < S0; ++i) b->z[i] = clip(b->z[i], b->z_lo[i], b->z_hi[i]);
  memcpy(b->q_extra, wv_q_extra, sizeof b->q_extra);
  /* with the effort residual centred on T_ref, this centres the rate term on T_prev */
  for (int j = 0; j < NU; ++j)
    b->q_extra[U0 + j] -= 2.0 * WV_RATE_WEIGHT * (c->t_prev[j] - c->effort_ref[j]);
  if (WV_STATIC_ROWS) wv_soft_rows(b->xy, b->G, b->g);   /* xy unused without blocks */
}

/* The constraints of the QP at the iterate: the shooting map's linearisation (column j of
   stage k's block is row k n + j of CasADi's column-major output) and the soft rows. */
static void qp_constraints(wievle_ctrl *c) {
  sqp_buffers *b = &c->qp->b;
  const int n = WV_NX;
  eval_stages(c, 1, b->z, b->F, b->Ak, b->Bk, b->F0);
  for (int k = 0; k < WV_N; ++k)
    for (int i = 0; i < n; ++i) {
      for (int j = 0; j < n; ++j) b->A[(k * n + i) * n + j] = b->Ak[(k * n + j) * n + i];
      for (int j = 0; j < NU; ++j) b->B[(k * n + i) * NU + j] = b->Bk[(k * NU + j) * n + i];
    }
  for (int i = 0; i < WV_N * n; ++i) b->cdyn[i] = -b->F0[i];
  for (int i = 0; i < n; ++i) {
    double s = 0.0;
    for (int j = 0; j < n; ++j) s += b->A[i * n + j] * b->x0[j];
    b->cdyn[i] -= s;
  }
  if (!WV_STATIC_ROWS) {
    for (int k = 0; k < WV_N; ++k) { b->xy[2 * k] = b->z[k * n]; b->xy[2 * k + 1] = b->z[k * n + 1]; }
    wv_soft_rows(b->xy, b->G, b->g);
  }
  row_bounds(b->cdyn, b->g, b->z_lo, b->z_hi, b->lo, b->hi);
  matrix_values(b->A, b->B, b->G, b->values, b->Ax);
}

/* The Gauss-Newton model of the cost at the iterate: residual rho, its Jacobian
   D = diag(d); P's values and q. */
static void qp_cost(wievle_ctrl *c, double ref_yaw) {
  sqp_buffers *b = &c->qp->b;
  residual(b->z, b->z_ref, ref_yaw, b->rho);
  for (int i = 0; i < WV_NZ; ++i) b->d[i] = 1.0;
  for (int k = 0; k < WV_N; ++k) {
    int i = k * WV_NX + WV_YAW;
    b->d[i] = cos((b->z[i] - ref_yaw) / 2.0);
  }
  for (int p = 0; p < WV_NP; ++p) b->Px[p] = wv_P_base[p] * b->d[wv_P_rows[p]] * b->d[wv_P_cols[p]];
  for (int i = 0; i < WV_NZ; ++i) b->tmp[i] = b->rho[i] - b->d[i] * b->z[i];
  pfull_times(b->tmp, b->q);
  for (int i = 0; i < WV_NZ; ++i) b->q[i] = b->d[i] * b->q[i] + b->q_extra[i];
}

/* The QP of this SQP iteration, warm-started with y when have_y; returns 1 with its
   solution in z_new, y_new. */
static int qp_iteration(wievle_ctrl *c, int have_y) {
  struct wv_solver *qp = c->qp;
  sqp_buffers *b = &qp->b;
  int ok = qp_solve_timed(c, have_y ? b->y : NULL);
  if (ok || (qp->qp_status != OSQP_PRIMAL_INFEASIBLE &&
             qp->qp_status != OSQP_PRIMAL_INFEASIBLE_INACCURATE)) return ok;
  /* The velocity bounds made it infeasible: a thrust box a weak or dead thruster
     shrinks leaves a wrench the model linearised at rest (no drag slope there)
     integrates past them. Solve without them, then bring the predicted velocities
     back inside (the next linearisation must stay in RK4's stable region). */
  for (int i = 0; i < U0; ++i) { b->lo[WV_R_BOX + i] = -INFINITY; b->hi[WV_R_BOX + i] = INFINITY; }
  ok = qp_solve_timed(c, NULL);
  if (ok)
    for (int i = 0; i < U0; ++i)
      b->z_new[i] = clip(b->z_new[i], -wv_x_hi[i % WV_NX], wv_x_hi[i % WV_NX]);
  return ok;
}

/* Backtracking on the L1 merit function (nmpc.py, module docstring, item 4) from z towards
   the QP's z_new; returns 1 when the step was within the tolerances (converged). */
static int line_search(wievle_ctrl *c, double ref_yaw) {
  sqp_buffers *b = &c->qp->b;
  double ymax = 0.0;
  for (int i = 0; i < WV_N * WV_NX; ++i) ymax = fmax(ymax, fabs(b->y[i]));
  double mu = 1.1 * ymax + 1.0;
  double phi0 = merit(c, b->z, ref_yaw, mu), alpha = 1.0;
  int accepted = 0;
  for (int h = 0; h < MAX_HALVINGS; ++h) {
    for (int i = 0; i < WV_NZ; ++i) b->trial[i] = b->z[i] + alpha * (b->z_new[i] - b->z[i]);
    if (merit(c, b->trial, ref_yaw, mu) < phi0) { accepted = 1; break; }
    alpha *= 0.5;
  }
  if (!accepted)
    for (int i = 0; i < WV_NZ; ++i) b->trial[i] = b->z[i] + alpha * (b->z_new[i] - b->z[i]);
  double du = 0.0, dx = 0.0;
  for (int i = 0; i < U0; ++i) dx = fmax(dx, fabs(b->z_new[i] - b->z[i]));
  for (int i = U0; i < S0; ++i) du = fmax(du, fabs(b->z_new[i] - b->z[i]));
  memcpy(b->z, b->trial, sizeof b->z);
  return du < WV_TOL_THRUST && dx < WV_TOL_STATE;
}

/* ------------------------------------------------------------------ the solver interface */
int wv_solve(wievle_ctrl *c, const double x[12], const double ref[4], int *status) {
  struct wv_solver *qp = c->qp;
  sqp_buffers *b = &qp->b;
  sqp_start(c, x, ref);
  sqp_bounds(c, ref);
  double tic = now_ms();
  int have_y = qp->has_y, converged = 0, iters = 0;
  memcpy(b->y, qp->y, sizeof b->y);
  c->qp_iterations = 0;
  const int n_iter = WV_REAL_TIME ? 1 : WV_MAX_ITER;
  for (int it = 0; it < n_iter; ++it) {
    ++iters;
    qp_constraints(c);
    qp_cost(c, ref[3]);
    int ok = qp_iteration(c, have_y);
    /* A later QP that runs into OSQP's iteration limit (at a tight tolerance) ends the
       solve where a spent SQP iteration limit would: the iterate so far, inside the thrust
       box (line-search steps from a start inside it), is the plan ("maxiter"). Any other
       failure (data OSQP refuses, infeasibility, non-finite values) fails the step. */
    if (!ok && !WV_REAL_TIME && it > 0 && qp->qp_status == OSQP_MAX_ITER_REACHED) break;
    if (!ok) {   /* the caller's fallback sets the status */
      c->has_cand = 0;
      c->iterations = iters;
      return 0;
    }
    memcpy(b->y, b->y_new, sizeof b->y);
    have_y = 1;
    if (WV_REAL_TIME) {   /* the full step, once */
      memcpy(b->z, b->z_new, sizeof b->z);
      break;
    }
    if (line_search(c, ref[3])) { converged = 1; break; }
    if (now_ms() - tic > WV_ITERATE_BUDGET_MS) break;
  }
  memcpy(qp->cand_z, b->z, sizeof b->z);
  memcpy(qp->cand_y, b->y, sizeof b->y);
  memcpy(c->cand_u, b->z + U0, sizeof c->cand_u);
  c->has_cand = 1;
  c->iterations = iters;
  *status = WV_REAL_TIME ? WIEVLE_STATUS_RT
                         : (converged ? WIEVLE_STATUS_OK : WIEVLE_STATUS_MAXITER);
  return 1;
}

void wv_commit(wievle_ctrl *c) {
  struct wv_solver *qp = c->qp;
  memcpy(qp->z, qp->cand_z, sizeof qp->z);
  memcpy(qp->y, qp->cand_y, sizeof qp->y);
  qp->has_y = 1;
  qp->fresh = 0;
}

void wv_discard(wievle_ctrl *c) {
  /* keep the last accepted solution; the next call shifts it once more */
  struct wv_solver *qp = c->qp;
  if (qp->fresh) return;
  shift_blocks(qp->z, qp->b.shifted);
  memcpy(qp->z, qp->b.shifted, sizeof qp->z);
}

void wv_reset_solver(wievle_ctrl *c, const double x0[12]) {
  struct wv_solver *qp = c->qp;
  for (int k = 0; k < WV_N; ++k) {
    for (int i = 0; i < WV_NX; ++i) qp->z[k * WV_NX + i] = x0[wv_model_states[i]];
    for (int j = 0; j < NU; ++j) qp->z[U0 + k * NU + j] = c->hover[j];
  }
  for (int i = S0; i < WV_NZ; ++i) qp->z[i] = 0.0;
  qp->has_y = 0;
  qp->fresh = 1;
  /* OSQP's adaptive rho carries over from the previous run's QPs (a QP of more than
     adaptive_rho_interval ADMM iterations changes it): set it back, so that a reset
     controller computes what a new one computes */
  if (qp->s->settings->rho != qp->rho_setup) osqp_update_rho(qp->s, qp->rho_setup);
  osqp_cold_start(qp->s);
}

void wv_solver_work_need(casadi_int sz[4]) {
  casadi_int a, r, i, w;
  wv_F_jac_work(&a, &r, &i, &w);
  wv_work_need(a, r, i, w, sz);
  wv_F_val_work(&a, &r, &i, &w);
  wv_work_need(a, r, i, w, sz);
}

int wv_solver_new(wievle_ctrl *c) {
  struct wv_solver *qp = (struct wv_solver *)calloc(1, sizeof *qp);
  c->qp = qp;
  if (qp == NULL) return 0;
  qp->mem = wv_osqp_new();
  qp->stages = wv_stages_new();
  if (qp->mem == NULL || qp->stages == NULL) return 0;
  qp->s = wv_osqp_solver(qp->mem);
  /* what OSQP holds, as generated: the set-up QP's matrices (wv_data.c has their values) */
  memcpy(qp->Ax_last, wv_Ax_setup, sizeof qp->Ax_last);
  memcpy(qp->Px_last, wv_Px_setup, sizeof qp->Px_last);
  qp->mats_known = 1;
  qp->rho_setup = qp->s->settings->rho;
  qp->max_iter_setup = qp->s->settings->max_iter;
  if (WV_BUDGET_MS > 0.0) {
    /* the time per ADMM iteration, so that the first step's QPs are capped too: the
       set-up QP for fewer iterations than adaptive rho waits for (the reset that follows
       cold-starts the solver, so nothing of it remains) */
    qp->s->settings->max_iter = 20;
    admm_solve(qp);
    qp->s->settings->max_iter = qp->max_iter_setup;
  }
  return 1;
}

void wv_solver_free(wievle_ctrl *c) {
  struct wv_solver *qp = c->qp;
  if (qp == NULL) return;
  wv_stages_free(qp->stages);
  wv_osqp_free(qp->mem);
  free(qp);
  c->qp = NULL;
}
