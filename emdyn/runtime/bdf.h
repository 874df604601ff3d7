/*
 * bdf.h -- variable-order, variable-step BDF integrator for fully implicit
 * DAEs  F(t, x, xd) = 0  (index 0 or 1), fixed-leading-coefficient form.
 *
 * Method references (formulas re-derived and implemented from scratch):
 *   K. E. Brenan, S. L. Campbell, L. R. Petzold, "Numerical Solution of
 *     Initial-Value Problems in Differential-Algebraic Equations", SIAM 1996,
 *     chapter 5 (DASSL).
 *   A. C. Hindmarsh et al., "SUNDIALS: Suite of Nonlinear and
 *     Differential/Algebraic Equation Solvers", ACM TOMS 31(3), 2005, and the
 *     IDA user guide, section "Mathematical considerations".
 *
 * C99, libc + libm only, no global state, reentrant.
 *
 * ---------------------------------------------------------------------------
 * Segments and discontinuities (contract with the caller)
 * ---------------------------------------------------------------------------
 * The integration interval [t0, t_end], t_end = t_out[n_out-1], is cut at the
 * declared discontinuity times opt->tstops that lie strictly inside (t0, t_end)
 * into segments [a_0=t0, a_1], [a_1, a_2], ..., [a_m, t_end].  For each
 * segment, in order:
 *   1. segment(user, a, b) is called (if not NULL), BEFORE any residual or
 *      newton call for that segment;
 *   2. consistent initialisation at t = a (skipped for the first segment when
 *      opt->skip_init = 1): x of differential components is kept, xd of
 *      differential components and x of algebraic components are solved for;
 *   3. steps are taken from a, landing exactly on b (the last step of a
 *      segment is shortened, or stretched by at most 10 % but never beyond
 *      h_max, so that t_n == b bit for bit; no step ever crosses b).
 * Every residual / newton call made between segment(a, b) and the next
 * segment call has  a <= t <= b.  Within a segment the solution must be
 * smooth: the callbacks should evaluate inputs u(t) on the segment's own
 * smooth branch, i.e. the right limit u(a+) at t == a and the left limit
 * u(b-) at t == b.
 * Restart at b: order 1, fresh automatic (or h_init) step, fresh Newton
 * matrix; counted in stats->restarts.
 * Outputs at a time t_out[j] equal to an interior tstop b report the state
 * at the END of the segment that finishes at b (left limit: the values before
 * the re-initialisation).  Outputs at t0 report the consistent initial values.
 *
 * ---------------------------------------------------------------------------
 * Tolerances, error test
 * ---------------------------------------------------------------------------
 * Weights w_i = 1/(rtol |x_i| + atol_i) (atol_i > 0 required), taken from the
 * accepted state at the start of each step.  The local error test and the
 * order selection use the weighted RMS norm over the components with
 * error_mask[i] != 0 only (IDA "suppressalg" semantics); the Newton
 * convergence test uses all n components.
 * The Newton iteration stops when its estimated remaining error is below
 * 0.33 in that weighted norm (IDA's choice), so the global error is of the
 * order of the tolerances, not far below them.
 *
 * Order selection: after each accepted step the order may go to k-1, k or
 * k+1 by the error estimates at those orders ([BCP 5.2], IDA); a raise needs
 * k+1 steps of constant size at order k.  With opt->order_wait = 1 a lowering
 * after an accepted step also waits until k+1 steps were taken at order k (as
 * CVODE's qwait); an error-test failure still lowers it at once.  For many
 * short segments (a sampled controller's restart at every sample): the IDA
 * rule lets the order fall to 1-2 as each segment's transient ends, and
 * constant steps to raise it again never come before the segment does.
 *
 * ---------------------------------------------------------------------------
 * Newton matrix
 * ---------------------------------------------------------------------------
 * Modified Newton: the matrix from `newton` is LU-factored and reused across
 * steps; it is re-evaluated (at the predicted x, xd) only when there is none
 * yet for the segment, when the current cj differs from the matrix's cj by a
 * ratio outside [0.6, 1/0.6], or after a failed corrector iteration (then the
 * step is retried once with the fresh matrix before h is reduced).
 * ---------------------------------------------------------------------------
 * Fixed order / fixed step (for convergence studies)
 * ---------------------------------------------------------------------------
 * fixed_order = k (1..5, <= max_order): the startup ramp raises the order by
 * one per step up to k; the order is then kept (never raised or lowered, not
 * even after repeated error-test failures); the step size stays adaptive
 * unless fixed_step is set.
 * fixed_step = H > 0: no error test at all.  Each segment starts at order 1
 * with step h_init (H if h_init == 0, never more than H); after every step the
 * order is raised by one up to fixed_order (or max_order) and the step grows
 * by the factor 1.1, capped at H; from then on every step is H except the
 * step landing on a segment end, which is shortened.  (The growth is gentle
 * on purpose: the fixed-leading-coefficient form becomes unstable when h is
 * doubled step after step at orders >= 3.)  To measure the convergence order
 * k cleanly choose h_init ~ H (H/T)^((k-1)/2): the order-1 first step then
 * contributes O(H^(k+1)), less than the O(H^k) under study.  The Newton
 * iteration still stops at the tolerance implied by rtol/atol, so use tight
 * tolerances (e.g. 1e-13) for such studies.
 * A Newton failure in fixed-step mode is fatal (BDF_CONV_FAILURE etc.).
 */
