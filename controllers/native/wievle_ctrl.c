/* The WIEVLE MPC step in C: see wievle_ctrl.h for the API and
 * controllers/linear_mpc.py, controllers/nmpc.py (wievle-ocp) for the formulation.
 *
 * wv_data.h (generated per controller) fixes the problem: sizes, weights, bounds, the
 * constraint pattern, walls and blocks. wv_model.h (CasADi code generation) holds the
 * shooting map and its Jacobians (nonlinear MPC) and the observer's one-step prediction.
 * The QP solver: the nonlinear MPCs' sparse QP on OSQP (wv_workspace.h, OSQP's code
 * generation, embedded mode 2); the linear MPC's condensed QP on DAQP (daqp/, vendored;
 * controllers/condensing.py has its formulation).
 */
#define _POSIX_C_SOURCE 200112L
#include "wievle_ctrl.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "wv_data.h"
#include "wv_model.h"
#if WV_LINEAR
#include "daqp/include/api.h"
#include "daqp/include/daqp.h"
#include "daqp/include/utils.h"   /* daqp_update_ldp */
#else
#include "osqp.h"
#include "wv_workspace.h"
#endif
/* Threads that evaluate the shooting map's Jacobians, each on its share of the stages.
   The stages are independent, so the results do not depend on the count. The Python
   build sets WV_STAGE_THREADS_DEFAULT (controllers/nmpc.py: 2 for the 6-DOF map, 1 for
   the 4-DOF one, where handing half the stages to another thread costs what it saves);
   an export can be built with -DWV_STAGE_THREADS=N for a board with N cores. */
#ifndef WV_STAGE_THREADS
#ifdef WV_STAGE_THREADS_DEFAULT
#define WV_STAGE_THREADS WV_STAGE_THREADS_DEFAULT
#else
#define WV_STAGE_THREADS 1
#endif
#endif
#if WV_STAGE_THREADS < 1
#error "WV_STAGE_THREADS must be >= 1"
#endif

#if !WV_LINEAR && WV_STAGE_THREADS > 1
#include <pthread.h>
#endif

#define NU 4
#define TWO_PI 6.283185307179586
#define MAX_HALVINGS 4

/* CasADi work memory for one caller of the generated functions. */
typedef struct {
  casadi_int *iw;
  double *w;
  const double **arg;
  double **res;
} casadi_work;

struct wievle_ctrl {
  double health[NU], hover[NU];            /* health, hover trim clipped into its bounds */
  int has_plan, plan_index;                /* the plan in effect */
  double plan[WV_N * NU];
  int calls;
  double t_prev[NU];                       /* the last command */
  /* disturbance observer (controllers/disturbance.py) */
  double d_hat[4];
  int obs_has_prev;
  double obs_x[8], obs_T[NU];
  double d_body[4], effort_ref[NU];
  double cand_u[WV_N * NU];                /* the candidate plan's inputs */
  int has_cand;
#if WV_LINEAR
  /* condensed QP in w = [U, S] (controllers/condensing.py) and DAQP's workspace */
  DAQPWorkspace daqp;
  DAQPSettings daqp_settings;
  DAQPProblem qp;
  double H[WV_NW * WV_NW], f[WV_NW], A[WV_NGEN * WV_NW], A_last[WV_NGEN * WV_NW];
  double bu[WV_NW + WV_NGEN], bl[WV_NW + WV_NGEN], w_opt[WV_NW], lam[WV_NW + WV_NGEN];
  int sense[WV_NW + WV_NGEN], has_daqp;
  int A_known;                             /* A_last is the A DAQP holds */
  double world_xy[WV_N * 2], cand_world[WV_N * 2];   /* predicted positions (soft rows) */
#else
  /* solver state: accepted solution z, y (warm start) and the candidate of this step */
  double z[WV_NZ], y[WV_NROWS];
  int has_y, fresh;
  double cand_z[WV_NZ], cand_y[WV_NROWS];
  int qp_status;                           /* OSQP's status of the last QP */
  double step_tic;                         /* when this step began [ms] */
  double admm_ms_per_iter;                 /* measured (time budget only; 0: unknown) */
#endif
  /* before the last step's decision (for overrun) */
  int before_has_plan, before_index;
  double before_plan[WV_N * NU], before_x[12];
  /* statistics */
  int status, iterations, qp_iterations;
  double solve_ms, model_ms, qp_ms;        /* the step, its model evaluations, its QPs */
  /* CasADi work memory: [0] for the step, the others for the stage threads */
  casadi_work work[WV_STAGE_THREADS];
#if !WV_LINEAR && WV_STAGE_THREADS > 1
  struct stage_pool *workers;              /* WV_STAGE_THREADS - 1 threads, from _new */
#endif
#ifdef WV_TEST_HOOKS
  int fail_next_update;                    /* the next matrix update is refused */
#endif
};

static int g_instances = 0;
#if !WV_LINEAR
/* OSQP's memory (wv_workspace.h) is static: it outlives a controller. What it holds: the
   matrices of its last QP, and the ADMM step size as generated (adaptive rho changes it),
   both recorded at the process's first wievle_ctrl_new, before any solve. */
static int g_osqp_recorded = 0;
static double g_Ax_last[WV_NA], g_Px_last[WV_NP], g_rho_setup;
static int g_mats_known = 1;   /* g_Ax_last, g_Px_last are the matrices OSQP holds */
static OSQPInt g_max_iter_setup;
#endif

/* ------------------------------------------------------------------ small helpers */
static double clip(double v, double lo, double hi) { return v < lo ? lo : (v > hi ? hi : v); }

static double now_ms(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return 1e3 * (double)ts.tv_sec + 1e-6 * (double)ts.tv_nsec;
}

static void thrust_bounds(const wievle_ctrl *c, double lo[NU], double hi[NU]) {
  for (int i = 0; i < NU; ++i) {
    lo[i] = WV_T_REV * c->health[i];
    hi[i] = WV_T_FWD * c->health[i];
  }
}

/* The first input's bounds [lo, hi]: within the box and within the rate limit of the last
   thrust prev, or the box's nearest point to it when a health drop put prev out of reach. */
static void rate_window(double prev, double *lo, double *hi) {
  double box_lo = *lo, box_hi = *hi;
  *lo = fmin(fmax(box_lo, prev - WV_RATE_LIMIT_N), box_hi);
  *hi = fmax(fmin(box_hi, prev + WV_RATE_LIMIT_N), box_lo);
}


/* R(psi)^T [x, y] and R(psi) [x, y]: a horizontal vector from NED into the axes of a level
   vehicle at heading psi, and back (models/rotations.py, ned_to_yaw / yaw_to_ned). */
static void ned_to_yaw(double psi, double x, double y, double out[2]) {
  double c = cos(psi), s = sin(psi);
  out[0] = c * x + s * y;
  out[1] = -s * x + c * y;
}

static void yaw_to_ned(double psi, double x, double y, double out[2]) {
  double c = cos(psi), s = sin(psi);
  out[0] = c * x - s * y;
  out[1] = s * x + c * y;
}

static int all_finite(const double *v, int n) {
  for (int i = 0; i < n; ++i)
    if (!isfinite(v[i])) return 0;
  return 1;
}

