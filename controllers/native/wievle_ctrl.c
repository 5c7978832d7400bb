/* The WIEVLE MPC step in C: see wievle_ctrl.h for the API and
 * controllers/linear_mpc.py, controllers/nmpc.py (wievle-ocp) for the formulation.
 *
 * This file: the API, the disturbance observer, the reference governor, the fallback chain
 * and the thrust bounds with health, the same for every controller. wv_step.h has the
 * workspace and the interface of the QP solver's part (wv_osqp.c, nonlinear MPC; wv_daqp.c,
 * linear MPC); wv_data.h (generated per controller) fixes the problem: sizes, weights,
 * bounds, the constraint pattern, walls and blocks; wv_model.h (CasADi code generation)
 * the observer's one-step prediction and the shooting map.
 */
#include "wv_step.h"

const int wv_dof4[8] = {0, 1, 2, 5, 6, 7, 8, 11};

/* ------------------------------------------------------------------ observer */
#if WV_OBSERVER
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
#endif

/* controllers/disturbance.py, DisturbanceObserver.update */
static void observer_update(wievle_ctrl *c, const double x_hat[12]) {
#if WV_OBSERVER
  if (!c->obs_has_prev) return;
  double predicted[8], J[16];   /* J: d nu+ / d T, column-major (CasADi) */
  casadi_work *m = &c->work;
  m->arg[0] = c->obs_x; m->arg[1] = c->obs_T; m->arg[2] = c->d_hat;
  m->res[0] = predicted; m->res[1] = J;
  double tic = now_ms();
  wv_obs(m->arg, m->res, m->iw, m->w, 0);
  c->model_ms += now_ms() - tic;
  double nu_error[4];
  for (int i = 0; i < 4; ++i) nu_error[i] = x_hat[wv_dof4[4 + i]] - predicted[4 + i];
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
  for (int i = 0; i < 8; ++i) c->obs_x[i] = x_hat[wv_dof4[i]];
  for (int i = 0; i < 4; ++i)   /* the RK4 sub-steps are stable within the bounds */
    c->obs_x[4 + i] = clip(c->obs_x[4 + i], -wv_obs_nu_max[i], wv_obs_nu_max[i]);
  memcpy(c->obs_T, T, sizeof(double) * NU);
  c->obs_has_prev = 1;
#else
  (void)c; (void)x_hat; (void)T;
#endif
}

/* ------------------------------------------------------------------ soft rows */
/* Soft rows G p + s >= g per stage (controllers/linear_mpc.py, soft_rows): depth,
   walls, blocks (smooth maximum of the face distances, linearised at xy). */