#ifndef EMDYN_BDF_H
#define EMDYN_BDF_H

#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

#define BDF_MAX_ORDER 5

/* Return codes of bdf_solve: X(name, value, message) each, listed once.  The enum below,
 * bdf_status_name and bdf_status_message are made from this list, and so are the Python
 * binding's status names (emdyn/runtime/headers.py reads it).  Values are stable. */
#define BDF_STATUS_LIST(X) \
    X(BDF_SUCCESS, 0, "success") \
    X(BDF_TOO_MUCH_WORK, 1, "too much work: max_steps reached") \
    X(BDF_STEP_TOO_SMALL, 2, "step size fell below h_min") \
    X(BDF_ERR_TEST_FAILURE, 3, "local error test failed repeatedly") \
    X(BDF_CONV_FAILURE, 4, "Newton iteration failed to converge repeatedly") \
    X(BDF_SINGULAR, 5, "Newton matrix singular") \
    X(BDF_CALLBACK_FAILURE, 6, "residual or newton callback failed (nonzero return or non-finite values)") \
    X(BDF_INIT_FAILURE, 7, "consistent initialisation failed") \
    X(BDF_BAD_INPUT, 8, "bad input") \
    X(BDF_NO_MEMORY, 9, "out of memory") \
    X(BDF_STOPPED, 10, "stopped by the monitor callback")

#define BDF_STATUS_ENUM_MEMBER(name, value, message) name = value,
typedef enum { BDF_STATUS_LIST(BDF_STATUS_ENUM_MEMBER) BDF_N_STATUS } bdf_status;

/* Residual F(t, x, xd) -> F (n entries).  Return 0 on success; nonzero means
 * a recoverable failure (e.g. NaN, domain error): the step is retried with a
 * smaller h.  Non-finite entries in F are treated like a nonzero return. */
typedef int (*bdf_residual_fn)(void *user, double t, const double *x,
                               const double *xd, double *F);

/* Newton matrix J = dF/dx + cj dF/dxd, dense column-major n*n
 * (J[i + j*n] = dF_i/dx_j + cj dF_i/dxd_j).  Return 0 on success; nonzero is
 * treated as a recoverable failure.  Called with cj = 0 and cj = 1 during
 * consistent initialisation, with cj = alpha_s/h (the BDF leading
 * coefficient) during stepping. */
typedef int (*bdf_newton_fn)(void *user, double t, const double *x,
                             const double *xd, double cj, double *J);