/* Solve the 4x4 system S f = b by Gaussian elimination with partial pivoting. */
static void solve4(double S[16], double b[4], double f[4]) {
  for (int k = 0; k < 4; ++k) {
    int p = k;
    for (int i = k + 1; i < 4; ++i)
      if (fabs(S[i * 4 + k]) > fabs(S[p * 4 + k])) p = i;
    if (p != k) {
      for (int j = 0; j < 4; ++j) {
        double t = S[k * 4 + j]; S[k * 4 + j] = S[p * 4 + j]; S[p * 4 + j] = t;
      }
      double t = b[k]; b[k] = b[p]; b[p] = t;
    }
    for (int i = k + 1; i < 4; ++i) {
      double m = S[i * 4 + k] / S[k * 4 + k];
      for (int j = k; j < 4; ++j) S[i * 4 + j] -= m * S[k * 4 + j];
      b[i] -= m * b[k];
    }
  }
  for (int i = 3; i >= 0; --i) {
    double s = b[i];
    for (int j = i + 1; j < 4; ++j) s -= S[i * 4 + j] * f[j];
    f[i] = s / S[i * 4 + i];
  }
}

/* the 4-DOF state [x y z psi u v w r] inside the 6-DOF one */
static const int DOF4[8] = {0, 1, 2, 5, 6, 7, 8, 11};

/* ------------------------------------------------------------------ observer */
/* controllers/disturbance.py, DisturbanceObserver.update */
static void observer_update(wievle_ctrl *c, const double x_hat[12]) {
#if WV_OBSERVER
  if (!c->obs_has_prev) return;
  double predicted[8], J[16];   /* J: d nu+ / d T, column-major (CasADi) */
  casadi_work *m = &c->work[0];
  m->arg[0] = c->obs_x; m->arg[1] = c->obs_T; m->arg[2] = c->d_hat;
  m->res[0] = predicted; m->res[1] = J;
  double tic = now_ms();
  wv_obs(m->arg, m->res, m->iw, m->w, 0);
  c->model_ms += now_ms() - tic;
  double nu_error[4];
  for (int i = 0; i < 4; ++i) nu_error[i] = x_hat[DOF4[4 + i]] - predicted[4 + i];
  /* d enters as the body wrench B4 T does: d nu+ / d d_body = J B4^-1 */
  double S[16];
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) {
      double s = 0.0;
      for (int k = 0; k < 4; ++k) s += J[k * 4 + i] * wv_B4inv[k * 4 + j];
      S[i * 4 + j] = s;
    }
  double f[4];
  solve4(S, nu_error, f);
  if (!all_finite(f, 4)) return;   /* a singular sensitivity: keep the estimate */
  double xy[2];
  yaw_to_ned(0.5 * (c->obs_x[3] + predicted[3]), f[0], f[1], xy);   /* mid-step heading */
  double force_ned[4] = {xy[0], xy[1], f[2], f[3]};
  for (int i = 0; i < 4; ++i)
    c->d_hat[i] = clip(c->d_hat[i] + WV_OBS_GAIN * force_ned[i], -wv_obs_bound[i],
                       wv_obs_bound[i]);
#else
  (void)c; (void)x_hat;
#endif
}

static void observer_record(wievle_ctrl *c, const double x_hat[12], const double T[NU]) {
#if WV_OBSERVER
  for (int i = 0; i < 8; ++i) c->obs_x[i] = x_hat[DOF4[i]];
  for (int i = 0; i < 4; ++i)   /* the RK4 sub-steps are stable within the bounds */
    c->obs_x[4 + i] = clip(c->obs_x[4 + i], -wv_obs_nu_max[i], wv_obs_nu_max[i]);
  memcpy(c->obs_T, T, sizeof(double) * NU);
  c->obs_has_prev = 1;
#else
  (void)c; (void)x_hat; (void)T;
#endif
}

/* ------------------------------------------------------------------ QP pieces */
/* Soft rows G p + s >= g per stage (controllers/linear_mpc.py, soft_rows): depth,
   walls, blocks (smooth maximum of the face distances, linearised at xy). */
static void soft_rows(const double *xy, double *G, double *g) {
  for (int k = 0; k < WV_N; ++k) {
    double *Gk = G + k * WV_NS * 3, *gk = g + k * WV_NS;
    int r = 0;
    Gk[0] = 0.0; Gk[1] = 0.0; Gk[2] = 1.0; gk[r++] = WV_DEPTH_MIN;
    Gk[3] = 0.0; Gk[4] = 0.0; Gk[5] = -1.0; gk[r++] = -WV_DEPTH_MAX;
    for (int i = 0; i < WV_NWALLS; ++i, ++r) {
      const double *n = wv_wall_normal + 2 * i, *p = wv_wall_point + 2 * i;
      Gk[3 * r] = n[0]; Gk[3 * r + 1] = n[1]; Gk[3 * r + 2] = 0.0;
      gk[r] = WV_MARGIN + (n[0] * p[0] + n[1] * p[1]);
    }
    for (int b = 0; b < WV_NBOXES; ++b, ++r) {
      const double *nb = wv_box_normal + 8 * b, *cb = wv_box_offset + 4 * b;
      double a[4], a_max = -INFINITY, e[4], sum = 0.0;
      for (int f = 0; f < 4; ++f) {
        a[f] = WV_KAPPA * ((xy[2 * k] * nb[2 * f] + xy[2 * k + 1] * nb[2 * f + 1]) - cb[f]);
        if (a[f] > a_max) a_max = a[f];
      }
      for (int f = 0; f < 4; ++f) { e[f] = exp(a[f] - a_max); sum += e[f]; }
      double h = (a_max + log(sum)) / WV_KAPPA, gr[2] = {0.0, 0.0};
      for (int f = 0; f < 4; ++f) {
        gr[0] += (e[f] / sum) * nb[2 * f];
        gr[1] += (e[f] / sum) * nb[2 * f + 1];
      }
      Gk[3 * r] = gr[0]; Gk[3 * r + 1] = gr[1]; Gk[3 * r + 2] = 0.0;
      gk[r] = WV_MARGIN + log(4.0) / WV_KAPPA - h + (gr[0] * xy[2 * k] + gr[1] * xy[2 * k + 1]);
    }
  }
}

#if !WV_LINEAR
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
   permuted (controllers/linear_mpc.py, StageQP.matrix_values). A, B, G row-major. */
