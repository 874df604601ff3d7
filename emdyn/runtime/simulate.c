/*
 * simulate.c -- a generated model driven by the BDF integrator (see simulate.h): one
 * run (emdyn_simulate_ex, emdyn_simulate), the outputs afterwards (emdyn_outputs) with
 * interpolated states put back on the loop constraints, and the run's instrumentation
 * (SIGINT, the progress report). The model's evaluation is in model_eval.c, the rest
 * as listed in sim_impl.h.
 */
/* sigaction is POSIX, not C99. Embedded builds without POSIX define EMDYN_NO_POSIX:
 * hooks->catch_sigint then uses C99's signal() (tests/test_generated.py builds the
 * runtime so, -std=c99 -pedantic). */
#ifndef EMDYN_NO_POSIX
#define _POSIX_C_SOURCE 199309L
#endif
#include "sim_impl.h"

#include <float.h>
#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* Models with at least this many states use the structured Newton solve; below it the
 * dense LU is cheaper (benchmarks/README.md, "Design measurements: Structured Newton
 * solve"). */
#define STRUCTURED_MIN_NX 24

/* Put an interpolated output state back on the loop constraints: Newton on the
 * dependent positions, then the dependent velocities (J_c v is linear in v).
 * Dense output interpolates the BDF polynomial, which satisfies the constraints only
 * to the local error; the step points themselves satisfy them to constraint_tol. */
#define PROJECT_MAX_ITER 8
#define PROJECT_TOL 1e-14

static int project_state(sim_ctx *c, double *x)
{
    const emdyn_model *m = c->m;
    const int nd = m->n_dep;
    double *phi = c->proj, *A = c->proj + nd, *jcv = A + nd * nd, *B = jcv + nd;
    int it, k;
    for (it = 0; it <= PROJECT_MAX_ITER; ++it) {
        double worst = 0.0;
        c->arg[0] = x;
        c->arg[1] = c->p;
        c->res[0] = phi;
        c->res[1] = A;
        c->res[2] = jcv;
        c->res[3] = B;
        if (m->project.eval(c->arg, c->res, c->iw, c->w, 0)) return 1;
        for (k = 0; k < nd; ++k)
            if (fabs(phi[k]) > worst) worst = fabs(phi[k]);
        if (worst <= PROJECT_TOL || it == PROJECT_MAX_ITER) break;
        if (bdf_lu_factor(nd, A, c->piv)) return 1;
        for (k = 0; k < nd; ++k) c->rhs[k] = -phi[k];
        bdf_lu_solve(nd, A, c->piv, c->rhs);
        for (k = 0; k < nd; ++k) x[m->dep_q[k]] += c->rhs[k];
    }
    if (bdf_lu_factor(nd, B, c->piv)) return 1;
    for (k = 0; k < nd; ++k) c->rhs[k] = -jcv[k];
    bdf_lu_solve(nd, B, c->piv, c->rhs);
    for (k = 0; k < nd; ++k) x[m->dep_v[k]] += c->rhs[k];
    return 0;
}

/* SIGINT while a run with hooks->catch_sigint is on: only a flag (async-signal-safe),
 * read after every accepted step. Process-wide, so only the caller's main thread asks
 * for it (the Python binding). */
static volatile sig_atomic_t sigint_seen = 0;

static void on_sigint(int signum)
{
    (void)signum;
    sigint_seen = 1;
}

/* on_sigint installed for one run and the caller's handler put back after it; a handler
 * of SIG_IGN is kept (a process that ignores SIGINT goes on ignoring it). */
typedef struct {
#ifdef EMDYN_NO_POSIX
    void (*old)(int);
#else
    struct sigaction old;
#endif
    int installed;
    sig_atomic_t outer_seen; /* the flag of an outer run (one started a progress callback) */
} sigint_catch;

static void sigint_install(sigint_catch *g)
{
#ifdef EMDYN_NO_POSIX
    g->old = signal(SIGINT, on_sigint);
    if (g->old == SIG_IGN) signal(SIGINT, SIG_IGN);
    g->installed = g->old != SIG_IGN && g->old != SIG_ERR;
#else
    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_sigint;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGINT, &sa, &g->old);
    if (g->old.sa_handler == SIG_IGN) sigaction(SIGINT, &g->old, NULL);
    else g->installed = 1;
#endif
    g->outer_seen = sigint_seen;
    sigint_seen = 0;
}

static void sigint_restore(sigint_catch *g)
{
    if (!g->installed) return;
#ifdef EMDYN_NO_POSIX
    signal(SIGINT, g->old);
#else
    sigaction(SIGINT, &g->old, NULL);
#endif
    sigint_seen = g->outer_seen || sigint_seen; /* the outer run sees it too */
}