void wv_soft_rows(const double *xy, double *G, double *g) {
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

/* ------------------------------------------------------------------ CasADi work memory */
void wv_work_need(casadi_int a, casadi_int r, casadi_int i, casadi_int w, casadi_int sz[4]) {
  if (a > sz[0]) sz[0] = a;
  if (r > sz[1]) sz[1] = r;
  if (i > sz[2]) sz[2] = i;
  if (w > sz[3]) sz[3] = w;
}

int wv_work_alloc(casadi_work *m, const casadi_int sz[4]) {
  m->arg = (const double **)calloc((size_t)sz[0] + 1, sizeof(double *));
  m->res = (double **)calloc((size_t)sz[1] + 1, sizeof(double *));
  m->iw = (casadi_int *)calloc((size_t)sz[2] + 1, sizeof(casadi_int));
  m->w = (double *)calloc((size_t)sz[3] + 1, sizeof(double));
  return m->arg && m->res && m->iw && m->w;
}

void wv_work_free(casadi_work *m) {
  free((void *)m->arg); free(m->res); free(m->iw); free(m->w);
}

/* The step's own work memory: the observer's and the solver's functions. */
static int step_work_alloc(casadi_work *m) {
  casadi_int sz[4] = {0, 0, 0, 0};
#if WV_OBSERVER
  casadi_int a, r, i, w;
  wv_obs_work(&a, &r, &i, &w);
  wv_work_need(a, r, i, w, sz);
#endif
  wv_solver_work_need(sz);
  return wv_work_alloc(m, sz);
}

/* ------------------------------------------------------------------ HorizonController */
/* the plan's thrusts (linear MPC: u + T_hover) */
static void plan_from_candidate(wievle_ctrl *c) {
  for (int k = 0; k < WV_N; ++k)
    for (int j = 0; j < NU; ++j)
      c->plan[k * NU + j] = c->cand_u[k * NU + j] + (WV_LINEAR ? wv_hover_nominal[j] : 0.0);
}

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

wievle_ctrl *wievle_ctrl_new(void) {
  wievle_ctrl *c = (wievle_ctrl *)calloc(1, sizeof(wievle_ctrl));
  if (c == NULL) return NULL;
  for (int j = 0; j < NU; ++j) c->health[j] = 1.0;
  memcpy(c->hover, wv_hover_nominal, sizeof c->hover);
  memcpy(c->t_prev, c->hover, sizeof c->t_prev);
  memcpy(c->effort_ref, c->hover, sizeof c->effort_ref);
  if (!step_work_alloc(&c->work) || !wv_solver_new(c)) {
    wievle_ctrl_free(c);
    return NULL;
  }
  double x0[12] = {0.0, 0.0, WV_HOVER_DEPTH, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
  wievle_ctrl_reset(c, x0);
  return c;
}

void wievle_ctrl_free(wievle_ctrl *c) {
  if (c == NULL) return;
  wv_solver_free(c);
  wv_work_free(&c->work);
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
  c->has_cand = 0;
  /* a run starts from a cold solver, whatever the previous run left in it */
  wv_reset_solver(c, x0);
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

/* Offset-free: the disturbance estimate enters the prediction (in the body axes of the
   current heading), and the effort cost is centred on the thrust that cancels it
   (controllers/disturbance.py). */
static void disturbance_terms(wievle_ctrl *c, const double x[12]) {
  double lo[NU], hi[NU];
  thrust_bounds(c, lo, hi);
  observer_update(c, x);
  ned_to_yaw(x[5], c->d_hat[0], c->d_hat[1], c->d_body);
  c->d_body[2] = c->d_hat[2];
  c->d_body[3] = c->d_hat[3];
  for (int j = 0; j < NU; ++j) {
    double s = 0.0;
    for (int k = 0; k < 4; ++k) s += wv_B4inv[j * 4 + k] * c->d_body[k];
    c->effort_ref[j] = fmin(fmax(wv_hover_nominal[j] - s, lo[j]), hi[j]);
  }
}

/* The reference governor (controllers/nmpc_reference.py, governed_reference). */
static void govern(const double x[12], const double ref_in[4], double ref[4]) {
  memcpy(ref, ref_in, sizeof(double) * 4);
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
}

/* Bad input answers the hover trim and changes nothing; returns its code (0: good). */
static int refuse_bad_input(wievle_ctrl *c, double t, const double x[12],
                            const double ref[4], double T[4]) {
  int bad = 0;
  if (!isfinite(t) || !all_finite(x, 12)) bad = WIEVLE_CTRL_BAD_STATE;
  else if (!all_finite(ref, 4) || fabs(ref[3]) > TWO_PI) bad = WIEVLE_CTRL_BAD_REFERENCE;
  if (bad) {
    double lo[NU], hi[NU];
    thrust_bounds(c, lo, hi);
    for (int j = 0; j < NU; ++j) T[j] = clip(c->hover[j], lo[j], hi[j]);
    c->status = WIEVLE_STATUS_BAD_INPUT;
  }
  return bad;
}

int wievle_ctrl_step_ex(wievle_ctrl *c, double t, const double x[12], const double ref_in[4],
                        int force_fail, double T[4]) {
  int bad = refuse_bad_input(c, t, x, ref_in, T);
  if (bad) return bad;
  double tic = now_ms();
  c->step_tic = tic;
  c->model_ms = c->qp_ms = 0.0;
  disturbance_terms(c, x);
  double ref[4];
  govern(x, ref_in, ref);
  int status = WIEVLE_STATUS_OK;
  int solved = wv_solve(c, x, ref, &status);
  c->solve_ms = now_ms() - tic;
  c->before_has_plan = c->has_plan;
  c->before_index = c->plan_index;
  if (c->has_plan) memcpy(c->before_plan, c->plan, sizeof c->plan);
  memcpy(c->before_x, x, sizeof c->before_x);
  int failed = !solved || (WV_BUDGET_MS > 0.0 && c->solve_ms > WV_BUDGET_MS) || force_fail;
  ++c->calls;
  if (!failed) {
    wv_commit(c);
    plan_from_candidate(c);
    c->has_plan = 1;
    c->plan_index = 0;
    c->status = status;
  } else {
    wv_discard(c);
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
void wievle_ctrl_test_fail_next_update(wievle_ctrl *c) { c->fail_next_update = 1; }
#endif
