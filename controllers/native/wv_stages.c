/* The shooting map's stages (wv_stages.h): wv_F_val / wv_F_jac are one stage's functions;
 * stage k maps x_k (x_0, then X[:-1]) and u_k under d to F, and A, B, F0 with jac.
 *
 * With WV_STAGE_THREADS > 1 each controller starts WV_STAGE_THREADS - 1 threads in
 * wievle_ctrl_new (the step neither allocates nor starts threads) and hands each its range
 * of the Jacobians' stages. After a fork() only the forking thread exists in the child:
 * the pool of a parent's controller is then stale (its generation is not the process's
 * fork count), and the step evaluates every range itself. The fork count is the one
 * variable of the process rather than of a controller: it counts the process's forks.
 */
#include "wv_stages.h"

#if WV_STAGE_THREADS > 1
#include <pthread.h>
#endif

#define U0 (WV_N * WV_NX)

#ifdef WV_TEST_HOOKS
/* Test builds only: the stage threads of the controllers made next fail to start. */
static int test_threads_fail = 0;
void wievle_ctrl_test_threads_fail(int fail) { test_threads_fail = fail; }
#endif

typedef struct {
  casadi_work *m;
  int jac, k0, k1;
  const double *xs, *u, *d;
  double *F, *A, *B, *F0;
} stage_range;

static void *eval_range(void *arg) {
  const stage_range *r = (const stage_range *)arg;
  casadi_work *m = r->m;
  for (int k = r->k0; k < r->k1; ++k) {
    m->arg[0] = r->xs + k * WV_NX; m->arg[1] = r->u + k * NU; m->arg[2] = r->d;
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
struct stage_worker {
  pthread_t thread;
  pthread_mutex_t lock;
  pthread_cond_t wake;
  const stage_range *job;   /* the range to evaluate; NULL: none */
  int busy, quit, started;
  int has_lock, has_wake;   /* the mutex and the condition were initialised */
};

struct wv_stages {
  int generation;           /* fork_generation when the threads were started */
  casadi_work work[WV_STAGE_THREADS - 1];
  struct stage_worker w[WV_STAGE_THREADS - 1];
};

static volatile int fork_generation = 0;
static int fork_counted = 0;   /* the count is kept (pthread_atfork succeeded) */
static pthread_once_t fork_once = PTHREAD_ONCE_INIT;
static void count_fork(void) { ++fork_generation; }
static void count_forks(void) { fork_counted = pthread_atfork(NULL, NULL, count_fork) == 0; }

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

static int thread_work_alloc(casadi_work *m) {
  casadi_int sz[4] = {0, 0, 0, 0};
  wv_solver_work_need(sz);
  return wv_work_alloc(m, sz);
}

/* Starts worker t, unless forks cannot be counted (a child could then wait on its
   parent's threads) or the mutex, condition or thread cannot be made. */
static void worker_start(struct stage_worker *w) {
  if (!fork_counted) return;
  w->has_lock = pthread_mutex_init(&w->lock, NULL) == 0;
  w->has_wake = w->has_lock && pthread_cond_init(&w->wake, NULL) == 0;
#ifdef WV_TEST_HOOKS
  if (test_threads_fail) return;   /* as pthread_create failing (EAGAIN) */
#endif
  w->started = w->has_wake && pthread_create(&w->thread, NULL, worker_main, w) == 0;
}

wv_stages *wv_stages_new(void) {
  wv_stages *st = (wv_stages *)calloc(1, sizeof *st);
  if (st == NULL) return NULL;
  int ok = pthread_once(&fork_once, count_forks) == 0;
  for (int t = 0; t < WV_STAGE_THREADS - 1; ++t) ok = thread_work_alloc(&st->work[t]) && ok;
  if (!ok) { wv_stages_free(st); return NULL; }
  st->generation = fork_generation;
  for (int t = 0; t < WV_STAGE_THREADS - 1; ++t) worker_start(&st->w[t]);
  return st;
}

void wv_stages_free(wv_stages *st) {
  if (st == NULL) return;
  if (st->generation == fork_generation)   /* a parent's threads are not ours to join */
    for (int t = 0; t < WV_STAGE_THREADS - 1; ++t) {
      struct stage_worker *w = &st->w[t];
      if (w->started) {
        pthread_mutex_lock(&w->lock);
        w->quit = 1;
        pthread_cond_broadcast(&w->wake);
        pthread_mutex_unlock(&w->lock);
        pthread_join(w->thread, NULL);
      }
      if (w->has_wake) pthread_cond_destroy(&w->wake);
      if (w->has_lock) pthread_mutex_destroy(&w->lock);
    }
  for (int t = 0; t < WV_STAGE_THREADS - 1; ++t) wv_work_free(&st->work[t]);
  free(st);
}

/* The ranges 1.. to the live workers, range 0 here, then the ranges no worker took
   here too, and a wait for the others (the results are the same either way). */
static void eval_shared(wv_stages *st, const stage_range *ranges, int parts) {
  int handed[WV_STAGE_THREADS] = {0};
  const int live = st->generation == fork_generation;
  for (int t = 1; t < parts; ++t) {
    struct stage_worker *w = &st->w[t - 1];
    if (!live || !w->started) continue;
    pthread_mutex_lock(&w->lock);
    w->job = &ranges[t];
    w->busy = 1;
    pthread_cond_broadcast(&w->wake);
    pthread_mutex_unlock(&w->lock);
    handed[t] = 1;
  }
  eval_range((void *)&ranges[0]);
  for (int t = 1; t < parts; ++t) {
    if (!handed[t]) { eval_range((void *)&ranges[t]); continue; }
    struct stage_worker *w = &st->w[t - 1];
    pthread_mutex_lock(&w->lock);
    while (w->busy) pthread_cond_wait(&w->wake, &w->lock);
    pthread_mutex_unlock(&w->lock);
  }
}
#else
struct wv_stages {
  int unused;   /* one thread: nothing of its own */
};

wv_stages *wv_stages_new(void) { return (wv_stages *)calloc(1, sizeof(wv_stages)); }

void wv_stages_free(wv_stages *st) { free(st); }
#endif

void wv_eval_stages(wv_stages *st, casadi_work *step, int jac, const double *x0,
                    const double *z, const double *d, double *xs, double *F, double *A,
                    double *B, double *F0, double *model_ms) {
  memcpy(xs, x0, sizeof(double) * WV_NX);
  memcpy(xs + WV_NX, z, sizeof(double) * (WV_N - 1) * WV_NX);
  double tic = now_ms();
  const int parts = jac ? WV_STAGE_THREADS : 1;
  stage_range ranges[WV_STAGE_THREADS];
  for (int t = 0; t < parts; ++t)
    ranges[t] = (stage_range){t == 0 ? step : NULL, jac, t * WV_N / parts,
                              (t + 1) * WV_N / parts, xs, z + U0, d, F, A, B, F0};
#if WV_STAGE_THREADS > 1
  for (int t = 1; t < parts; ++t) ranges[t].m = &st->work[t - 1];
  eval_shared(st, ranges, parts);
#else
  (void)st;
  eval_range((void *)&ranges[0]);
#endif
  *model_ms += now_ms() - tic;
}