static void matrix_values(const double *A, const double *B, const double *G, double *Ax) {
  static double v[WV_NA];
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

static int qp_solve(wievle_ctrl *c, const double *q, const double *lo, const double *hi,
                    const double *Ax, const double *Px, const double *z_warm,
                    const double *y_warm, double *z_out, double *y_out, int *iters,
                    double *l_c, double *u_c);

/* OSQP's update of the matrix values (P, A: NULL for one it keeps); with WV_TEST_HOOKS,
   c->fail_next_update makes it refuse the next one, as OSQP does data it cannot use. */
static OSQPInt mat_update(wievle_ctrl *c, OSQPSolver *s, const double *Px, const double *Ax) {
#ifdef WV_TEST_HOOKS
  if (c->fail_next_update) { c->fail_next_update = 0; return 1; }
#else
  (void)c;
#endif
  return osqp_update_data_mat(s, Px, OSQP_NULL, WV_NP, Ax, OSQP_NULL, WV_NA);
}

/* OSQP's solve of the QP it holds; with a time budget, the time per ADMM iteration is
   recorded for the iteration cap of the next QPs. */
static void admm_solve(wievle_ctrl *c) {
  if (!(WV_BUDGET_MS > 0.0)) {
    osqp_solve(&wv_solver);
    return;
  }
  double tic = now_ms();
  osqp_solve(&wv_solver);
  if (wv_solver.info->iter > 0)
    c->admm_ms_per_iter = (now_ms() - tic) / (double)wv_solver.info->iter;
}

/* qp_solve, its time added to the step's QP time. */
static int qp_solve_timed(wievle_ctrl *c, const double *q, const double *lo, const double *hi,
                          const double *Ax, const double *Px, const double *z_warm,
                          const double *y_warm, double *z_out, double *y_out, int *iters) {
  static double l_c[WV_NROWS], u_c[WV_NROWS];
  double tic = now_ms();
  int ok = qp_solve(c, q, lo, hi, Ax, Px, z_warm, y_warm, z_out, y_out, iters, l_c, u_c);
  c->qp_ms += now_ms() - tic;
  return ok;
}

/* One QP solve warm-started at (z, y) when there is one; returns 1 on success. */
static int qp_solve(wievle_ctrl *c, const double *q, const double *lo, const double *hi,
                    const double *Ax, const double *Px, const double *z_warm,
                    const double *y_warm, double *z_out, double *y_out, int *iters,
                    double *l_c, double *u_c) {
  OSQPSolver *s = &wv_solver;
  c->qp_status = OSQP_UNSOLVED;   /* until OSQP has run on this QP's data */
  memcpy(y_out, s->solution->y, sizeof(double) * WV_NROWS);
  for (int i = 0; i < WV_NROWS; ++i) {   /* OSQP's infinity, as its Python interface does */
    l_c[i] = fmax(lo[i], -OSQP_INFTY);
    u_c[i] = fmin(hi[i], OSQP_INFTY);
  }
  *iters = 0;
  /* OSQP refuses data it cannot use (NaN, l > u) and would then solve the previous QP */
  if (osqp_update_data_vec(s, q, l_c, u_c) != 0) return 0;
  int new_A = !g_mats_known || memcmp(Ax, g_Ax_last, sizeof(double) * WV_NA) != 0;
  int new_P = !g_mats_known || memcmp(Px, g_Px_last, sizeof(double) * WV_NP) != 0;
  if (new_A || new_P) {
    if (!all_finite(Ax, WV_NA) || !all_finite(Px, WV_NP)) return 0;
    /* the record follows what OSQP holds, once it holds it: a refused update may have
       changed part of its data, so after one the next QP sends both matrices */
    g_mats_known = 0;
    if (mat_update(c, s, new_P ? Px : OSQP_NULL, new_A ? Ax : OSQP_NULL) != 0) return 0;
    memcpy(g_Ax_last, Ax, sizeof(double) * WV_NA);
    memcpy(g_Px_last, Px, sizeof(double) * WV_NP);
    g_mats_known = 1;
  }
  if (z_warm != NULL && y_warm != NULL && osqp_warm_start(s, z_warm, y_warm) != 0) return 0;
  /* With a time budget no QP may run far past it, and OSQP's generated code has no time
     limit: its iterations are capped at what the budget leaves, at the measured time per
     iteration. A capped QP ends at OSQP's limit (the SQP keeps its iterate; otherwise the
     step fails), and the budget check then decides whether the step was in time. */
  s->settings->max_iter = g_max_iter_setup;
  if (WV_BUDGET_MS > 0.0 && c->admm_ms_per_iter > 0.0) {
    double left = WV_BUDGET_MS - (now_ms() - c->step_tic);
    double fits = floor(left / c->admm_ms_per_iter);
    if (fits < (double)g_max_iter_setup) s->settings->max_iter = fits < 1.0 ? 1 : (OSQPInt)fits;
  }
  admm_solve(c);
  *iters = (int)s->info->iter;
  memcpy(y_out, s->solution->y, sizeof(double) * WV_NROWS);
  int st = (int)s->info->status_val;
  c->qp_status = st;
  if (st != OSQP_SOLVED && st != OSQP_SOLVED_INACCURATE) return 0;
  if (!all_finite(s->solution->x, WV_NZ)) return 0;
  memcpy(z_out, s->solution->x, sizeof(double) * WV_NZ);
  return 1;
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

#define U0 (WV_N * WV_NX)
#define S0 (WV_N * (WV_NX + NU))

/* ------------------------------------------------------------------ nonlinear MPC */
/* controllers/nmpc.py, NonlinearMPC._solve: Gauss-Newton SQP on the multiple-shooting QP;
   one iteration (real-time iteration) or up to max_iter with a line search. */

/* Stages [k0, k1) of the shooting map (wv_F_val / wv_F_jac are one stage's functions):
   stage k maps x_k (x_0, then X[:-1]) and u_k under d_hat to F, and A, B, F0 with jac. */
typedef struct {
  const wievle_ctrl *c;
  casadi_work *m;
  int jac, k0, k1;
  const double *xs, *u;
  double *F, *A, *B, *F0;
} stage_range;

static void *eval_range(void *arg) {
  const stage_range *r = (const stage_range *)arg;
  casadi_work *m = r->m;
  for (int k = r->k0; k < r->k1; ++k) {
    m->arg[0] = r->xs + k * WV_NX; m->arg[1] = r->u + k * NU; m->arg[2] = r->c->d_hat;
    m->res[0] = r->F + k * WV_NX;
    if (r->jac) {
      m->res[1] = r->A + k * WV_NX * WV_NX;
      m->res[2] = r->B + k * WV_NX * NU;
      m->res[3] = r->F0 + k * WV_NX;
      wv_F_jac(m->arg, m->res, m->iw, m->w, 0);
    } else {
      wv_F_val(m->arg, m->res, m->iw, m->w, 0);
    }
  }
  return NULL;
}

#if WV_STAGE_THREADS > 1
/* A thread that evaluates the stage ranges it is handed, started once by wievle_ctrl_new
   (the step neither allocates nor starts threads). After a fork() only the forking thread
   exists in the child: the pool of a parent's controller is then stale (its generation is
   not the process's), and the step evaluates every range itself. */
struct stage_worker {
  pthread_t thread;
  pthread_mutex_t lock;
  pthread_cond_t wake;
  const stage_range *job;   /* the range to evaluate; NULL: none */
  int busy, quit, started;
  int has_lock, has_wake;   /* the mutex and the condition were initialised */
};

struct stage_pool {
  int generation;           /* fork_generation when the threads were started */
  struct stage_worker w[WV_STAGE_THREADS - 1];
};

static volatile int fork_generation = 0;
static void count_fork(void) { ++fork_generation; }

static void *worker_main(void *arg) {
  struct stage_worker *w = (struct stage_worker *)arg;
  pthread_mutex_lock(&w->lock);
  for (;;) {
    while (w->job == NULL && !w->quit) pthread_cond_wait(&w->wake, &w->lock);
    if (w->quit) break;
    const stage_range *job = w->job;
    pthread_mutex_unlock(&w->lock);
    eval_range((void *)job);
    pthread_mutex_lock(&w->lock);
    w->job = NULL;
    w->busy = 0;
    pthread_cond_broadcast(&w->wake);
  }
  pthread_mutex_unlock(&w->lock);
  return NULL;
}

/* Starts the workers (NULL when out of memory); a worker that cannot start leaves its
   ranges to the step. */
static struct stage_pool *pool_start(void) {
  static int atfork_set = 0;
  if (!atfork_set) atfork_set = pthread_atfork(NULL, NULL, count_fork) == 0;
  struct stage_pool *pool = (struct stage_pool *)calloc(1, sizeof *pool);
  if (pool == NULL) return NULL;
  pool->generation = fork_generation;
  for (int t = 0; t < WV_STAGE_THREADS - 1; ++t) {
    struct stage_worker *w = &pool->w[t];
    w->has_lock = pthread_mutex_init(&w->lock, NULL) == 0;
    w->has_wake = w->has_lock && pthread_cond_init(&w->wake, NULL) == 0;
    /* without the fork count a child could wait on its parent's threads: no workers */
    w->started = atfork_set && w->has_wake && pthread_create(&w->thread, NULL, worker_main, w) == 0;
  }
  return pool;
}

static void pool_stop(struct stage_pool *pool) {
  if (pool == NULL) return;
  if (pool->generation == fork_generation)   /* a parent's threads are not ours to join */
    for (int t = 0; t < WV_STAGE_THREADS - 1; ++t) {
      struct stage_worker *w = &pool->w[t];
      if (w->started) {
        pthread_mutex_lock(&w->lock);
        w->quit = 1;
        pthread_cond_broadcast(&w->wake);
        pthread_mutex_unlock(&w->lock);
        pthread_join(w->thread, NULL);
      }
      if (w->has_lock) pthread_mutex_destroy(&w->lock);
      if (w->has_wake) pthread_cond_destroy(&w->wake);
    }
  free(pool);
}
#endif

/* F (and with A, B, F0 the Jacobians) at x_0, X[:-1], U, d_hat; the Jacobians' stages
   are shared with the stage workers (a range without a running worker is evaluated
   here: the results are the same either way). */
static void eval_stages(wievle_ctrl *c, int jac, const double *x0, const double *z,
                        double *F, double *A, double *B, double *F0) {
  static double xs[WV_N * WV_NX];
  memcpy(xs, x0, sizeof(double) * WV_NX);
  memcpy(xs + WV_NX, z, sizeof(double) * (WV_N - 1) * WV_NX);
  double tic = now_ms();
  const int parts = jac ? WV_STAGE_THREADS : 1;
  stage_range ranges[WV_STAGE_THREADS];
  for (int t = 0; t < parts; ++t)
    ranges[t] = (stage_range){c, &c->work[t], jac, t * WV_N / parts, (t + 1) * WV_N / parts,
                              xs, z + U0, F, A, B, F0};
#if WV_STAGE_THREADS > 1
  int handed[WV_STAGE_THREADS] = {0};
  const int live = c->workers->generation == fork_generation;
  for (int t = 1; t < parts; ++t) {
    struct stage_worker *w = &c->workers->w[t - 1];
    if (!live || !w->started) continue;
    pthread_mutex_lock(&w->lock);
    w->job = &ranges[t];
    w->busy = 1;
    pthread_cond_broadcast(&w->wake);
    pthread_mutex_unlock(&w->lock);
    handed[t] = 1;
  }
  eval_range(&ranges[0]);
  for (int t = 1; t < parts; ++t) {
    if (!handed[t]) { eval_range(&ranges[t]); continue; }
    struct stage_worker *w = &c->workers->w[t - 1];
    pthread_mutex_lock(&w->lock);
    while (w->busy) pthread_cond_wait(&w->wake, &w->lock);
    pthread_mutex_unlock(&w->lock);
  }
#else
  eval_range(&ranges[0]);
#endif
  c->model_ms += now_ms() - tic;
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

/* L1 merit: cost + mu |defects|_1 (Nocedal & Wright 2006, eq. 18.27). */
static double merit(wievle_ctrl *c, const double *z, const double *x0, const double *z_ref,
                    double ref_yaw, const double *q_extra, double mu) {
  static double F[WV_N * WV_NX], rho[WV_NZ], Prho[WV_NZ];
  eval_stages(c, 0, x0, z, F, NULL, NULL, NULL);
  residual(z, z_ref, ref_yaw, rho);
  pfull_times(rho, Prho);
  double cost = 0.0, lin = 0.0, defects = 0.0;
  for (int i = 0; i < WV_NZ; ++i) { cost += rho[i] * Prho[i]; lin += q_extra[i] * z[i]; }
  for (int i = 0; i < WV_N * WV_NX; ++i) defects += fabs(F[i] - z[i]);
  return 0.5 * cost + lin + mu * defects;
}

/* Returns 1 with the plan in c->cand_z (its inputs), 0 when the QP failed. */
static int solve(wievle_ctrl *c, const double x[12], const double ref[4], int *iterations,
                 int *status) {
  static double x0[WV_NX], z[WV_NZ], z_ref[WV_NZ], z_lo[WV_NZ], z_hi[WV_NZ], q_extra[WV_NZ];
  static double F[WV_N * WV_NX], Ak[WV_N * WV_NX * WV_NX], Bk[WV_N * WV_NX * NU];
  static double F0[WV_N * WV_NX], A[WV_N * WV_NX * WV_NX], B[WV_N * WV_NX * NU];
  static double cdyn[WV_N * WV_NX], G[WV_N * WV_NS * 3], g[WV_N * WV_NS], xy[WV_N * 2];
  static double lo[WV_NROWS], hi[WV_NROWS], d[WV_NZ], rho[WV_NZ], tmp[WV_NZ], q[WV_NZ];
  static double Px[WV_NP], Ax[WV_NA], z_new[WV_NZ], y_new[WV_NROWS], trial[WV_NZ];
  const int n = WV_NX;
  /* model state: yaw within pi of the reference, velocities within the bounds */
  for (int i = 0; i < n; ++i) x0[i] = x[wv_model_states[i]];
  x0[WV_YAW] = ref[3] + remainder(x0[WV_YAW] - ref[3], TWO_PI);
  for (int i = 0; i < n; ++i) x0[i] = clip(x0[i], -wv_x_hi[i], wv_x_hi[i]);
  if (c->fresh) memcpy(z, c->z, sizeof z); else shift_blocks(c->z, z);
  double turns = nearbyint((x0[WV_YAW] - z[WV_YAW]) / TWO_PI);
  if (turns != 0.0)
    for (int k = 0; k < WV_N; ++k) z[k * n + WV_YAW] += TWO_PI * turns;
  memset(z_ref, 0, sizeof z_ref);
  for (int k = 0; k < WV_N; ++k) {
    for (int j = 0; j < 3; ++j) z_ref[k * n + j] = ref[j];
    for (int j = 0; j < NU; ++j) z_ref[U0 + k * NU + j] = c->effort_ref[j];
  }
  double lo_t[NU], hi_t[NU];
  thrust_bounds(c, lo_t, hi_t);
  memcpy(z_lo, wv_z_lo, sizeof z_lo);
  memcpy(z_hi, wv_z_hi, sizeof z_hi);
  for (int k = 0; k < WV_N; ++k)
    for (int j = 0; j < NU; ++j) { z_lo[U0 + k * NU + j] = lo_t[j]; z_hi[U0 + k * NU + j] = hi_t[j]; }
  if (WV_RATE_LIMIT_N > 0.0)
    for (int j = 0; j < NU; ++j) rate_window(c->t_prev[j], &z_lo[U0 + j], &z_hi[U0 + j]);
  /* the iterates start inside the thrust box (a health change moves it): a line-search
     step from the start then stays inside it too, so any accepted iterate is a plan */
  for (int i = U0; i < S0; ++i) z[i] = clip(z[i], z_lo[i], z_hi[i]);
  memcpy(q_extra, wv_q_extra, sizeof q_extra);
  /* with the effort residual centred on T_ref, this centres the rate term on T_prev */
  for (int j = 0; j < NU; ++j) q_extra[U0 + j] -= 2.0 * WV_RATE_WEIGHT * (c->t_prev[j] - c->effort_ref[j]);
  if (WV_STATIC_ROWS) soft_rows(xy, G, g);   /* xy unused without blocks */

  double tic = now_ms();
  int have_y = c->has_y, converged = 0, iters = 0;
  static double y[WV_NROWS];
  memcpy(y, c->y, sizeof y);
  c->qp_iterations = 0;
  int n_iter = WV_REAL_TIME ? 1 : WV_MAX_ITER;
  for (int it = 0; it < n_iter; ++it) {
    ++iters;
    eval_stages(c, 1, x0, z, F, Ak, Bk, F0);
    /* column j of stage k's block is row k n + j of CasADi's column-major output */
    for (int k = 0; k < WV_N; ++k)
      for (int i = 0; i < n; ++i) {
        for (int j = 0; j < n; ++j) A[(k * n + i) * n + j] = Ak[(k * n + j) * n + i];
        for (int j = 0; j < NU; ++j) B[(k * n + i) * NU + j] = Bk[(k * NU + j) * n + i];
      }
    for (int i = 0; i < WV_N * n; ++i) cdyn[i] = -F0[i];
    for (int i = 0; i < n; ++i) {
      double s = 0.0;
      for (int j = 0; j < n; ++j) s += A[i * n + j] * x0[j];
      cdyn[i] -= s;
    }
    if (!WV_STATIC_ROWS) {
      for (int k = 0; k < WV_N; ++k) { xy[2 * k] = z[k * n]; xy[2 * k + 1] = z[k * n + 1]; }
      soft_rows(xy, G, g);
    }
    row_bounds(cdyn, g, z_lo, z_hi, lo, hi);
    /* Gauss-Newton model: residual rho, its Jacobian D = diag(d) */
    residual(z, z_ref, ref[3], rho);
    for (int i = 0; i < WV_NZ; ++i) d[i] = 1.0;
    for (int k = 0; k < WV_N; ++k) {
      int i = k * n + WV_YAW;
      d[i] = cos((z[i] - ref[3]) / 2.0);
    }
    for (int p = 0; p < WV_NP; ++p) Px[p] = wv_P_base[p] * d[wv_P_rows[p]] * d[wv_P_cols[p]];
    for (int i = 0; i < WV_NZ; ++i) tmp[i] = rho[i] - d[i] * z[i];
    pfull_times(tmp, q);
    for (int i = 0; i < WV_NZ; ++i) q[i] = d[i] * q[i] + q_extra[i];
    matrix_values(A, B, G, Ax);
    int qp_iters = 0;
    int ok = qp_solve_timed(c, q, lo, hi, Ax, Px, z, have_y ? y : NULL, z_new, y_new,
                            &qp_iters);
    c->qp_iterations += qp_iters;
    if (!ok && (c->qp_status == OSQP_PRIMAL_INFEASIBLE ||
                c->qp_status == OSQP_PRIMAL_INFEASIBLE_INACCURATE)) {
      /* The velocity bounds made it infeasible: a thrust box a weak or dead thruster
         shrinks leaves a wrench the model linearised at rest (no drag slope there)
         integrates past them. Solve without them, then bring the predicted velocities
         back inside (the next linearisation must stay in RK4's stable region). */
      for (int i = 0; i < U0; ++i) { lo[WV_R_BOX + i] = -INFINITY; hi[WV_R_BOX + i] = INFINITY; }
      ok = qp_solve_timed(c, q, lo, hi, Ax, Px, z, NULL, z_new, y_new, &qp_iters);
      c->qp_iterations += qp_iters;
      if (ok)
        for (int i = 0; i < U0; ++i)
          z_new[i] = clip(z_new[i], -wv_x_hi[i % n], wv_x_hi[i % n]);
    }
    /* A later QP that runs into OSQP's iteration limit (at a tight tolerance) ends the
       solve where a spent SQP iteration limit would: the iterate so far, inside the thrust
       box (line-search steps from a start inside it), is the plan ("maxiter"). Any other
       failure (data OSQP refuses, infeasibility, non-finite values) fails the step. */
    if (!ok && !WV_REAL_TIME && it > 0 && c->qp_status == OSQP_MAX_ITER_REACHED) break;
    if (!ok) {   /* the caller's fallback sets the status */
      c->has_cand = 0;
      *iterations = iters;
      return 0;
    }
    memcpy(y, y_new, sizeof y);
    have_y = 1;
    if (WV_REAL_TIME) {   /* the full step, once */
      memcpy(z, z_new, sizeof z);
      break;
    }
    double ymax = 0.0;
    for (int i = 0; i < WV_N * n; ++i) ymax = fmax(ymax, fabs(y[i]));
    double mu = 1.1 * ymax + 1.0;
    /* backtracking on the L1 merit function (nmpc.py, module docstring, item 4) */
    double phi0 = merit(c, z, x0, z_ref, ref[3], q_extra, mu), alpha = 1.0;
    int accepted = 0;
    for (int h = 0; h < MAX_HALVINGS; ++h) {
      for (int i = 0; i < WV_NZ; ++i) trial[i] = z[i] + alpha * (z_new[i] - z[i]);
      if (merit(c, trial, x0, z_ref, ref[3], q_extra, mu) < phi0) { accepted = 1; break; }
      alpha *= 0.5;
    }
    if (!accepted)
      for (int i = 0; i < WV_NZ; ++i) trial[i] = z[i] + alpha * (z_new[i] - z[i]);
    double du = 0.0, dx = 0.0;
    for (int i = 0; i < U0; ++i) dx = fmax(dx, fabs(z_new[i] - z[i]));
    for (int i = U0; i < S0; ++i) du = fmax(du, fabs(z_new[i] - z[i]));
    memcpy(z, trial, sizeof z);
    if (du < WV_TOL_THRUST && dx < WV_TOL_STATE) { converged = 1; break; }
    if (now_ms() - tic > WV_ITERATE_BUDGET_MS) break;
  }
  memcpy(c->cand_z, z, sizeof z);
  memcpy(c->cand_y, y, sizeof y);
  memcpy(c->cand_u, z + U0, sizeof c->cand_u);
  c->has_cand = 1;
  *iterations = iters;
  *status = WV_REAL_TIME ? WIEVLE_STATUS_RT : (converged ? WIEVLE_STATUS_OK : WIEVLE_STATUS_MAXITER);
  return 1;
}

static void commit(wievle_ctrl *c) {
  memcpy(c->z, c->cand_z, sizeof c->z);
  memcpy(c->y, c->cand_y, sizeof c->y);
  c->has_y = 1;
  c->fresh = 0;
}

static void discard(wievle_ctrl *c) {
  /* keep the last accepted solution; the next call shifts it once more */
  static double z[WV_NZ];
  if (c->fresh) return;
  shift_blocks(c->z, z);
  memcpy(c->z, z, sizeof z);
}

static void reset_solver(wievle_ctrl *c, const double x0[12]) {
  for (int k = 0; k < WV_N; ++k) {
    for (int i = 0; i < WV_NX; ++i) c->z[k * WV_NX + i] = x0[wv_model_states[i]];
    for (int j = 0; j < NU; ++j) c->z[U0 + k * NU + j] = c->hover[j];
  }
  for (int i = S0; i < WV_NZ; ++i) c->z[i] = 0.0;
  c->has_y = 0;
  c->fresh = 1;
  c->has_cand = 0;
  /* OSQP's adaptive rho carries over from the previous run's QPs (a QP of more than
     adaptive_rho_interval ADMM iterations changes it): set it back, so that a reset
     controller computes what the process's first one computed */
  if (wv_solver.settings->rho != g_rho_setup) osqp_update_rho(&wv_solver, g_rho_setup);
  osqp_cold_start(&wv_solver);
}

#else
/* ------------------------------------------------------------------ linear MPC */
/* controllers/linear_mpc.py, LinearMPC: error state in the current-yaw frame,
   e+ = Ad e + Bd u + Ed d_body, u = T - T_hover, condensed (controllers/condensing.py) into
   a dense QP in w = [U, S]: 1/2 w'Hw + f'w, simple bounds on w, general rows
   [soft rows; rate rows]; solved by DAQP warm-started with the last working set. */
#define NUU (WV_N * NU)   /* inputs in w; the slacks follow */

/* Angle wrapped to (-pi, pi] [rad] (models/rotations.py, wrap_angle). */
static double wrap_angle(double a) { return atan2(sin(a), cos(a)); }

static double daqp_bound(double v) { return fmax(fmin(v, DAQP_INF), -DAQP_INF); }

/* Axis a (x, y, z) of the predicted error position of stage k (x_{k+1}):
   P0_k e0 + PD_k d, plus PU_k U when the inputs u are given (controllers/condensing.py). */
static double stage_position(int k, int a, const double e0[8], const double d[4],
                             const double *u) {
  const int row = k * 3 + a;
  double p = 0.0;
  for (int j = 0; j < 8; ++j) p += wv_pos_e0[row * 8 + j] * e0[j];
  for (int j = 0; j < 4; ++j) p += wv_pos_d[row * 4 + j] * d[j];
  if (u != NULL)
    for (int i = 0; i < NUU; ++i) p += wv_pos_u[row * NUU + i] * u[i];
  return p;
}

/* Walls and blocks turn with the error frame (and blocks move with the plan): only then do
   the soft rows' coefficients change from step to step; the depth and rate rows are fixed. */
#define ROWS_CHANGE (WV_NWALLS + WV_NBOXES > 0)

/* The QP's data at the estimate x and reference ref: f and the bounds, and with `rows` the
   general rows A too (H is constant). */
static void dense_data(wievle_ctrl *c, const double x[12], const double ref[4], int rows,
                       double e0[8]) {
  static double Gw[WV_N * WV_NS * 3], g[WV_N * WV_NS];
  ned_to_yaw(x[5], x[0] - ref[0], x[1] - ref[1], e0);
  e0[2] = x[2] - ref[2];
  e0[3] = wrap_angle(x[5] - ref[3]);
  for (int i = 0; i < 4; ++i) e0[4 + i] = x[DOF4[4 + i]];
  const double *d = c->d_body;
  /* gradient: f_U = F_e0 e0 + F_d d + q_U (effort centred on T_ref, rate on T_prev) */
  for (int i = 0; i < NUU; ++i) {
    double s = 0.0;
    for (int j = 0; j < 8; ++j) s += wv_f_e0[i * 8 + j] * e0[j];
    for (int j = 0; j < 4; ++j) s += wv_f_d[i * 4 + j] * d[j];
    int k = i / NU, j = i % NU;
    s -= 2.0 * WV_EFFORT_WEIGHT * (c->effort_ref[j] - wv_hover_nominal[j]);
    if (k == 0) s -= 2.0 * WV_RATE_WEIGHT * (c->t_prev[j] - wv_hover_nominal[j]);
    c->f[i] = s;
  }
  for (int i = NUU; i < WV_NW; ++i) c->f[i] = WV_SLACK_L1;
  /* simple bounds: thrust box (with health), the first input within the rate of the last
     thrust, slacks >= 0 */
  double lo_t[NU], hi_t[NU];
  thrust_bounds(c, lo_t, hi_t);
  for (int k = 0; k < WV_N; ++k)
    for (int j = 0; j < NU; ++j) {
      c->bl[k * NU + j] = lo_t[j] - wv_hover_nominal[j];
      c->bu[k * NU + j] = hi_t[j] - wv_hover_nominal[j];
    }
  if (WV_RATE_LIMIT_N > 0.0)
    for (int j = 0; j < NU; ++j)
      rate_window(c->t_prev[j] - wv_hover_nominal[j], &c->bl[j], &c->bu[j]);
  for (int i = NUU; i < WV_NW; ++i) { c->bl[i] = 0.0; c->bu[i] = DAQP_INF; }
  /* soft rows in earth coordinates, p = p_ref + R e: G_e = G_world [R, 0; 0, 1], on the
     condensed positions p_k = P0_k e0 + PU_k U + PD_k d */
  soft_rows(c->world_xy, Gw, g);
  if (rows) memset(c->A, 0, sizeof c->A);
  for (int r = 0; r < WV_N * WV_NS; ++r) {
    const double *gw = Gw + 3 * r;
    double Gr[3], *row = c->A + r * WV_NW;
    ned_to_yaw(x[5], gw[0], gw[1], Gr);   /* the row times R: R^T applied to it */
    Gr[2] = gw[2];
    double rhs = g[r] - (gw[0] * ref[0] + gw[1] * ref[1] + gw[2] * ref[2]);
    int k = r / WV_NS;
    for (int a = 0; a < 3; ++a) {
      if (Gr[a] == 0.0) continue;
      if (rows) {
        const double *pu = wv_pos_u + (k * 3 + a) * NUU;
        for (int i = 0; i < NUU; ++i) row[i] += Gr[a] * pu[i];
      }
      rhs -= Gr[a] * stage_position(k, a, e0, d, NULL);
    }
    if (rows) row[NUU + r] = 1.0;
    c->bl[WV_NW + r] = daqp_bound(rhs);
    c->bu[WV_NW + r] = DAQP_INF;
  }
  for (int r = 0; r < WV_N_RATE; ++r) {   /* -rate <= u_{k+1} - u_k <= rate, k = 0..N-2 */
    if (rows) {
      double *row = c->A + (WV_N * WV_NS + r) * WV_NW;
      row[NU + r] = 1.0;
      row[r] = -1.0;
    }
    c->bl[WV_NW + WV_N * WV_NS + r] = -WV_RATE_LIMIT_N;
    c->bu[WV_NW + WV_N * WV_NS + r] = WV_RATE_LIMIT_N;
  }
}

static int dense_setup(wievle_ctrl *c, const double x0[12]) {
  double e0[8], ref[4] = {x0[0], x0[1], x0[2], x0[5]};
  memcpy(c->H, wv_H, sizeof c->H);
  dense_data(c, x0, ref, 1, e0);   /* any valid data: the steps update f and the bounds */
  c->qp.n = WV_NW;
  c->qp.m = WV_NW + WV_NGEN;
  c->qp.ms = WV_NW;
  c->qp.H = c->H; c->qp.f = c->f; c->qp.A = c->A;
  c->qp.bupper = c->bu; c->qp.blower = c->bl; c->qp.sense = c->sense;
  c->qp.break_points = NULL; c->qp.nh = 0; c->qp.problem_type = 0;
  daqp_default_settings(&c->daqp_settings);
  c->daqp_settings.iter_limit = WV_QP_ITER_LIMIT;
  /* a dead thruster's box [0, 0] is an equality: keep it in the working set instead of
     eliminating it (the elimination allocates; the step must not) */
  c->daqp_settings.eq_reduction = DAQP_EQ_REDUCTION_OFF;
  c->daqp.settings = &c->daqp_settings;
  if (setup_daqp(&c->qp, &c->daqp, NULL) < 0) return 0;
  memcpy(c->A_last, c->A, sizeof c->A);
  c->A_known = 1;
  c->has_daqp = 1;
  return 1;
}

static void dense_free(wievle_ctrl *c) {
  if (!c->has_daqp) return;
  c->daqp.settings = NULL;   /* ours, not DAQP's to free */
  free_daqp_workspace(&c->daqp);
  free_daqp_ldp(&c->daqp);
  c->has_daqp = 0;
}

/* DAQP's update of the QP's data (mask: which); with WV_TEST_HOOKS, c->fail_next_update
   makes it refuse the next one. */
static int ldp_update(wievle_ctrl *c, int mask) {
#ifdef WV_TEST_HOOKS
  if (c->fail_next_update) { c->fail_next_update = 0; return -1; }
#endif
  return daqp_update_ldp(mask, &c->daqp, &c->qp);
}

static int solve(wievle_ctrl *c, const double x[12], const double ref[4], int *iterations,
                 int *status) {
  double e0[8], tic = now_ms();
  dense_data(c, x, ref, ROWS_CHANGE, e0);
  *status = WIEVLE_STATUS_OK;
  *iterations = c->qp_iterations = 0;
  c->has_cand = 0;
  if (!all_finite(c->f, WV_NW) || (ROWS_CHANGE && !all_finite(c->A, WV_NGEN * WV_NW))) {
    c->qp_ms += now_ms() - tic;
    return 0;
  }
  int mask = DAQP_UPDATE_v | DAQP_UPDATE_d;
  int new_A = ROWS_CHANGE && (!c->A_known || memcmp(c->A, c->A_last, sizeof c->A) != 0);
  if (new_A) mask |= DAQP_UPDATE_M;
  DAQPResult res;
  res.x = c->w_opt;
  res.lam = c->lam;
  int flag = ldp_update(c, mask);
  if (new_A) {   /* the record follows what DAQP holds: after a refusal, send A again */
    c->A_known = flag >= 0;
    if (c->A_known) memcpy(c->A_last, c->A, sizeof c->A);
  }
  if (flag >= 0) daqp_solve(&res, &c->daqp);
  c->qp_ms += now_ms() - tic;
  if (flag < 0 || res.exitflag < 0 || !all_finite(c->w_opt, WV_NW)) {
    reset_daqp_workspace(&c->daqp);   /* a failed solve leaves no working set to reuse */
    return 0;
  }
  *iterations = c->qp_iterations = res.iter;
  memcpy(c->cand_u, c->w_opt, sizeof c->cand_u);
  for (int k = 0; k < WV_N; ++k) {   /* predicted earth positions: p_ref + R e */
    double pw[2];
    yaw_to_ned(x[5], stage_position(k, 0, e0, c->d_body, c->w_opt),
               stage_position(k, 1, e0, c->d_body, c->w_opt), pw);
    c->cand_world[2 * k] = ref[0] + pw[0];
    c->cand_world[2 * k + 1] = ref[1] + pw[1];
  }
  c->has_cand = 1;
  return 1;
}

static void shift_world(double *w) {
  memmove(w, w + 2, sizeof(double) * 2 * (WV_N - 1));
}

static void commit(wievle_ctrl *c) {
  memcpy(c->world_xy, c->cand_world, sizeof c->world_xy);
  shift_world(c->world_xy);
}

static void discard(wievle_ctrl *c) { shift_world(c->world_xy); }

static void reset_solver(wievle_ctrl *c, const double x0[12]) {
  c->has_cand = 0;
  if (c->has_daqp) reset_daqp_workspace(&c->daqp);
  for (int k = 0; k < WV_N; ++k) { c->world_xy[2 * k] = x0[0]; c->world_xy[2 * k + 1] = x0[1]; }
}
#endif

/* the plan's thrusts (linear MPC: u + T_hover) */
static void plan_from_candidate(wievle_ctrl *c) {
  for (int k = 0; k < WV_N; ++k)
    for (int j = 0; j < NU; ++j)
      c->plan[k * NU + j] = c->cand_u[k * NU + j] + (WV_LINEAR ? wv_hover_nominal[j] : 0.0);
}

/* ------------------------------------------------------------------ HorizonController */
static void shift_or_hover(wievle_ctrl *c, int has_plan, int index, int shifted, int hover) {
  if (has_plan && index + 1 < WV_N) {
    if (!c->has_plan) memcpy(c->plan, c->before_plan, sizeof c->plan);
    c->has_plan = 1;
    c->plan_index = index + 1;
    c->status = shifted;
  } else {
    c->has_plan = 0;
    c->status = hover;
  }
}

static void emit(wievle_ctrl *c, const double x_hat[12], double T[NU]) {
  double lo[NU], hi[NU];
  thrust_bounds(c, lo, hi);
  const double *cmd = c->has_plan ? c->plan + c->plan_index * NU : c->hover;
  for (int j = 0; j < NU; ++j) c->t_prev[j] = fmin(fmax(cmd[j], lo[j]), hi[j]);
  observer_record(c, x_hat, c->t_prev);
  memcpy(T, c->t_prev, sizeof(double) * NU);
}

static void work_need(casadi_int a, casadi_int r, casadi_int i, casadi_int w,
                      casadi_int sz[4]) {
  if (a > sz[0]) sz[0] = a;
  if (r > sz[1]) sz[1] = r;
  if (i > sz[2]) sz[2] = i;
  if (w > sz[3]) sz[3] = w;
}

/* Work memory for the generated functions one caller runs: the step's own (the observer
   too) or a stage thread's (the shooting map only). Returns 0 when out of memory. */
static int work_alloc(casadi_work *m, int step) {
  casadi_int sz[4] = {0, 0, 0, 0}, a, r, i, w;
#if WV_OBSERVER
  if (step) { wv_obs_work(&a, &r, &i, &w); work_need(a, r, i, w, sz); }
#endif
#if !WV_LINEAR
  wv_F_jac_work(&a, &r, &i, &w);
  work_need(a, r, i, w, sz);
  wv_F_val_work(&a, &r, &i, &w);
  work_need(a, r, i, w, sz);
#endif
  (void)step; (void)a; (void)r; (void)i; (void)w;
  m->arg = (const double **)calloc((size_t)sz[0] + 1, sizeof(double *));
  m->res = (double **)calloc((size_t)sz[1] + 1, sizeof(double *));
  m->iw = (casadi_int *)calloc((size_t)sz[2] + 1, sizeof(casadi_int));
  m->w = (double *)calloc((size_t)sz[3] + 1, sizeof(double));
  return m->arg && m->res && m->iw && m->w;
}

wievle_ctrl *wievle_ctrl_new(void) {
  if (g_instances > 0) return NULL;
  wievle_ctrl *c = (wievle_ctrl *)calloc(1, sizeof(wievle_ctrl));
  if (c == NULL) return NULL;
  ++g_instances;
  if (!work_alloc(&c->work[0], 1)) { wievle_ctrl_free(c); return NULL; }
  for (int t = 1; t < WV_STAGE_THREADS; ++t)
    if (!work_alloc(&c->work[t], 0)) { wievle_ctrl_free(c); return NULL; }
#if !WV_LINEAR && WV_STAGE_THREADS > 1
  c->workers = pool_start();
  if (c->workers == NULL) { wievle_ctrl_free(c); return NULL; }
#endif
  for (int j = 0; j < NU; ++j) c->health[j] = 1.0;
  memcpy(c->hover, wv_hover_nominal, sizeof c->hover);
  memcpy(c->t_prev, c->hover, sizeof c->t_prev);
  memcpy(c->effort_ref, c->hover, sizeof c->effort_ref);
  double x0[12] = {0.0, 0.0, WV_HOVER_DEPTH, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
#if WV_LINEAR
  if (!dense_setup(c, x0)) { wievle_ctrl_free(c); return NULL; }
#else
  if (!g_osqp_recorded) {
    memcpy(g_Ax_last, wv_Ax_setup, sizeof g_Ax_last);
    memcpy(g_Px_last, wv_Px_setup, sizeof g_Px_last);
    g_rho_setup = wv_solver.settings->rho;
    g_max_iter_setup = wv_solver.settings->max_iter;
    g_osqp_recorded = 1;
  }
  if (WV_BUDGET_MS > 0.0) {
    /* the time per ADMM iteration, so that the first step's QPs are capped too: the
       set-up QP for fewer iterations than adaptive rho waits for (the reset below
       cold-starts the solver, so nothing of it remains) */
    wv_solver.settings->max_iter = 20;
    admm_solve(c);
    wv_solver.settings->max_iter = g_max_iter_setup;
  }
#endif
  wievle_ctrl_reset(c, x0);
  return c;
}

void wievle_ctrl_free(wievle_ctrl *c) {
  if (c == NULL) return;
  --g_instances;
#if WV_LINEAR
  dense_free(c);
#elif WV_STAGE_THREADS > 1
  pool_stop(c->workers);
#endif
  for (int t = 0; t < WV_STAGE_THREADS; ++t) {
    casadi_work *m = &c->work[t];
    free(m->arg); free(m->res); free(m->iw); free(m->w);
  }
  free(c);
}

int wievle_ctrl_horizon(void) { return WV_N; }

int wievle_ctrl_reset(wievle_ctrl *c, const double x0_in[12]) {
  /* a non-finite start would poison the warm start: start from hover at the origin */
  const double hover_state[12] = {0.0, 0.0, WV_HOVER_DEPTH, 0.0, 0.0, 0.0,
                                  0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
  int bad = !all_finite(x0_in, 12);
  const double *x0 = bad ? hover_state : x0_in;
  c->has_plan = 0;
  c->plan_index = 0;
  c->calls = 0;
  memcpy(c->t_prev, c->hover, sizeof c->t_prev);
  c->status = WIEVLE_STATUS_OK;
  c->iterations = c->qp_iterations = 0;
  c->solve_ms = 0.0;
  memset(c->d_hat, 0, sizeof c->d_hat);
  c->obs_has_prev = 0;
  memset(c->d_body, 0, sizeof c->d_body);
  memcpy(c->effort_ref, c->hover, sizeof c->effort_ref);
  c->before_has_plan = 0;
  c->before_index = 0;
  memcpy(c->before_x, x0, sizeof c->before_x);
  /* a run starts from a cold solver, whatever the previous run left in it */
  reset_solver(c, x0);
  return bad ? WIEVLE_CTRL_BAD_STATE : 0;
}

int wievle_ctrl_set_health(wievle_ctrl *c, const double health[4]) {
  if (!all_finite(health, NU)) return WIEVLE_CTRL_BAD_HEALTH;
  double lo[NU], hi[NU];
  for (int j = 0; j < NU; ++j) c->health[j] = clip(health[j], 0.0, 1.0);
  thrust_bounds(c, lo, hi);
  for (int j = 0; j < NU; ++j) c->hover[j] = clip(wv_hover_nominal[j], lo[j], hi[j]);
  return 0;
}

int wievle_ctrl_step(wievle_ctrl *c, double t, const double x[12], const double ref[4],
                     double T[4]) {
  return wievle_ctrl_step_ex(c, t, x, ref, 0, T);
}

int wievle_ctrl_step_ex(wievle_ctrl *c, double t, const double x[12], const double ref_in[4],
                        int force_fail, double T[4]) {
  double lo[NU], hi[NU];
  thrust_bounds(c, lo, hi);
  int bad = 0;
  if (!isfinite(t) || !all_finite(x, 12)) bad = WIEVLE_CTRL_BAD_STATE;
  else if (!all_finite(ref_in, 4) || fabs(ref_in[3]) > TWO_PI) bad = WIEVLE_CTRL_BAD_REFERENCE;
  if (bad) {
    for (int j = 0; j < NU; ++j) T[j] = clip(c->hover[j], lo[j], hi[j]);
    c->status = WIEVLE_STATUS_BAD_INPUT;
    return bad;
  }
  double tic = now_ms();
#if !WV_LINEAR
  c->step_tic = tic;
#endif
  c->model_ms = c->qp_ms = 0.0;
  double ref[4];
  memcpy(ref, ref_in, sizeof ref);
  /* offset-free: the disturbance estimate enters the prediction, and the effort cost is
     centred on the thrust that cancels it (controllers/disturbance.py) */
  observer_update(c, x);
  ned_to_yaw(x[5], c->d_hat[0], c->d_hat[1], c->d_body);
  c->d_body[2] = c->d_hat[2];
  c->d_body[3] = c->d_hat[3];
  for (int j = 0; j < NU; ++j) {
    double s = 0.0;
    for (int k = 0; k < 4; ++k) s += wv_B4inv[j * 4 + k] * c->d_body[k];
    c->effort_ref[j] = fmin(fmax(wv_hover_nominal[j] - s, lo[j]), hi[j]);
  }
  /* bring a far target within position_cap_m: full authority with the depth held */
  double off[3] = {ref[0] - x[0], ref[1] - x[1], ref[2] - x[2]};
  double dist = sqrt(off[0] * off[0] + off[1] * off[1] + off[2] * off[2]);
  if (dist > WV_POSITION_CAP)
    for (int j = 0; j < 3; ++j) ref[j] = x[j] + off[j] * (WV_POSITION_CAP / dist);
  /* a target outside the allowed depths is brought inside them, WV_REF_DEPTH_MARGIN away:
     resting on a soft limit, the exact penalty's kink made the plan switch between
     constrained and free every step (measured: mpc-linear 11-15 N/s RMS at a z = 0 target) */
  ref[2] = fmin(fmax(ref[2], WV_DEPTH_MIN + WV_REF_DEPTH_MARGIN),
                WV_DEPTH_MAX - WV_REF_DEPTH_MARGIN);
  int status = WIEVLE_STATUS_OK;
  int solved = solve(c, x, ref, &c->iterations, &status);
  c->solve_ms = now_ms() - tic;
  c->before_has_plan = c->has_plan;
  c->before_index = c->plan_index;
  if (c->has_plan) memcpy(c->before_plan, c->plan, sizeof c->plan);
  memcpy(c->before_x, x, sizeof c->before_x);
  int failed = !solved || (WV_BUDGET_MS > 0.0 && c->solve_ms > WV_BUDGET_MS) || force_fail;
  ++c->calls;
  if (!failed) {
    commit(c);
    plan_from_candidate(c);
    c->has_plan = 1;
    c->plan_index = 0;
    c->status = status;
  } else {
    discard(c);
    shift_or_hover(c, c->before_has_plan, c->before_index, WIEVLE_STATUS_FALLBACK_SHIFTED,
                   WIEVLE_STATUS_FALLBACK_HOVER);
  }
  emit(c, x, T);
  return failed ? WIEVLE_CTRL_FALLBACK : WIEVLE_CTRL_SOLVED;
}

void wievle_ctrl_overrun(wievle_ctrl *c, double T[4]) {
  c->has_plan = 0;   /* the plan of the late solve never acted */
  shift_or_hover(c, c->before_has_plan, c->before_index, WIEVLE_STATUS_OVERRUN_SHIFTED,
                 WIEVLE_STATUS_OVERRUN_HOVER);
  emit(c, c->before_x, T);
}

void wievle_ctrl_info(const wievle_ctrl *c, int *status, int *iterations, int *qp_iterations,
                      double *solve_ms) {
  *status = c->status;
  *iterations = c->iterations;
  *qp_iterations = c->qp_iterations;
  *solve_ms = c->solve_ms;
}

void wievle_ctrl_timing(const wievle_ctrl *c, double *model_ms, double *qp_ms) {
  *model_ms = c->model_ms;
  *qp_ms = c->qp_ms;
}

int wievle_ctrl_plan(const wievle_ctrl *c, double *plan, int *index) {
  if (!c->has_plan) return 0;
  memcpy(plan, c->plan, sizeof c->plan);
  *index = c->plan_index;
  return 1;
}

void wievle_ctrl_disturbance(const wievle_ctrl *c, double d[4]) {
  memcpy(d, c->d_hat, sizeof c->d_hat);
}

#ifdef WV_TEST_HOOKS
/* Test hook (built only with -DWV_TEST_HOOKS): the next update of OSQP's matrices fails. */
void wievle_ctrl_test_fail_next_update(wievle_ctrl *c) { c->fail_next_update = 1; }
#endif
