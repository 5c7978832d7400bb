/* The linear MPC's QP solver part (wv_step.h): controllers/linear_mpc.py, LinearMPC.
 * Error state in the current-yaw frame, e+ = Ad e + Bd u + Ed d_body, u = T - T_hover,
 * condensed (controllers/condensing.py) into a dense QP in w = [U, S]: 1/2 w'Hw + f'w,
 * simple bounds on w, general rows [soft rows; rate rows]; solved by DAQP (daqp/,
 * vendored) warm-started with the last working set.
 */
#include "wv_step.h"

#include "daqp/include/api.h"
#include "daqp/include/daqp.h"
#include "daqp/include/utils.h"   /* daqp_update_ldp */

#define NUU (WV_N * NU)   /* inputs in w; the slacks follow */

/* Walls and blocks turn with the error frame (and blocks move with the plan): only then do
   the soft rows' coefficients change from step to step; the depth and rate rows are fixed. */
#define ROWS_CHANGE (WV_NWALLS + WV_NBOXES > 0)

struct wv_solver {
  /* the condensed QP in w = [U, S] and DAQP's workspace */
  DAQPWorkspace daqp;
  DAQPSettings daqp_settings;
  DAQPProblem problem;
  double H[WV_NW * WV_NW], f[WV_NW], A[WV_NGEN * WV_NW], A_last[WV_NGEN * WV_NW];
  double bu[WV_NW + WV_NGEN], bl[WV_NW + WV_NGEN], w_opt[WV_NW], lam[WV_NW + WV_NGEN];
  int sense[WV_NW + WV_NGEN], has_daqp;
  int A_known;                             /* A_last is the A DAQP holds */
  double world_xy[WV_N * 2], cand_world[WV_N * 2];   /* predicted positions (soft rows) */
  double Gw[WV_N * WV_NS * 3], g[WV_N * WV_NS];       /* the soft rows in earth axes */
};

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

/* The error state e0 at the estimate x for the reference ref; the gradient f and the
   simple bounds (thrust box with health, the first input within the rate of the last
   thrust, slacks >= 0). */
static void dense_cost_bounds(wievle_ctrl *c, const double x[12], const double ref[4],
                              double e0[8]) {
  struct wv_solver *qp = c->qp;
  ned_to_yaw(x[5], x[0] - ref[0], x[1] - ref[1], e0);
  e0[2] = x[2] - ref[2];
  e0[3] = wrap_angle(x[5] - ref[3]);
  for (int i = 0; i < 4; ++i) e0[4 + i] = x[wv_dof4[4 + i]];
  const double *d = c->d_body;
  /* gradient: f_U = F_e0 e0 + F_d d + q_U (effort centred on T_ref, rate on T_prev) */
  for (int i = 0; i < NUU; ++i) {
    double s = 0.0;
    for (int j = 0; j < 8; ++j) s += wv_f_e0[i * 8 + j] * e0[j];
    for (int j = 0; j < 4; ++j) s += wv_f_d[i * 4 + j] * d[j];
    int k = i / NU, j = i % NU;
    s -= 2.0 * WV_EFFORT_WEIGHT * (c->effort_ref[j] - wv_hover_nominal[j]);
    if (k == 0) s -= 2.0 * WV_RATE_WEIGHT * (c->t_prev[j] - wv_hover_nominal[j]);
    qp->f[i] = s;
  }
  for (int i = NUU; i < WV_NW; ++i) qp->f[i] = WV_SLACK_L1;
  double lo_t[NU], hi_t[NU];
  thrust_bounds(c, lo_t, hi_t);
  for (int k = 0; k < WV_N; ++k)
    for (int j = 0; j < NU; ++j) {
      qp->bl[k * NU + j] = lo_t[j] - wv_hover_nominal[j];
      qp->bu[k * NU + j] = hi_t[j] - wv_hover_nominal[j];
    }
  if (WV_RATE_LIMIT_N > 0.0)
    for (int j = 0; j < NU; ++j)
      rate_window(c->t_prev[j] - wv_hover_nominal[j], &qp->bl[j], &qp->bu[j]);
  for (int i = NUU; i < WV_NW; ++i) { qp->bl[i] = 0.0; qp->bu[i] = DAQP_INF; }
}

