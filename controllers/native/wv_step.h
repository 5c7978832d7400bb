/* What the files of the step share (not part of the API): the controller's workspace, the
 * interface of the QP solver's part and small helpers.
 *
 * The step: wievle_ctrl.c (the API, observer, reference governor, fallback chain, thrust
 * bounds), one QP solver's part, wv_osqp.c (the nonlinear MPCs: SQP on the sparse QP,
 * OSQP) with wv_stages.c (the shooting map's stages, threads) or wv_daqp.c (the linear MPC:
 * the condensed QP, DAQP). All of a controller's state is in its struct wievle_ctrl and
 * the solver part it points to, allocated by wievle_ctrl_new: two controllers in one
 * program share nothing but the constant tables.
 */
#ifndef WV_STEP_H
#define WV_STEP_H

#define _POSIX_C_SOURCE 200112L   /* clock_gettime, pthreads */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "wievle_ctrl.h"
#include "wv_data.h"
#include "wv_model.h"

#define NU 4
#define TWO_PI 6.283185307179586

/* CasADi work memory for one caller of the generated functions. */
typedef struct {
  casadi_int *iw;
  double *w;
  const double **arg;
  double **res;
} casadi_work;

/* The QP solver's part of the workspace (wv_osqp.c or wv_daqp.c). */
struct wv_solver;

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
  /* before the last step's decision (for overrun) */
  int before_has_plan, before_index;
  double before_plan[WV_N * NU], before_x[12];
  /* statistics */
  int status, iterations, qp_iterations;
  double step_tic;                         /* when this step began [ms] */
  double solve_ms, model_ms, qp_ms;        /* the step, its model evaluations, its QPs */
  casadi_work work;                        /* the step's CasADi work memory */
  struct wv_solver *qp;
#ifdef WV_TEST_HOOKS
  int fail_next_update;                    /* the solver's next matrix update is refused */
#endif
};

/* ---- the QP solver's part: each of wv_osqp.c, wv_daqp.c defines these ---- */
/* Allocates and sets up c->qp; returns 0 when out of memory or the set-up failed. */
int  wv_solver_new(wievle_ctrl *c);
void wv_solver_free(wievle_ctrl *c);
/* Largest CasADi work (arg, res, iw, w) of the generated functions the solver calls. */
void wv_solver_work_need(casadi_int sz[4]);
/* The plan at estimate x for the governed reference ref: 1 with its inputs in c->cand_u
   (c->has_cand), 0 when the QP failed; sets c->iterations, c->qp_iterations, and *status
   on success. */
int  wv_solve(wievle_ctrl *c, const double x[12], const double ref[4], int *status);
/* The candidate is applied (commit) or not (discard: the last plan shifted once more). */
void wv_commit(wievle_ctrl *c);
void wv_discard(wievle_ctrl *c);
/* A cold solver for a run from x0. */
void wv_reset_solver(wievle_ctrl *c, const double x0[12]);

/* ---- shared by the step's files (wievle_ctrl.c) ---- */
/* the 4-DOF state [x y z psi u v w r] inside the 6-DOF one */
extern const int wv_dof4[8];
/* Soft rows G p + s >= g per stage (controllers/linear_mpc.py, soft_rows). */
void wv_soft_rows(const double *xy, double *G, double *g);
/* The largest work (arg, res, iw, w) of sz and one function's. */
void wv_work_need(casadi_int a, casadi_int r, casadi_int i, casadi_int w, casadi_int sz[4]);
/* Allocates m for the sizes sz; returns 0 when out of memory (free with wv_work_free). */
int  wv_work_alloc(casadi_work *m, const casadi_int sz[4]);
void wv_work_free(casadi_work *m);

#ifdef WV_TEST_HOOKS
/* Test hook: the solver's next update of its matrices is refused, as data the solver
   cannot use would be. */
void wievle_ctrl_test_fail_next_update(wievle_ctrl *c);
/* Test hook (nonlinear MPC): fail != 0 makes the stage threads of the controllers made
   next fail to start, as pthread_create can. */
void wievle_ctrl_test_threads_fail(int fail);
#endif

/* ---- small helpers ---- */
static inline double clip(double v, double lo, double hi) {
  return v < lo ? lo : (v > hi ? hi : v);
}

static inline double now_ms(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return 1e3 * (double)ts.tv_sec + 1e-6 * (double)ts.tv_nsec;
}

static inline void thrust_bounds(const wievle_ctrl *c, double lo[NU], double hi[NU]) {
  for (int i = 0; i < NU; ++i) {
    lo[i] = WV_T_REV * c->health[i];
    hi[i] = WV_T_FWD * c->health[i];
  }
}

/* The first input's bounds [lo, hi]: within the box and within the rate limit of the last
   thrust prev, or the box's nearest point to it when a health drop put prev out of reach. */
static inline void rate_window(double prev, double *lo, double *hi) {
  double box_lo = *lo, box_hi = *hi;
  *lo = fmin(fmax(box_lo, prev - WV_RATE_LIMIT_N), box_hi);
  *hi = fmax(fmin(box_hi, prev + WV_RATE_LIMIT_N), box_lo);
}

/* R(psi)^T [x, y] and R(psi) [x, y]: a horizontal vector from NED into the axes of a level
   vehicle at heading psi, and back (models/rotations.py, ned_to_yaw / yaw_to_ned). */
static inline void ned_to_yaw(double psi, double x, double y, double out[2]) {
  double c = cos(psi), s = sin(psi);
  out[0] = c * x + s * y;
  out[1] = -s * x + c * y;
}

static inline void yaw_to_ned(double psi, double x, double y, double out[2]) {
  double c = cos(psi), s = sin(psi);
  out[0] = c * x - s * y;
  out[1] = s * x + c * y;
}

static inline int all_finite(const double *v, int n) {
  for (int i = 0; i < n; ++i)
    if (!isfinite(v[i])) return 0;
  return 1;
}

#endif /* WV_STEP_H */
