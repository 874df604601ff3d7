/*
 * bdf_ic.c -- consistent initialisation (IDA's IDA_YA_YDP_INIT; bdf.c lists the
 * references). At t0 (unless skip_init) and at every restart, bdf_solve holds the
 * differential x and solves F(t, x, xd) = 0 for xd of the differential components and
 * x of the algebraic ones: damped Newton on the mixed Jacobian (dF/dxd columns for the
 * differential components, dF/dx for the algebraic ones), with the problem's
 * initialisation callbacks if it has them. bdf_consistent_points (bdf.h) does the same
 * for given points.
 */
#include "bdf_impl.h"

#include <float.h>
#include <math.h>
#include <string.h>

/* Consistent initialisation (damped Newton) */
#define INIT_MAXITER 20
#define INIT_TOL (0.01 * NEWTON_EPS)   /* on the scaled Newton step */
#define INIT_LINESEARCH_MAX 12
#define INIT_ARMIJO 1e-4
/* A step this many units in the last place of the unknowns is converged: at rtol 1e-12 and
 * atol 1e-14 the four-bar's multipliers (~10 N, weight ~1e11) cannot be solved closer than
 * their round-off, and the line search failed on a step of 0.017 */
#define INIT_ROUNDOFF 100.0

/* Scaled norm of an init Newton step: x units for algebraic components,
 * xd * tscale for differential ones. */
static double init_norm(const bdf_work *w, const double *d, double tscale)
{
    double s = 0.0;
    int i;
    for (i = 0; i < w->n; i++) {
        double v = d[i] * w->ewt[i] * (w->is_diff[i] ? tscale : 1.0);
        s += v * v;
    }
    return sqrt(s / w->n);
}

/* init_norm of the unknowns themselves: xd of the differential components, x of the
 * algebraic ones (the round-off floor of a step). */
static double init_unknowns_norm(const bdf_work *w, const double *x, const double *xd, double tscale)
{
    double s = 0.0;
    int i;
    for (i = 0; i < w->n; i++) {
        double v = (w->is_diff[i] ? xd[i] * tscale : x[i]) * w->ewt[i];
        s += v * v;
    }
    return sqrt(s / w->n);
}

/* Apply z + lam*d to (x, xd) into (xo, xdo). */
static void init_apply(const bdf_work *w, const double *x, const double *xd,
                       const double *d, double lam, double *xo, double *xdo)
{
    int i;
    for (i = 0; i < w->n; i++) {
        xo[i] = x[i];
        xdo[i] = xd[i];
        if (w->is_diff[i]) xdo[i] += lam * d[i];
        else xo[i] += lam * d[i];
    }
}

static int consistent_init_impl(bdf_work *w, double t, double seglen, double *x,
                                double *xd, char *msg, int msg_len);

/* See bdf_impl.h: consistent_init_impl with the initialisation callbacks on. */
int bdf_consistent_init(bdf_work *w, double t, double seglen, double *x,
                        double *xd, char *msg, int msg_len)
{
    int status;
    w->in_init = 1;
    status = consistent_init_impl(w, t, seglen, x, xd, msg, msg_len);
    w->in_init = 0;
    /* the factorisation held init's mixed Jacobian, not a Newton matrix */
    w->jac_ok = 0;
    return status;
}