/* The general rows' bounds, and with `rows` their coefficients A too: soft rows in earth
   coordinates, p = p_ref + R e: G_e = G_world [R, 0; 0, 1], on the condensed positions
   p_k = P0_k e0 + PU_k U + PD_k d; then the rate rows. */
static void dense_rows(wievle_ctrl *c, const double x[12], const double ref[4], int rows,
                       const double e0[8]) {
  struct wv_solver *qp = c->qp;
  const double *d = c->d_body;
  wv_soft_rows(qp->world_xy, qp->Gw, qp->g);
  if (rows) memset(qp->A, 0, sizeof qp->A);
  for (int r = 0; r < WV_N * WV_NS; ++r) {
    const double *gw = qp->Gw + 3 * r;
    double Gr[3], *row = qp->A + r * WV_NW;
    ned_to_yaw(x[5], gw[0], gw[1], Gr);   /* the row times R: R^T applied to it */
    Gr[2] = gw[2];
    double rhs = qp->g[r] - (gw[0] * ref[0] + gw[1] * ref[1] + gw[2] * ref[2]);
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
    qp->bl[WV_NW + r] = daqp_bound(rhs);
    qp->bu[WV_NW + r] = DAQP_INF;
  }
  for (int r = 0; r < WV_N_RATE; ++r) {   /* -rate <= u_{k+1} - u_k <= rate, k = 0..N-2 */
    if (rows) {
      double *row = qp->A + (WV_N * WV_NS + r) * WV_NW;
      row[NU + r] = 1.0;
      row[r] = -1.0;
    }
    qp->bl[WV_NW + WV_N * WV_NS + r] = -WV_RATE_LIMIT_N;
    qp->bu[WV_NW + WV_N * WV_NS + r] = WV_RATE_LIMIT_N;
  }
}

/* The QP's data at the estimate x and reference ref: f and the bounds, and with `rows` the
   general rows A too (H is constant). */
static void dense_data(wievle_ctrl *c, const double x[12], const double ref[4], int rows,
                       double e0[8]) {
  dense_cost_bounds(c, x, ref, e0);
  dense_rows(c, x, ref, rows, e0);
}

/* DAQP's update of the QP's data (mask: which); with WV_TEST_HOOKS, c->fail_next_update
   makes it refuse the next one. */
static int ldp_update(wievle_ctrl *c, int mask) {
#ifdef WV_TEST_HOOKS
  if (c->fail_next_update) { c->fail_next_update = 0; return -1; }
#endif
  return daqp_update_ldp(mask, &c->qp->daqp, &c->qp->problem);
}

/* DAQP's solve of the QP in qp (the rows sent when they are not those it holds); returns
   1 with the solution in w_opt. */
static int dense_solve(wievle_ctrl *c) {
  struct wv_solver *qp = c->qp;
  int mask = DAQP_UPDATE_v | DAQP_UPDATE_d;
  int new_A = ROWS_CHANGE && (!qp->A_known || memcmp(qp->A, qp->A_last, sizeof qp->A) != 0);
  if (new_A) mask |= DAQP_UPDATE_M;
  DAQPResult res;
  res.x = qp->w_opt;
  res.lam = qp->lam;
  int flag = ldp_update(c, mask);
  if (new_A) {   /* the record follows what DAQP holds: after a refusal, send A again */
    qp->A_known = flag >= 0;
    if (qp->A_known) memcpy(qp->A_last, qp->A, sizeof qp->A);
  }
  if (flag >= 0) daqp_solve(&res, &qp->daqp);
  if (flag < 0 || res.exitflag < 0 || !all_finite(qp->w_opt, WV_NW)) {
    reset_daqp_workspace(&qp->daqp);   /* a failed solve leaves no working set to reuse */
    return 0;
  }
  c->iterations = c->qp_iterations = res.iter;
  return 1;
}

