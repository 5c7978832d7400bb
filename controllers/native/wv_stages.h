/* The shooting map's stages for the nonlinear MPC (wv_osqp.c), each evaluated on its own:
 * shared among WV_STAGE_THREADS threads (the step's and a pool of its controller's). */
#ifndef WV_STAGES_H
#define WV_STAGES_H

#include "wv_step.h"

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

/* A controller's stage evaluator: the other threads' CasADi work memory and the threads. */
typedef struct wv_stages wv_stages;

/* NULL when out of memory; a thread that cannot start leaves its stages to the step. */
wv_stages *wv_stages_new(void);
void wv_stages_free(wv_stages *st);
/* F (and with jac the Jacobians A, B and F0) of the stages at x_0, X[:-1] (xs: scratch of
   N nx), U (z's inputs) under the disturbance d; step: the calling thread's work memory.
   Adds the time taken to *model_ms. */
void wv_eval_stages(wv_stages *st, casadi_work *step, int jac, const double *x0,
                    const double *z, const double *d, double *xs, double *F, double *A,
                    double *B, double *F0, double *model_ms);

#endif /* WV_STAGES_H */