static int consistent_init_impl(bdf_work *w, double t, double seglen, double *x,
                                double *xd, char *msg, int msg_len)
{
    const int n = w->n;
    double *F = w->res, *d = w->delta, *dt = w->ee, *xt = w->y, *xdt = w->yp;
    double tscale = seglen > 0.0 ? H_INIT_FRACTION * seglen : H_INIT_FRACTION;
    double dn = 0.0, dnt = HUGE_VAL;
    int it, i, j;

    for (i = 0; i < n; i++)
        if (!w->is_diff[i]) xd[i] = 0.0;
    set_weights(n, w->opt->rtol, w->opt->atol, x, w->in_err, w->ewt, w->eewt);

    if (call_residual(w, t, x, xd, F)) {
        format_msg(msg, msg_len,
                   "at t = %.10g s: consistent initialisation failed: the "
                   "residual callback failed at the initial guess", t);
        return BDF_INIT_FAILURE;
    }
    for (it = 0; it < INIT_MAXITER; it++) {
        double lam = 1.0;
        int ls, bad;
        /* mixed Jacobian: dF/dxd columns (differential), dF/dx (algebraic) */
        bad = call_newton(w, t, x, xd, 0.0, w->J);
        if (!bad) bad = call_newton(w, t, x, xd, 1.0, w->J2);
        if (bad) {
            format_msg(msg, msg_len,
                       "at t = %.10g s: consistent initialisation failed: the "
                       "newton callback failed (iteration %d)", t, it);
            return BDF_INIT_FAILURE;
        }
        for (j = 0; j < n; j++) {
            if (!w->is_diff[j]) continue;
            for (i = 0; i < n; i++) {
                size_t ij = (size_t)j * n + i;
                w->J[ij] = w->J2[ij] - w->J[ij];
            }
        }
        w->st->factorizations++;
        j = bdf_lu_factor(n, w->J, w->piv);
        if (j) {
            format_msg(msg, msg_len,
                       "at t = %.10g s: consistent initialisation failed: the "
                       "initialisation Jacobian (dF/dxd for differential, dF/dx "
                       "for algebraic components) is singular at column %d "
                       "(%s); index > 1 or wrong algebraic flags?",
                       t, j - 1, w->is_diff[j - 1] ? "differential" : "algebraic");
            w->jac_ok = 0;
            return BDF_INIT_FAILURE;
        }
        w->st->newton_iters++;
        for (i = 0; i < n; i++) d[i] = -F[i];
        bdf_lu_solve(n, w->J, w->piv, d);
        dn = init_norm(w, d, tscale);
        if (!isfinite(dn)) {
            format_msg(msg, msg_len,
                       "at t = %.10g s: consistent initialisation failed: the scaled "
                       "Newton step is not finite in iteration %d (atol too small "
                       "for the state's size, or a non-finite residual)", t, it);
            return BDF_INIT_FAILURE;
        }
        if (dn <= INIT_TOL || dn <= INIT_ROUNDOFF * DBL_EPSILON * init_unknowns_norm(w, x, xd, tscale)) {
            init_apply(w, x, xd, d, 1.0, x, xd);
            return BDF_SUCCESS;
        }
        /* damped step: backtrack on the scaled Newton-step norm */
        for (ls = 0; ls < INIT_LINESEARCH_MAX; ls++, lam *= 0.5) {
            init_apply(w, x, xd, d, lam, xt, xdt);
            if (call_residual(w, t, xt, xdt, w->tmp)) continue;
            for (i = 0; i < n; i++) dt[i] = -w->tmp[i];
            bdf_lu_solve(n, w->J, w->piv, dt);
            dnt = init_norm(w, dt, tscale);
            if (dnt <= (1.0 - INIT_ARMIJO * lam) * dn) break;
        }
        if (ls < INIT_LINESEARCH_MAX && lam == 1.0 && dnt <= INIT_TOL) {
            /* the full step was taken and the next (simplified-Newton) step, already
             * solved with this factorisation, is below tolerance: apply it and stop,
             * without a new Jacobian (the initialisation equations are linear in the
             * unknowns for emdyn's models: one iteration and this check suffice) */
            init_apply(w, xt, xdt, dt, 1.0, x, xd);
            return BDF_SUCCESS;
        }
        if (ls == INIT_LINESEARCH_MAX) {
            format_msg(msg, msg_len,
                       "at t = %.10g s: consistent initialisation failed: "
                       "line search failed in iteration %d (scaled Newton step "
                       "%.3g)", t, it, dn);
            return BDF_INIT_FAILURE;
        }
        memcpy(x, xt, (size_t)n * sizeof *x);
        memcpy(xd, xdt, (size_t)n * sizeof *xd);
        memcpy(F, w->tmp, (size_t)n * sizeof *F);
    }
    format_msg(msg, msg_len,
               "at t = %.10g s: consistent initialisation failed: damped Newton "
               "did not converge in %d iterations (last scaled step %.3g)",
               t, INIT_MAXITER, dn);
    return BDF_INIT_FAILURE;
}

int bdf_consistent_points(const bdf_problem *prob, const bdf_options *opt,
                          int n_pts, const double *t, double *x, double *xd)
{
    return bdf_consistent_points_in(prob, opt, n_pts, t, x, xd, NULL, NULL);
}

int bdf_consistent_points_in(const bdf_problem *prob, const bdf_options *opt,
                             int n_pts, const double *t, double *x, double *xd,
                             double *dwork, int *iwork)
{
    bdf_work w;
    bdf_stats stats;
    char msg[8];
    int n, k, failed = 0;
    if (!prob || !opt || !opt->atol || n_pts <= 0) return 0;
    n = prob->n;
    memset(&w, 0, sizeof w);
    memset(&stats, 0, sizeof stats);
    if (dwork && iwork) bdf_work_reuse(&w, n, dwork, iwork);
    else if (!bdf_work_alloc(&w, n)) return -1;
    bdf_work_attach(&w, prob, opt, &stats);
    for (k = 0; k < n_pts; k++) {
        double *xk = x + (size_t)k * n, *xdk = xd + (size_t)k * n;
        memcpy(w.ysave, xk, (size_t)n * sizeof(double));
        memcpy(w.ypsave, xdk, (size_t)n * sizeof(double));
        if (bdf_consistent_init(&w, t[k], 0.0, w.ysave, w.ypsave, msg, (int)sizeof msg) == BDF_SUCCESS) {
            memcpy(xk, w.ysave, (size_t)n * sizeof(double));
            memcpy(xdk, w.ypsave, (size_t)n * sizeof(double));
        } else {
            failed++;
        }
    }
    if (!(dwork && iwork)) bdf_work_free(&w);
    return failed;
}
