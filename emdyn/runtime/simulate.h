/*
 * simulate.h -- one whole simulation of a generated model, in C.
 *
 * Binds a generated emdyn_model to the BDF integrator: evaluates the driver inputs
 * u(t) from signals on the current segment's smooth branch, calls the CasADi
 * residual, scatters the sparse Newton matrix into the integrator's dense one, and
 * after integration evaluates the named outputs at every output time. Python calls
 * emdyn_simulate_ex once per simulation (once per sample in a closed loop); the
 * standalone programs/main.c calls emdyn_simulate.
 */
#ifndef EMDYN_SIMULATE_H
#define EMDYN_SIMULATE_H

#include "bdf.h"
#include "emdyn_model.h"

/* Defaults of the standalone programs and of the Python API, which reads them from this
 * header (emdyn/sim/options.py). Closed loops: the corrector iterates until every closure row
 * is below EMDYN_DEFAULT_CONSTRAINT_TOL [m, rad, m/s, rad/s]. Output grid of a spacing
 * dt: k dt while below t_end, then t_end; a remainder under EMDYN_GRID_SLACK intervals
 * counts as none. */
#define EMDYN_DEFAULT_CONSTRAINT_TOL 1e-11
#define EMDYN_GRID_SLACK 1e-9
/* Most output intervals of a grid, which then has one time more (programs/main.c and
 * emdyn/sim/options.py both count intervals; 10 million rows of robot3's 45 outputs
 * are 3.6 GB). */
#define EMDYN_MAX_OUTPUT_TIMES 10000000