/* The integrator's view of the model: the bdf_problem of fill_problem below, with the
 * callbacks of model_eval.c, schur.c and this one on the context c. */
/* After every accepted step: SIGINT, the progress report (either may stop the run) and
 * the loop-singularity monitor. */
static int cb_step(void *user, double t, const double *x, const double *xd, char *msg, int msg_len)
{
    sim_ctx *c = (sim_ctx *)user;
    if (c->hooks && c->hooks->catch_sigint && sigint_seen) {
        c->hooks->interrupted = 1;
        if (msg && msg_len > 0) snprintf(msg, (size_t)msg_len, "at t = %.10g s: interrupted (SIGINT)", t);
        return 1;
    }
    if (c->hooks && c->hooks->progress && t >= c->next_report) {
        /* the next report time after t (a loop of += could run t / interval times, or
         * forever once the interval is below the spacing of doubles near t) */
        c->next_report += c->hooks->progress_interval * (floor((t - c->next_report) / c->hooks->progress_interval) + 1.0);
        if (!(c->next_report > t)) c->next_report = t + fmax(c->hooks->progress_interval, fabs(t) * DBL_EPSILON);
        /* the clock is read only here, at the report times */
        if (sim_now_seconds() - c->wall_start >= c->hooks->progress_after &&
            c->hooks->progress(c->hooks->progress_user, t)) {
            if (msg && msg_len > 0) snprintf(msg, (size_t)msg_len, "at t = %.10g s: stopped by the progress callback", t);
            return 1;
        }
    }
    return c->m->n_monitor > 0 ? sim_loop_monitor(user, t, x, xd, msg, msg_len) : 0;
}

static void fill_problem(sim_ctx *c, bdf_problem *prob)
{
    const emdyn_model *m = c->m;
    int k;
    memset(prob, 0, sizeof *prob);
    prob->n = m->nx;
    prob->init_residual = sim_cb_init_residual;
    prob->init_newton = sim_cb_init_newton;
    prob->monitor = m->n_monitor > 0 || (c->hooks && (c->hooks->progress || c->hooks->catch_sigint)) ? cb_step
                                                                                                      : NULL;
    /* index-2 weighting only where there are index-2 variables (loop multipliers) */
    for (k = 0; m->index2 && k < m->nx && !prob->index2; ++k)
        if (m->index2[k]) prob->index2 = m->index2;
    if (m->n_qblocks > 0 && m->nx >= STRUCTURED_MIN_NX) {
        prob->lsetup = sim_ls_setup;
        prob->lsolve = sim_ls_solve;
    }
    prob->constraint_rows = m->constraint_rows;
    prob->residual = sim_cb_residual;
    prob->newton = sim_cb_newton;
    prob->segment = sim_cb_segment;
    prob->user = c;
    prob->algebraic = m->algebraic;
    prob->error_mask = m->error_mask;
}

/* Outputs at n_out points (t_out, x_out, xd_out) into y_out; NaN rows where the output
 * function fails. At an interior breakpoint (t_out in tstops, t_out > t0) the inputs
 * take their left limit, as the states there do (the integrator lands on the
 * breakpoint from the left before it restarts).
 *
 * Loop multipliers: BDF's values of index-2 variables carry O(1) errors for some steps
 * after a step-size change, far above their error elsewhere. For models with index-2
 * variables the outputs are therefore evaluated at a copy of each point whose
 * algebraic variables and xd are solved again from its q, v by the initialisation
 * equations (bdf_consistent_points, tolerances opt): the multipliers the state
 * determines. The states themselves stay as the integrator left them: the solve costs
 * more than the run's integration, so it is paid only when outputs are read
 * (benchmarks/README.md, "Design measurements: Loop multipliers in the outputs").
 * scratch: NULL, or the work space of a caller that allocates once (emdyn_plant): 2 n_out
 * nx doubles for the copies, and bdf_work_size(nx) for the solve.
 * Returns the number of failed rows, or -1 when out of memory. */