/* Called before integrating each segment [t_begin, t_end] (see above).
 * May be NULL. */
typedef void (*bdf_segment_fn)(void *user, double t_begin, double t_end);

/* Called after every accepted step with the accepted state.  Return 0 to go
 * on; nonzero stops the run with BDF_STOPPED, and the text the callback wrote
 * into msg (msg_len bytes) becomes the failure message.  May be NULL. */
typedef int (*bdf_monitor_fn)(void *user, double t, const double *x,
                              const double *xd, char *msg, int msg_len);

typedef struct {
    int n;
    bdf_residual_fn residual;
    bdf_newton_fn newton;
    bdf_segment_fn segment;
    void *user;
    const int *algebraic;   /* n flags or NULL (= all differential) */
    const int *error_mask;  /* n flags, 1 = in error test;
                               NULL = all components with algebraic == 0 */
    /* Optional residual and Newton matrix used only by the consistent
     * initialisation (NULL: residual and newton).  An index-2 DAE's constraint
     * rows carry no initialisation unknown; handing in the rows differentiated
     * once more makes the initialisation Jacobian non-singular. */
    bdf_residual_fn init_residual;
    bdf_newton_fn init_newton;
    bdf_monitor_fn monitor;
    /* Optional n flags: index-2 algebraic components (the multipliers of
     * position and velocity constraints).  Their Newton updates are O(1/h)
     * larger than the others', so the convergence test weighs them by |h|
     * (Hairer & Wanner, Solving ODEs II, sec. VII.3).  NULL: none. */
    const int *index2;
    /* Optional n flags: residual rows that are hard constraints (Phi = 0,
     * J v = 0).  With opt->constraint_tol > 0 the corrector also iterates until
     * |F_i| <= constraint_tol on them, so constraints hold to that tolerance
     * rather than to the Newton tolerance (~rtol).  NULL: none. */
    const int *constraint_rows;
    /* Optional structured linear solver for the Newton matrix, replacing the dense
     * LU (both NULL: dense LU with partial pivoting).  lsetup factors the n x n
     * column-major J, which it may overwrite (nonzero return: singular); lsolve
     * overwrites b with J^-1 b.  The consistent initialisation always uses the
     * dense LU on its own matrix. */
    int (*lsetup)(void *user, double *J);
    void (*lsolve)(void *user, double *b);
} bdf_problem;

typedef struct {
    double rtol;            /* > 0 */
    const double *atol;     /* n entries, each > 0 */
    double h_init;          /* 0 = automatic (per segment) */
    double h_max;           /* 0 = unlimited */
    double h_min;           /* 0 = automatic (roundoff bound 4 eps |t| at the step) */
    int max_order;          /* 1..5 */
    int fixed_order;        /* 0 = variable order; else 1..max_order */
    double fixed_step;      /* 0 = adaptive; > 0: see "Fixed order" above */
    long max_steps;         /* total budget of accepted steps, > 0 */
    const double *tstops; int n_tstops;  /* strictly increasing; those outside
                                            (t0, t_end) are ignored */
    int skip_init;          /* 1: x, xd given at t0 are consistent (the
                               re-initialisations at tstops still happen) */
    double constraint_tol;  /* see bdf_problem.constraint_rows; 0 = off */
    int order_wait;         /* 0 = DASSL/IDA order selection; 1 = see "Order
                               selection" above */
} bdf_options;

typedef struct {
    long steps;               /* accepted steps */
    long residual_evals;      /* residual callback calls */
    long newton_evals;        /* newton callback calls (2 per init iteration) */
    long factorizations;      /* LU factorisations (stepping and init) */
    long newton_iters;        /* Newton iterations (corrector and init) */
    long error_test_failures; /* rejected steps: local error test */
    long newton_failures;     /* rejected steps: Newton/callback/singular */
    long restarts;            /* restarts at tstops */
    double t_reached, h_last;
    int order_last;
} bdf_stats;