#ifdef __cplusplus
extern "C" {
#endif

/*
 * Integrate model m from t0 over the n_out times t_out.
 *   p        np parameters (NULL: m->p_default)
 *   inputs   nu signals (NULL: m->inputs)
 *   opt      integrator options; its tstops should hold the inputs' breakpoints
 *   x, xd    in: initial state (and derivative guess); out: state reached
 *   x_out    n_out*nx, xd_out n_out*nx (may be NULL), y_out n_out*ny (may be NULL)
 *   n_done   outputs written, valid on failure too
 * Returns a bdf_status; msg names time and reason on failure.
 */
int emdyn_simulate(const emdyn_model *m, const double *p, const emdyn_signal *const *inputs,
                   const bdf_options *opt, double t0, double *x, double *xd,
                   int n_out, const double *t_out, double *x_out, double *xd_out, double *y_out,
                   int *n_done, bdf_stats *stats, char *msg, int msg_len);

/* Evaluate the outputs y (ny) at one point; returns 0 on success. */
int emdyn_eval_outputs(const emdyn_model *m, const double *p, const emdyn_signal *const *inputs,
                       double t, int side, const double *x, const double *xd, double *y);

/* The outputs y (n_out*ny) at n_out states of a run (t_out, x_out, xd_out as
 * emdyn_simulate wrote them, t_out non-decreasing; t0 and opt as given to it: opt's tstops make outputs at
 * an interior breakpoint see the inputs' left limit, like the states, and its
 * tolerances drive the re-solve of loop multipliers described in simulate.c). Lets a
 * caller integrate with y_out = NULL and evaluate the outputs later, or only some.
 * y_out from emdyn_simulate and from this function are the same numbers.
 * x_out and xd_out are both required (the outputs depend on xd: integrate with xd_out
 * given to call this later). Returns the number of rows whose output function failed
 * (set to NaN), or -1 when m, opt or an array is NULL or the work space could not be
 * allocated. */
int emdyn_outputs(const emdyn_model *m, const double *p, const emdyn_signal *const *inputs,
                  const bdf_options *opt, double t0, int n_out, const double *t_out, const double *x_out,
                  const double *xd_out, double *y_out);

/* emdyn_outputs of one output group only (emdyn_model.output_groups): y_out holds n_out rows
 * of that group's outputs; group < 0, or a model without groups, is emdyn_outputs. The
 * numbers are those emdyn_outputs writes for the group's columns. */
int emdyn_outputs_group(const emdyn_model *m, const double *p, const emdyn_signal *const *inputs,
                        const bdf_options *opt, double t0, int group, int n_out, const double *t_out,
                        const double *x_out, const double *xd_out, double *y_out);

/*
 * One sample interval of a digital controller (hardware in the loop, embedded use):
 * advance the model from t to t_next with the nu driver inputs held at u (zero-order
 * hold). A restart at t, as at a declared input step: xd and the algebraic variables
 * are made consistent with u, then the integration runs to t_next.
 *   p        np parameters (NULL: m->p_default)
 *   opt      integrator options; its tstops are ignored (the inputs are constant);
 *            order_wait = 1 suits a restart every sample (bdf.h, "Order selection":
 *            what Simulator.closed_loop, emdyn/sim/closed_loop.py, and
 *            programs/hil_main.c use)
 *   x, xd    in: the state at t (xd: the derivative the last call left, or any guess);
 *            out: the state reached, t_next on success
 *   y        ny outputs at t_next (the left limit: u still held), or NULL
 *   stats    the counters of this interval (may be NULL)
 * Returns a bdf_status; msg names time and reason on failure, when x, xd hold the last
 * state reached; a non-finite u is BDF_BAD_INPUT. Allocates its work space per call (as
 * emdyn_simulate does); emdyn_plant_advance below does not.
 */
int emdyn_advance(const emdyn_model *m, const double *p, const bdf_options *opt, double t, double t_next,
                  const double *u, double *x, double *xd, double *y, bdf_stats *stats, char *msg, int msg_len);

/*
 * emdyn_advance without allocation, for real-time loops: emdyn_plant_new allocates for
 * model m everything the advances need, in two blocks besides the plant itself (NULL
 * when out of memory);
 * emdyn_plant_advance is emdyn_advance in that plant -- the same arguments, checks and
 * numbers, and no heap allocation; emdyn_plant_free releases it (NULL is fine). A plant
 * serves one caller at a time: one per thread.
 */
typedef struct emdyn_plant emdyn_plant;
emdyn_plant *emdyn_plant_new(const emdyn_model *m);
int emdyn_plant_advance(emdyn_plant *plant, const double *p, const bdf_options *opt, double t, double t_next,
                        const double *u, double *x, double *xd, double *y, bdf_stats *stats, char *msg, int msg_len);
void emdyn_plant_free(emdyn_plant *plant);

/* Optional instrumentation of one run. The progress function is called after the
 * accepted step that passes each progress_interval; a nonzero return stops the run with
 * BDF_STOPPED (the Python binding returns 1 when its callback raised, Ctrl-C included). */
typedef int (*emdyn_progress_fn)(void *user, double t);

typedef struct {
    int measure_time;          /* 1: fill model_seconds (two clock reads per model call;
                                  for benchmarks); total_seconds is filled in any case */
    double model_seconds;      /* out: wall time inside generated residual/Newton code */
    double total_seconds;      /* out: wall time of the whole integration */
    emdyn_progress_fn progress;/* may be NULL: see emdyn_progress_fn */
    void *progress_user;
    double progress_interval;  /* [s] of simulated time */
    double progress_after;     /* [s] of wall time: no call before the run has taken this long
                                  (a short run then costs no callback at all) */
    int catch_sigint;          /* 1: a SIGINT during the run stops it after the current step
                                  (BDF_STOPPED) instead of being lost in the C; the caller's
                                  handler is restored after (not installed over SIG_IGN) */
    int interrupted;           /* out: 1 if a SIGINT stopped the run */
} emdyn_hooks;

/* emdyn_simulate with instrumentation (hooks may be NULL). */
int emdyn_simulate_ex(const emdyn_model *m, const double *p, const emdyn_signal *const *inputs,
                      const bdf_options *opt, double t0, double *x, double *xd,
                      int n_out, const double *t_out, double *x_out, double *xd_out, double *y_out,
                      int *n_done, bdf_stats *stats, char *msg, int msg_len, emdyn_hooks *hooks);

/* sizeof of bdf_options, bdf_stats, emdyn_signal, emdyn_hooks (4 ints): lets the
 * Python binding check that a loaded library was built from the headers it read. */
void emdyn_abi_sizes(int *sizes);

#ifdef __cplusplus
}
#endif

#endif /* EMDYN_SIMULATE_H */