int wv_solve(wievle_ctrl *c, const double x[12], const double ref[4], int *status) {
  struct wv_solver *qp = c->qp;
  double e0[8], tic = now_ms();
  dense_data(c, x, ref, ROWS_CHANGE, e0);
  *status = WIEVLE_STATUS_OK;
  c->iterations = c->qp_iterations = 0;
  c->has_cand = 0;
  int ok = all_finite(qp->f, WV_NW) && (!ROWS_CHANGE || all_finite(qp->A, WV_NGEN * WV_NW))
           && dense_solve(c);
  c->qp_ms += now_ms() - tic;
  if (!ok) return 0;
  memcpy(c->cand_u, qp->w_opt, sizeof c->cand_u);
  for (int k = 0; k < WV_N; ++k) {   /* predicted earth positions: p_ref + R e */
    double pw[2];
    yaw_to_ned(x[5], stage_position(k, 0, e0, c->d_body, qp->w_opt),
               stage_position(k, 1, e0, c->d_body, qp->w_opt), pw);
    qp->cand_world[2 * k] = ref[0] + pw[0];
    qp->cand_world[2 * k + 1] = ref[1] + pw[1];
  }
  c->has_cand = 1;
  return 1;
}

static void shift_world(double *w) {
  memmove(w, w + 2, sizeof(double) * 2 * (WV_N - 1));
}

void wv_commit(wievle_ctrl *c) {
  memcpy(c->qp->world_xy, c->qp->cand_world, sizeof c->qp->world_xy);
  shift_world(c->qp->world_xy);
}

void wv_discard(wievle_ctrl *c) { shift_world(c->qp->world_xy); }

void wv_reset_solver(wievle_ctrl *c, const double x0[12]) {
  struct wv_solver *qp = c->qp;
  if (qp->has_daqp) reset_daqp_workspace(&qp->daqp);
  for (int k = 0; k < WV_N; ++k) { qp->world_xy[2 * k] = x0[0]; qp->world_xy[2 * k + 1] = x0[1]; }
}

void wv_solver_work_need(casadi_int sz[4]) { (void)sz; /* no generated function */ }

int wv_solver_new(wievle_ctrl *c) {
  struct wv_solver *qp = (struct wv_solver *)calloc(1, sizeof *qp);
  c->qp = qp;
  if (qp == NULL) return 0;
  const double x0[12] = {0.0, 0.0, WV_HOVER_DEPTH, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
  double e0[8], ref[4] = {x0[0], x0[1], x0[2], x0[5]};
  memcpy(qp->H, wv_H, sizeof qp->H);
  dense_data(c, x0, ref, 1, e0);   /* any valid data: the steps update f and the bounds */
  qp->problem.n = WV_NW;
  qp->problem.m = WV_NW + WV_NGEN;
  qp->problem.ms = WV_NW;
  qp->problem.H = qp->H; qp->problem.f = qp->f; qp->problem.A = qp->A;
  qp->problem.bupper = qp->bu; qp->problem.blower = qp->bl; qp->problem.sense = qp->sense;
  qp->problem.break_points = NULL; qp->problem.nh = 0; qp->problem.problem_type = 0;
  daqp_default_settings(&qp->daqp_settings);
  qp->daqp_settings.iter_limit = WV_QP_ITER_LIMIT;
  /* a dead thruster's box [0, 0] is an equality: keep it in the working set instead of
     eliminating it (the elimination allocates; the step must not) */
  qp->daqp_settings.eq_reduction = DAQP_EQ_REDUCTION_OFF;
  qp->daqp.settings = &qp->daqp_settings;
  if (setup_daqp(&qp->problem, &qp->daqp, NULL) < 0) return 0;
  memcpy(qp->A_last, qp->A, sizeof qp->A);
  qp->A_known = 1;
  qp->has_daqp = 1;
  return 1;
}

void wv_solver_free(wievle_ctrl *c) {
  struct wv_solver *qp = c->qp;
  if (qp == NULL) return;
  if (qp->has_daqp) {
    qp->daqp.settings = NULL;   /* ours, not DAQP's to free */
    free_daqp_workspace(&qp->daqp);
    free_daqp_ldp(&qp->daqp);
  }
  free(qp);
  c->qp = NULL;
}