/* rtol 1e-6, atol NULL (caller must set), h_init/h_max/h_min 0, max_order 5,
 * fixed_order 0, fixed_step 0, max_steps 500000, no tstops, skip_init 0,
 * constraint_tol 0, order_wait 0. */
void bdf_default_options(bdf_options *opt);

/* Identifier of a status code, e.g. "BDF_TOO_MUCH_WORK"; "BDF_UNKNOWN" if out
 * of range. */
const char *bdf_status_name(int status);

/* Short human description of a status code. */
const char *bdf_status_message(int status);

/*
 * Integrate from t0 to t_out[n_out-1] (forward only).
 *   x, xd     in: initial state (differential x must be right; algebraic x and
 *             all xd are initial guesses unless skip_init); out: the state at
 *             stats->t_reached (the last accepted time; t_end on success).
 *   t_out     n_out >= 1 non-decreasing times, t_out[0] >= t0.
 *   x_out     n_out*n, row-major by time (x_out[k*n + i]); xd_out likewise or
 *             NULL.  Between steps the BDF interpolating polynomial is used
 *             (x and its derivative); at a step point the corrected values.
 *   n_done    number of outputs written (valid also on failure).
 *   stats     may be NULL.  msg (may be NULL) receives a human message that on
 *             failure names the time and the reason ("at t = ... s: ...").
 * Returns a bdf_status.
 */
int bdf_solve(const bdf_problem *prob, const bdf_options *opt,
              double t0, double *x, double *xd,
              int n_out, const double *t_out,
              double *x_out, double *xd_out,
              int *n_done, bdf_stats *stats, char *msg, int msg_len);

/*
 * Allocation-free use, for a caller that calls the integrator in a real-time loop:
 * bdf_work_size gives the work space of n components (*n_doubles doubles and *n_ints
 * ints, either pointer may be NULL); bdf_solve_in is bdf_solve in the caller's dwork and
 * iwork, which it zeroes first (so it computes bdf_solve's numbers) and never allocates.
 * bdf_consistent_points_in likewise (NULL dwork or iwork: it allocates its own).
 */
void bdf_work_size(int n, size_t *n_doubles, size_t *n_ints);
int bdf_solve_in(const bdf_problem *prob, const bdf_options *opt,
                 double t0, double *x, double *xd,
                 int n_out, const double *t_out,
                 double *x_out, double *xd_out,
                 int *n_done, bdf_stats *stats, char *msg, int msg_len,
                 double *dwork, int *iwork);

/*
 * Make n_pts given points consistent: for each time t[k], solve the problem's
 * initialisation equations (init_residual if set, else residual) for xd of the
 * differential components and x of the algebraic ones, holding the differential
 * x fixed -- the consistent initialisation bdf_solve does at a restart, started
 * from the point's own values.  x, xd are n_pts*n row-major, overwritten; a
 * point whose solve fails is left as it was.  For index-2 variables (loop
 * multipliers), whose BDF values carry O(1) errors for some steps after a
 * step-size change, this gives the values the state determines.
 * Returns the number of points that failed, or -1 when out of memory.
 */
int bdf_consistent_points(const bdf_problem *prob, const bdf_options *opt,
                          int n_pts, const double *t, double *x, double *xd);
int bdf_consistent_points_in(const bdf_problem *prob, const bdf_options *opt,
                             int n_pts, const double *t, double *x, double *xd,
                             double *dwork, int *iwork);

/* The integrator's dense LU with partial pivoting (column-major n x n a,
 * overwritten by its factors; piv n ints), for callers' small systems.
 * bdf_lu_factor returns 0, or j+1 if column j has no non-zero pivot. */
int bdf_lu_factor(int n, double *a, int *piv);
void bdf_lu_solve(int n, const double *lu, const int *piv, double *b);

#ifdef __cplusplus
}
#endif

#endif /* EMDYN_BDF_H */