static int outputs_pass(sim_ctx *c, const bdf_options *opt, double t0, int n_tstops, const double *tstops,
                        int n_out, const double *t_out, const double *x_out, const double *xd_out,
                        double *y_out, const outputs_scratch *scratch, int group)
{
    const emdyn_model *m = c->m;
    const size_t nx = (size_t)m->nx, nxo = (size_t)n_out * nx;
    /* a row of y_out: all ny outputs, or one group's */
    const int grouped = group >= 0 && group < m->n_output_groups;
    const int width = grouped ? m->output_group_start[group + 1] - m->output_group_start[group] : m->ny;
    bdf_problem prob;
    double *xs = NULL, *bdf_d = NULL;
    int *bdf_i = NULL;
    int k, b, failed = 0;
    fill_problem(c, &prob);
    sim_clear_fixed_inputs(c);
    if (prob.index2 && opt && n_out > 0) {
        if (scratch) {
            xs = scratch->xs;
            bdf_d = scratch->bdf_d;
            bdf_i = scratch->bdf_i;
        } else {
            size_t nd, ni;
            bdf_work_size(m->nx, &nd, &ni);
            xs = (double *)malloc(2 * nxo * sizeof(double));
            bdf_d = (double *)malloc(nd * sizeof(double));
            bdf_i = (int *)malloc(ni * sizeof(int));
            if (!xs || !bdf_d || !bdf_i) {
                free(xs);
                free(bdf_d);
                free(bdf_i);
                return -1;
            }
        }
        memcpy(xs, x_out, nxo * sizeof(double));
        memcpy(xs + nxo, xd_out, nxo * sizeof(double));
    }
    for (k = 0, b = 0; k < n_out; ++k) {
        const double t = t_out[k];
        double *xk = xs ? xs + (size_t)k * nx : NULL, *xdk = xs ? xs + nxo + (size_t)k * nx : NULL;
        /* both sorted: one walk (a closed loop has a breakpoint per sample, and one scan
         * of them per output row would be quadratic); t's segment is the one the state was
         * integrated on: at a breakpoint after t0 the one ending there (the left limit) */
        while (b < n_tstops && tstops[b] < t) ++b;
        c->seg_begin = b > 0 && tstops[b - 1] > t0 ? tstops[b - 1] : t0;
        c->seg_end = b < n_tstops && tstops[b] > t0 ? tstops[b] : HUGE_VAL;
        if (xs) { /* the multipliers the point's q, v determine, on its own segment's inputs */
            bdf_consistent_points_in(&prob, opt, 1, &t_out[k], xk, xdk, bdf_d, bdf_i);
        }
        if (sim_output_group_at(c, t, sim_input_side(c, t), xs ? xk : x_out + (size_t)k * nx,
                                xs ? xdk : xd_out + (size_t)k * nx, grouped ? group : -1,
                                y_out + (size_t)k * (size_t)width)) {
            int i;
            for (i = 0; i < width; ++i) y_out[(size_t)k * (size_t)width + (size_t)i] = NAN;
            failed++;
        }
    }
    if (!scratch) {
        free(xs);
        free(bdf_d);
        free(bdf_i);
    }
    return failed;
}

int emdyn_outputs_group(const emdyn_model *m, const double *p, const emdyn_signal *const *inputs,
                        const bdf_options *opt, double t0, int group, int n_out, const double *t_out,
                        const double *x_out, const double *xd_out, double *y_out)
{
    sim_ctx c;
    int status;
    if (!m || !opt || (n_out > 0 && (!t_out || !x_out || !xd_out || !y_out))) return -1;
    status = sim_ctx_init(&c, m, p, inputs);
    if (status == 0)
        status = outputs_pass(&c, opt, t0, opt->n_tstops, opt->tstops, n_out, t_out, x_out, xd_out, y_out, NULL,
                              group);
    else status = -1;
    sim_ctx_free(&c);
    return status;
}

int emdyn_outputs(const emdyn_model *m, const double *p, const emdyn_signal *const *inputs,
                  const bdf_options *opt, double t0, int n_out, const double *t_out, const double *x_out,
                  const double *xd_out, double *y_out)
{
    return emdyn_outputs_group(m, p, inputs, opt, t0, -1, n_out, t_out, x_out, xd_out, y_out);
}

int sim_run_in(sim_ctx *c, const bdf_options *opt, double t0, double *x, double *xd, int n_out,
               const double *t_out, double *x_out, double *xd_out, double *y_out, int *n_done, bdf_stats *stats,
               char *msg, int msg_len, emdyn_hooks *hooks, double *bdf_d, int *bdf_i,
               const outputs_scratch *scratch)
{
    const emdyn_model *m = c->m;
    bdf_problem prob;
    int status, k;
    double t_start = 0.0;
    sigint_catch sigint = {0};
    c->hooks = hooks;
    c->seg_begin = t0;
    if (hooks) {
        hooks->interrupted = 0;
        if (hooks->catch_sigint) sigint_install(&sigint);
        hooks->model_seconds = 0.0;
        t_start = sim_now_seconds();
        c->wall_start = t_start;
        c->next_report = t0;
        if (hooks->progress && !(hooks->progress_interval > 0.0)) c->hooks->progress = NULL;
    }
    fill_problem(c, &prob);
    status = bdf_d && bdf_i
        ? bdf_solve_in(&prob, opt, t0, x, xd, n_out, t_out, x_out, xd_out, n_done, stats, msg, msg_len, bdf_d, bdf_i)
        : bdf_solve(&prob, opt, t0, x, xd, n_out, t_out, x_out, xd_out, n_done, stats, msg, msg_len);
    if (status == BDF_STOPPED && c->t_stop < HUGE_VAL) {
        /* the loop went singular between the last two steps: the motion past t_stop is
         * not unique, so neither are the output rows the last step wrote past it */
        while (*n_done > 0 && t_out[*n_done - 1] > c->t_stop) --*n_done;
        if (stats) stats->t_reached = c->t_stop;
    }
    if (status != BDF_SUCCESS && c->bad_input >= 0 && msg && msg_len > 0) {
        size_t used = strlen(msg);
        if ((size_t)msg_len > used + 1)
            snprintf(msg + used, (size_t)msg_len - used, "; the input %s was %s at t = %.10g s",
                     m->input_names[c->bad_input], isnan(c->bad_input_value) ? "nan"
                     : c->bad_input_value > 0 ? "inf" : "-inf", c->bad_input_t);
    }
    sim_clear_fixed_inputs(c);
    sigint_restore(&sigint);
    if (hooks) hooks->total_seconds = sim_now_seconds() - t_start;
    /* the output pass is not integration: keep it out of model_seconds, whose share of
     * total_seconds is the figure of merit */
    c->hooks = NULL;
    if (m->n_dep > 0)
        for (k = 0; k < *n_done; ++k) project_state(c, x_out + (size_t)k * (size_t)m->nx);
    if (y_out && xd_out &&
        outputs_pass(c, opt, t0, opt->n_tstops, opt->tstops, *n_done, t_out, x_out, xd_out, y_out, scratch, -1) < 0 &&
        status == BDF_SUCCESS) {
        if (msg && msg_len > 0) snprintf(msg, (size_t)msg_len, "out of memory evaluating the outputs");
        status = BDF_NO_MEMORY;
    }
    return status;
}

int emdyn_simulate_ex(const emdyn_model *m, const double *p, const emdyn_signal *const *inputs,
                      const bdf_options *opt, double t0, double *x, double *xd,
                      int n_out, const double *t_out, double *x_out, double *xd_out, double *y_out,
                      int *n_done, bdf_stats *stats, char *msg, int msg_len, emdyn_hooks *hooks)
{
    sim_ctx c;
    double *xd_buf = xd_out;
    int status, ignored;
    if (!n_done) n_done = &ignored; /* (bdf.h allows NULL) */
    *n_done = 0;
    if (stats) memset(stats, 0, sizeof *stats); /* also when the work space cannot be allocated */
    if (!m || !opt) {
        if (msg && msg_len > 0) snprintf(msg, (size_t)msg_len, "bad input: m or opt is NULL");
        return BDF_BAD_INPUT;
    }
    status = sim_ctx_init(&c, m, p, inputs);
    /* the outputs need the derivatives: a buffer of its own when the caller wants none */
    if (!status && !xd_buf && y_out && n_out > 0) {
        xd_buf = (double *)calloc((size_t)n_out * (size_t)m->nx, sizeof(double));
        if (!xd_buf) status = BDF_NO_MEMORY;
    }
    if (status) {
        sim_ctx_free(&c);
        if (msg && msg_len > 0) snprintf(msg, (size_t)msg_len, "out of memory allocating model work space");
        return status;
    }
    status = sim_run_in(&c, opt, t0, x, xd, n_out, t_out, x_out, xd_buf, y_out, n_done, stats, msg, msg_len, hooks,
                        NULL, NULL, NULL);
    if (xd_buf != xd_out) free(xd_buf);
    sim_ctx_free(&c);
    return status;
}

int emdyn_simulate(const emdyn_model *m, const double *p, const emdyn_signal *const *inputs,
                   const bdf_options *opt, double t0, double *x, double *xd,
                   int n_out, const double *t_out, double *x_out, double *xd_out, double *y_out,
                   int *n_done, bdf_stats *stats, char *msg, int msg_len)
{
    return emdyn_simulate_ex(m, p, inputs, opt, t0, x, xd, n_out, t_out, x_out, xd_out, y_out,
                             n_done, stats, msg, msg_len, NULL);
}

void emdyn_abi_sizes(int *sizes)
{
    sizes[0] = (int)sizeof(bdf_options);
    sizes[1] = (int)sizeof(bdf_stats);
    sizes[2] = (int)sizeof(emdyn_signal);
    sizes[3] = (int)sizeof(emdyn_hooks);
}
