/*
 * bdf.c -- variable-order (1..5), variable-step BDF integrator for fully
 * implicit DAEs F(t, x, xd) = 0 in fixed-leading-coefficient form.
 *
 * References (the formulas were re-derived from these texts; no code copied):
 *   [BCP] K. E. Brenan, S. L. Campbell, L. R. Petzold, "Numerical Solution of
 *         Initial-Value Problems in Differential-Algebraic Equations",
 *         SIAM Classics 14, 1996, ch. 5 (the DASSL code).
 *   [IDA] A. C. Hindmarsh, P. N. Brown, K. E. Grant, S. L. Lee, R. Serban,
 *         D. E. Shumaker, C. S. Woodward, "SUNDIALS: Suite of nonlinear and
 *         differential/algebraic equation solvers", ACM TOMS 31 (2005)
 *         363-396; IDA user guide, "Mathematical considerations".
 *
 * Notation (0-based arrays, step n -> n+1 of size h, order k):
 *   psi[i]   = t_{n+1} - t_{n-i}                      (i = 0..k; psi[0] = h)
 *   alpha[i] = h / psi[i]
 *   beta[i]  = prod_{j<i} psi_new[j] / psi_old[j]     (rescales phi to the new h)
 *   sigma[i] = prod_{j=1..i} j alpha[j] = i! h^i / (psi[1] ... psi[i])
 *   gamma[i] = sum_{j<i} 1/psi[j]                     (predictor derivative)
 *   phi[j]   modified divided differences of the solution history,
 *            phi[j] = psi_old[0] ... psi_old[j-1] [x_n, ..., x_{n-j}],
 *            phi[k+1] = the last correction x_n - x0_n
 * Predictor   x0  = sum_{j=0..k} beta_j phi_j,  xd0 = sum_{j=1..k} gamma_j beta_j phi_j
 * Corrector   xd  = xd0 + cj (x - x0),  cj = -alpha_s/h,  alpha_s = -sum_{j=1..k} 1/j
 *             (the corrector polynomial interpolates the predictor on the
 *             uniform grid t_{n+1} - j h, j = 1..k: "fixed leading
 *             coefficient"), solved by modified Newton, J = F_x + cj F_xd,
 *             converged when ss |delta| <= NEWTON_EPS with ss = rate/(1 - rate)
 *             [BCP 5.2.2]. A rate measured at an earlier step is not the rate
 *             now: the true Newton matrix drifts from the stored one (on a UR5
 *             with 100:1 gears, by a contraction of 0.03 in 10 ms). So ss is
 *             reset when cj changes [IDA], is made more pessimistic at every
 *             step it is carried over (rate -> rate^NEWTON_RATE_AGING), and a
 *             measured rate above NEWTON_RATE_REFRESH refreshes the matrix at
 *             the next step. Without this, steps at constant h were accepted
 *             after one iteration on a rate measured with a fresh matrix many
 *             steps earlier, and the unconverged corrections built up an
 *             error growing by ~10 % per step (benchmarks/README.md,
 *             "Work-precision").
 * Error test  ck * ||x - x0|| <= 1, ck = max(alpha_k, |alpha_k + alpha_s - alpha_0|),
 *             alpha_0 = -sum_{j<k} alpha_j   [BCP 5.2, IDA].
 * Order/step selection from the estimates of the local error at orders
 * k-2, k-1, k, k+1 (sigma-scaled norms of phi and of the correction)
 * [BCP 5.2, IDA]; h changes only by a factor 2 up or [0.5, 0.9] down after a
 * success, which keeps the fixed-leading-coefficient form stable.
 * Dense output: the Newton-form interpolating polynomial through
 * x_n, ..., x_{n-k} (and its derivative).
 *
 * Code layout follows scipy.integrate._ivp.bdf: named constants at the top,
 * small static helpers, one driver. The consistent initialisation is in
 * bdf_ic.c, the dense LU in bdf_lu.c, what the three share in bdf_impl.h.
 */
#include "bdf_impl.h"

#include "arena.h"

#include <float.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

/* ------------------------------------------------------------------ */
/* Constants                                                           */
/* ------------------------------------------------------------------ */
/* (MAX_ORDER, NEWTON_EPS and H_INIT_FRACTION are in bdf_impl.h: bdf_ic.c uses them too) */
#define UROUND DBL_EPSILON

/* Newton corrector */
#define NEWTON_MAXITER 4          /* corrector iterations per attempt */
#define NEWTON_RATE_MAX 0.9       /* divergence: rate > this fails */
#define NEWTON_SS_FRESH 20.0      /* ss assumed right after a new matrix */
#define NEWTON_SS_CJ_CHANGED 100.0 /* ss assumed when cj differs from the last step's */
#define NEWTON_RATE_AGING 0.5     /* a rate carried to the next step: rate^this */
#define NEWTON_RATE_REFRESH 0.25  /* a measured rate above this: new matrix next step */
#define NEWTON_ROUNDOFF 100.0     /* |delta| <= this*UROUND*|x0| converged */
#define CONSTRAINT_EXTRA_ITERS 3  /* more corrector iterations allowed to meet
                                     opt->constraint_tol on constraint rows */
/* Refresh the Newton matrix when cj/cj_of_matrix leaves [MIN, MAX]. */
#define CJ_RATIO_MIN 0.6
#define CJ_RATIO_MAX (1.0 / 0.6)

/* Failure limits within one step */
#define MAX_ERR_FAILS 10
#define MAX_CONV_FAILS 10

/* Step size selection */
#define ERR_SAFETY 2.0            /* aim at error 1/ERR_SAFETY */
#define ERR_BIAS 1e-4
#define H_GROW 2.0                /* after success: r >= H_GROW -> h *= H_GROW */
#define H_SHRINK_MIN 0.5          /* after success: r <= 1 -> clip to [MIN, MAX] */
#define H_SHRINK_MAX 0.9
#define H_ERRFAIL_SAFETY 0.9      /* first error failure: r = 0.9 (..)^(-1/(k+1)) */
#define H_ERRFAIL_MIN 0.25
#define H_ERRFAIL_MAX 0.9
#define H_FAIL_FACTOR 0.25        /* later error failures, all Newton failures */
#define H_INIT_XD_FACTOR 0.5      /* h0 = H_INIT_FRACTION * segment length, and
                                     h0 * |xd0|_wrms <= this */
#define H_MIN_ROUNDOFF 4.0        /* automatic h_min = this*UROUND*|t| at the step: the spacing
                                     of doubles where the step is, not at the segment's end
                                     (a run to 1e8 s could not resolve an input step at 2 s) */
#define H_INIT_FLOOR 100.0        /* automatic h0 >= this * h_min */
#define STOP_STRETCH 0.1          /* adaptive: stretch by <= 10 % to land */
#define FIXED_STOP_TOL 1e-8       /* fixed step: land if within this*h */

#define FIXED_RAMP_GROWTH 1.1     /* fixed step: startup growth per step */

/* ------------------------------------------------------------------ */
/* Status table                                                        */
/* ------------------------------------------------------------------ */
#define STATUS_NAME(name, value, message) #name,
#define STATUS_MESSAGE(name, value, message) message,
static const char *const STATUS_NAMES[BDF_N_STATUS] = {BDF_STATUS_LIST(STATUS_NAME)};
static const char *const STATUS_MESSAGES[BDF_N_STATUS] = {BDF_STATUS_LIST(STATUS_MESSAGE)};

const char *bdf_status_name(int status)
{
    if (status < 0 || status >= BDF_N_STATUS) return "BDF_UNKNOWN";
    return STATUS_NAMES[status];
}

const char *bdf_status_message(int status)
{
    if (status < 0 || status >= BDF_N_STATUS) return "unknown status";
    return STATUS_MESSAGES[status];
}

void bdf_default_options(bdf_options *opt)
{
    if (!opt) return;
    memset(opt, 0, sizeof *opt);
    opt->rtol = 1e-6;
    opt->atol = NULL;
    opt->h_init = 0.0;
    opt->h_max = 0.0;
    opt->h_min = 0.0;
    opt->max_order = MAX_ORDER;
    opt->fixed_order = 0;
    opt->fixed_step = 0.0;
    opt->max_steps = 500000;
    opt->tstops = NULL;
    opt->n_tstops = 0;
    opt->skip_init = 0;
    opt->constraint_tol = 0.0;
    opt->order_wait = 0;
}

/* ------------------------------------------------------------------ */
/* Small pure helpers                                                  */
/* ------------------------------------------------------------------ */
static double dmin(double a, double b) { return a < b ? a : b; }
static double dmax(double a, double b) { return a > b ? a : b; }

/* Largest |v[i]| over the components with mask[i]. */
static double max_abs_masked(int n, const double *v, const int *mask)
{
    double m = 0.0;
    int i;
    for (i = 0; i < n; i++)
        if (mask[i] && fabs(v[i]) > m) m = fabs(v[i]);
    return m;
}

/* Weighted RMS norm sqrt(sum (v_i w_i)^2 / count); components left out of a
 * norm carry w_i = 0 (eewt), so count is the number of the others. */
static double wrms(int n, const double *v, const double *w, int count)
{
    double s = 0.0;
    int i;
    if (count <= 0) return 0.0;
    for (i = 0; i < n; i++) s += (v[i] * w[i]) * (v[i] * w[i]);
    return sqrt(s / count);
}

/* sqrt(sum / count), 0 for no components: the wrms norm from a sum of squares. */
static double rms_of(double sum, int count)
{
    return count > 0 ? sqrt(sum / count) : 0.0;
}

/*
 * BDF coefficients for a step of size h at order k, given the psi of the
 * last accepted step (psi_old[0..k-1] must be valid).  The recurrences of
 * [BCP 5.2.1]: psi_i(n+1) = psi_{i-1}(n) + h, alpha_i = h/psi_i,
 * beta_i = beta_{i-1} psi_{i-1}(n+1)/psi_{i-1}(n), sigma_i = i sigma_{i-1} alpha_i,
 * gamma_i = gamma_{i-1} + alpha_{i-1}/h.
 */
static void bdf_set_coeffs(int k, double h, const double *psi_old, bdf_coeffs *c)
{
    double next = h, alpha_s = 0.0, alpha_0 = 0.0;
    int i;
    c->alpha[0] = 1.0;
    c->beta[0] = 1.0;
    c->sigma[0] = 1.0;
    c->gamma[0] = 0.0;
    for (i = 1; i <= k; i++) {
        double prev = psi_old[i - 1];          /* t_n - t_{n-i} ... */
        c->psi[i - 1] = next;                  /* t_{n+1} - t_{n+1-i} */
        c->beta[i] = c->beta[i - 1] * c->psi[i - 1] / prev;
        next = prev + h;
        c->alpha[i] = h / next;
        c->sigma[i] = i * c->sigma[i - 1] * c->alpha[i];
        c->gamma[i] = c->gamma[i - 1] + c->alpha[i - 1] / h;
    }
    c->psi[k] = next;
    for (i = 0; i < k; i++) {
        alpha_s -= 1.0 / (i + 1);
        alpha_0 -= c->alpha[i];
    }
    c->cj = -alpha_s / h;
    c->ck = dmax(fabs(c->alpha[k] + alpha_s - alpha_0), c->alpha[k]);
}

/* Predictor from the (beta-scaled) history; returns the wrms norm of ypred in
 * the weights w (the Newton iteration's round-off floor). One contiguous pass per
 * history column (which the compiler vectorises), not a gather over the columns
 * per component. */
static double bdf_predict(int n, int k, double *const *phi, const bdf_coeffs *c,
                          const double *w, double *restrict ypred, double *restrict yppred)
{
    double s = 0.0;
    int i, j;
    {
        const double *restrict p0 = phi[0], *restrict p1 = phi[1];
        const double b1 = c->beta[1], g1 = c->gamma[1] * c->beta[1];
        for (i = 0; i < n; i++) {
            ypred[i] = p0[i] + b1 * p1[i];
            yppred[i] = g1 * p1[i];
        }
    }
    for (j = 2; j <= k; j++) {
        const double *restrict pj = phi[j];
        const double bj = c->beta[j], gj = c->gamma[j] * c->beta[j];
        for (i = 0; i < n; i++) {
            ypred[i] += bj * pj[i];
            yppred[i] += gj * pj[i];
        }
    }
    for (i = 0; i < n; i++) s += (ypred[i] * w[i]) * (ypred[i] * w[i]);
    return sqrt(s / n);
}

/* Interpolating polynomial through the last kord+1 solution points. The outputs
 * never overlap the history (restrict), and the ypout test is outside the loops: so
 * each column pass vectorises, with the same operations in the same order as element
 * by element. Dense output runs once per output time, a sizeable share of a run with
 * many of them (benchmarks/README.md, "Design measurements: Dense output"). */
static void bdf_interpolate(int n, int kord, double tn, const double *psi,
                            double *const *phi, double t, double *restrict yout,
                            double *restrict ypout)
{
    double delt = t - tn, c = 1.0, d = 0.0, gam = delt / psi[0];
    int i, j;
    {
        const double *restrict p0 = phi[0];
        for (i = 0; i < n; i++) yout[i] = p0[i];
    }
    if (ypout)
        for (i = 0; i < n; i++) ypout[i] = 0.0;
    for (j = 1; j <= kord; j++) {
        const double *restrict pj = phi[j];
        d = d * gam + c / psi[j - 1];
        c = c * gam;
        gam = (delt + psi[j - 1]) / psi[j];
        if (ypout) {
            for (i = 0; i < n; i++) {
                yout[i] += c * pj[i];
                ypout[i] += d * pj[i];
            }
        } else {
            for (i = 0; i < n; i++) yout[i] += c * pj[i];
        }
    }
}

static const char *try_reason(try_result r)
{
    switch (r) {
    case TRY_OK: return "no failure";
    case TRY_ERR_FAIL: return "the local error test failed";
    case TRY_CONV_FAIL: return "the Newton iteration did not converge";
    case TRY_RES_FAIL:
        return "the residual callback failed (nonzero return or non-finite F)";
    case TRY_JAC_FAIL:
        return "the newton callback failed (nonzero return or non-finite J)";
    case TRY_SINGULAR: return "the Newton matrix was singular";
    }
    return "?";
}

static int status_of(try_result r)
{
    switch (r) {
    case TRY_ERR_FAIL: return BDF_ERR_TEST_FAILURE;
    case TRY_CONV_FAIL: return BDF_CONV_FAILURE;
    case TRY_RES_FAIL:
    case TRY_JAC_FAIL: return BDF_CALLBACK_FAILURE;
    case TRY_SINGULAR: return BDF_SINGULAR;
    default: return BDF_SUCCESS;
    }
}

/* ------------------------------------------------------------------ */
/* One step attempt                                                    */
/* ------------------------------------------------------------------ */

/* Fresh Newton matrix at the predicted point. */
static try_result newton_setup(bdf_work *w, double t)
{
    int col;
    w->jac_ok = 0;
    if (call_newton(w, t, w->ypred, w->yppred, w->c.cj, w->J)) return TRY_JAC_FAIL;
    w->st->factorizations++;
    if (w->prob->lsetup)
        col = w->prob->lsetup(w->prob->user, w->J) ? 1 : 0;
    else
        col = bdf_lu_factor(w->n, w->J, w->piv);
    if (col) {
        w->singular_col = col - 1;
        return TRY_SINGULAR;
    }
    w->cj_jac = w->c.cj;
    w->ss = NEWTON_SS_FRESH;
    w->jac_ok = 1;
    return TRY_OK;
}

/* Modified Newton on G(y) = F(t, y, yppred + cj (y - ypred)) with the stored
 * matrix; convergence-rate test as in [IDA]. */
static try_result newton_iterate(bdf_work *w, double t)
{
    const int n = w->n;
    const double cj = w->c.cj;
    const double scale = (cj == w->cj_jac) ? 1.0 : 2.0 / (1.0 + cj / w->cj_jac);
    const double *nw = w->nw;
    double oldnrm = 0.0;
    int m, i;

    const int check_c = w->prob->constraint_rows != NULL && w->opt->constraint_tol > 0.0;
    const int max_iter = NEWTON_MAXITER + (check_c ? CONSTRAINT_EXTRA_ITERS : 0);
    int have_res = 0, converged = 0;

    memcpy(w->y, w->ypred, (size_t)n * sizeof(double));
    memcpy(w->yp, w->yppred, (size_t)n * sizeof(double));
    memset(w->ee, 0, (size_t)n * sizeof(double));

    for (m = 0; m < max_iter; m++) {
        double delnrm;
        if (!have_res && call_residual(w, t, w->y, w->yp, w->res)) return TRY_RES_FAIL;
        have_res = 0;
        w->st->newton_iters++;
        /* J d = F in place (res is not needed after this); the update is -d */
        if (w->prob->lsolve)
            w->prob->lsolve(w->prob->user, w->res);
        else
            bdf_lu_solve(n, w->J, w->piv, w->res);
        delnrm = 0.0;
        for (i = 0; i < n; i++) {
            double dl = -scale * w->res[i];
            w->y[i] += dl;
            w->ee[i] += dl;
            w->yp[i] = w->yppred[i] + cj * w->ee[i];
            delnrm += (dl * nw[i]) * (dl * nw[i]);
        }
        delnrm = sqrt(delnrm / n);
        if (!isfinite(delnrm)) return TRY_CONV_FAIL;
        if (delnrm <= NEWTON_ROUNDOFF * UROUND * w->pnorm) return TRY_OK;
        if (m == 0) {
            oldnrm = delnrm;
        } else if (!converged) {
            double q = delnrm / oldnrm;
            double rate = m == 1 ? q : m == 2 ? sqrt(q) : pow(q, 1.0 / m);
            if (rate > NEWTON_RATE_MAX) return TRY_CONV_FAIL;
            w->ss = rate / (1.0 - rate);
            if (rate > NEWTON_RATE_REFRESH) w->jac_slow = 1;
        }
        if (converged || w->ss * delnrm <= NEWTON_EPS) {
            if (!check_c) return TRY_OK;
            /* converged in the weighted norm: now the constraint rows themselves */
            converged = 1;
            if (call_residual(w, t, w->y, w->yp, w->res)) return TRY_RES_FAIL;
            have_res = 1;
            if (max_abs_masked(n, w->res, w->prob->constraint_rows) <= w->opt->constraint_tol) return TRY_OK;
        } else if (m + 1 >= NEWTON_MAXITER) {
            break;
        }
    }
    return TRY_CONV_FAIL;
}

/* Corrector with the matrix-refresh rule: refresh if no valid matrix, if cj
 * moved outside [CJ_RATIO_MIN, CJ_RATIO_MAX] times the matrix's cj, or if the
 * last measured rate was above NEWTON_RATE_REFRESH; if the iteration fails
 * with an old matrix, refresh once and retry. The rate estimate ss carried
 * from the last step is reset (cj changed) or aged (see the file comment). */
static try_result corrector(bdf_work *w, double t)
{
    int fresh = 0;
    try_result r;
    if (w->jac_ok) {
        double ratio = w->c.cj / w->cj_jac;
        if (ratio < CJ_RATIO_MIN || ratio > CJ_RATIO_MAX || w->jac_slow) w->jac_ok = 0;
    }
    w->jac_slow = 0;
    if (w->c.cj != w->cj_last) {
        w->ss = NEWTON_SS_CJ_CHANGED;
    } else {
        double rate = w->ss / (1.0 + w->ss);
        rate = pow(dmax(rate, UROUND), NEWTON_RATE_AGING);
        w->ss = rate / (1.0 - rate);
    }
    for (;;) {
        if (!w->jac_ok) {
            r = newton_setup(w, t);
            if (r != TRY_OK) return r;
            fresh = 1;
        }
        r = newton_iterate(w, t);
        if (r == TRY_OK) return r;
        if (r == TRY_CONV_FAIL && !fresh) {
            w->jac_ok = 0;
            continue;
        }
        w->jac_ok = 0;
        return r;
    }
}

/* Local error estimates at orders k, k-1, k-2 ([BCP 5.2], [IDA]) and the
 * order knew the error test suggests.  Returns TRY_ERR_FAIL or TRY_OK. */
static try_result error_test(bdf_work *w)
{
    const int n = w->n, k = w->k;
    const bdf_coeffs *c = &w->c;
    const double *ew = w->eewt;
    int i;
    w->knew = k;
    if (k > 1 && !w->fixed_order) {
        /* the norms of ee, ee + beta_k phi_k and ee + beta_k phi_k + beta_{k-1}
         * phi_{k-1} in one pass */
        const double *pk = w->phi[k], *pk1 = w->phi[k - 1];
        const double bk = c->beta[k], bk1 = c->beta[k - 1];
        double s0 = 0.0, s1 = 0.0, s2 = 0.0, err_km2, terr_km2;
        for (i = 0; i < n; i++) {
            double e0 = w->ee[i] * ew[i];
            double e1 = (bk * pk[i] + w->ee[i]) * ew[i];
            double e2 = e1 + bk1 * pk1[i] * ew[i];
            s0 += e0 * e0;
            s1 += e1 * e1;
            s2 += e2 * e2;
        }
        w->enorm_k = rms_of(s0, w->n_err);
        w->err_k = c->sigma[k] * w->enorm_k;
        w->terr_k = (k + 1) * w->err_k;
        w->err_km1 = c->sigma[k - 1] * rms_of(s1, w->n_err);
        w->terr_km1 = k * w->err_km1;
        if (k > 2) {
            err_km2 = c->sigma[k - 2] * rms_of(s2, w->n_err);
            terr_km2 = (k - 1) * err_km2;
            if (dmax(w->terr_km1, terr_km2) <= w->terr_k) w->knew = k - 1;
        } else if (w->terr_km1 <= 0.5 * w->terr_k) {
            w->knew = k - 1;
        }
    } else {
        w->enorm_k = wrms(n, w->ee, ew, w->n_err);
        w->err_k = c->sigma[k] * w->enorm_k;
        w->terr_k = (k + 1) * w->err_k;
        w->err_km1 = w->err_k;
        w->terr_km1 = w->terr_k;
    }
    if (c->ck * w->enorm_k > 1.0) return TRY_ERR_FAIL;
    return TRY_OK;
}

static try_result attempt_step(bdf_work *w, double t_new, double h)
{
    try_result r;
    bdf_set_coeffs(w->k, h, w->psi, &w->c);
    w->h_try = h;
    w->ns_try = (h == w->hused && w->k == w->kused)
                    ? (w->ns + 1 < w->kused + 2 ? w->ns + 1 : w->kused + 2)
                    : 1;
    if (w->prob->index2) {
        /* index-2 rows: Newton updates of size ~h are what the local error allows */
        const int *ix2 = w->prob->index2;
        int i;
        for (i = 0; i < w->n; i++) w->nwt[i] = ix2[i] ? w->ewt[i] * fabs(h) : w->ewt[i];
        w->nw = w->nwt;
    } else {
        w->nw = w->ewt;
    }
    w->pnorm = bdf_predict(w->n, w->k, w->phi, &w->c, w->nw, w->ypred, w->yppred);
    r = corrector(w, t_new);
    if (r != TRY_OK) return r;
    if (w->fixed_step > 0.0) return TRY_OK;
    return error_test(w);
}

/* Accept the attempt: choose the next order and step ([BCP], [IDA]), then
 * update the divided differences and the history. */
static void complete_step(bdf_work *w, double t_new, double h)
{
    const int n = w->n, k = w->k;
    const int kdiff = k - w->kused;
    int i, j, knext = k;
    double hnext = h;
    const int nq = (k == w->nq_order) ? w->nq + 1 : 1;

    w->nq = nq;
    w->nq_order = k;

    if (w->fixed_step > 0.0) {
        knext = k < w->maxord ? k + 1 : k;
        hnext = dmin(FIXED_RAMP_GROWTH * h, w->fixed_step);
    } else {
        if (w->knew == k - 1 || k == w->maxord) w->phase = 1;
        if (w->phase == 0) {
            knext = k + 1;
            hnext = H_GROW * h;
        } else {
            enum { UNSET, LOWER, MAINTAIN, RAISE } action = UNSET;
            double err_knew = w->err_k, err_kp1 = 0.0, r;
            if (w->fixed_order) {
                action = k < w->maxord ? RAISE : MAINTAIN;
                err_kp1 = w->err_k;
            } else if (w->knew == k - 1) {
                /* order_wait: not before k + 1 steps at order k (CVODE's qwait) */
                action = w->opt->order_wait && nq < k + 1 ? MAINTAIN : LOWER;
            } else if (k == w->maxord || k + 1 >= w->ns_try || kdiff == 1) {
                action = MAINTAIN;
            } else {
                double terr_kp1;
                double s = 0.0;
                for (i = 0; i < n; i++) {
                    double d = (w->ee[i] - w->phi[k + 1][i]) * w->eewt[i];
                    s += d * d;
                }
                terr_kp1 = rms_of(s, w->n_err);
                err_kp1 = terr_kp1 / (k + 2);
                if (k == 1) {
                    action = terr_kp1 >= 0.5 * w->terr_k ? MAINTAIN : RAISE;
                } else if (w->terr_km1 <= dmin(w->terr_k, terr_kp1)) {
                    action = LOWER;
                } else {
                    action = terr_kp1 >= w->terr_k ? MAINTAIN : RAISE;
                }
            }
            if (action == RAISE) { knext = k + 1; err_knew = err_kp1; }
            else if (action == LOWER) { knext = k - 1; err_knew = w->err_km1; }
            /* r = base^(-1/(knext+1)); r >= H_GROW <=> base <= H_GROW^-(knext+1), and
             * 1 < r < H_GROW keeps h: pow() only for a shrink */
            {
                const double base = ERR_SAFETY * err_knew + ERR_BIAS;
                double grow_below = 1.0;
                for (i = 0; i <= knext; i++) grow_below /= H_GROW;
                if (base <= grow_below) {
                    hnext = H_GROW * h;
                } else if (base >= 1.0) {
                    r = pow(base, -1.0 / (knext + 1));
                    hnext = h * dmax(H_SHRINK_MIN, dmin(H_SHRINK_MAX, r));
                }
            }
        }
    }

    /* no growth on the step after an error-test failure (CVODE's rule): the
     * estimate that just failed was made at a larger h; without this an order-1
     * run on the pendulum at rtol 1e-4 alternated double / fail for 0.7 s */
    if (!w->grow_ok && hnext > h) hnext = h;
    w->grow_ok = 1;

    /* divided differences: phi_j <- beta_j phi_j, then add the correction
     * (phi_{k+1} = ee, phi_j = beta_j phi_j + phi_{j+1} downwards) */
    memcpy(w->phi[k + 1], w->ee, (size_t)n * sizeof(double));
    for (j = k; j >= 0; j--) {
        double *restrict pj = w->phi[j];
        const double *restrict pnext = w->phi[j + 1];
        const double bj = w->c.beta[j];   /* beta_0 = 1 */
        for (i = 0; i < n; i++) pj[i] = bj * pj[i] + pnext[i];
    }

    memcpy(w->psi, w->c.psi, sizeof w->psi);
    w->ns = w->ns_try;
    w->kused = k;
    w->hused = h;
    w->cj_last = w->c.cj;
    w->tn = t_new;
    { double *s = w->yn; w->yn = w->y; w->y = s; }
    { double *s = w->ypn; w->ypn = w->yp; w->yp = s; }
    set_weights(n, w->opt->rtol, w->opt->atol, w->yn, w->in_err, w->ewt, w->eewt);

    w->st->steps++;
    w->st->t_reached = t_new;
    w->st->h_last = h;
    w->st->order_last = k;

    w->k = knext;
    w->h = hnext;
}

/* Reset the history at the start of a segment: order 1, step h0. */
static void start_history(bdf_work *w, double t, double seglen, double hmin)
{
    const int n = w->n;
    const bdf_options *opt = w->opt;
    double h0;
    int i;
    set_weights(n, opt->rtol, opt->atol, w->yn, w->in_err, w->ewt, w->eewt);
    if (w->fixed_step > 0.0) {
        h0 = opt->h_init > 0.0 ? dmin(opt->h_init, w->fixed_step) : w->fixed_step;
    } else if (opt->h_init > 0.0) {
        h0 = opt->h_init;
    } else {
        double ypnorm = wrms(n, w->ypn, w->eewt, w->n_err);
        h0 = H_INIT_FRACTION * seglen;
        if (ypnorm * h0 > H_INIT_XD_FACTOR) h0 = H_INIT_XD_FACTOR / ypnorm;
        /* a component through zero with tiny atol can make h0 absurdly small */
        h0 = dmax(h0, H_INIT_FLOOR * hmin);
    }
    h0 = dmin(h0, w->hmax);
    if (!(h0 > 0.0)) h0 = seglen > 0.0 ? seglen : 1.0;

    for (i = 0; i < n; i++) {
        w->phi[0][i] = w->yn[i];
        w->phi[1][i] = h0 * w->ypn[i];
    }
    memset(w->psi, 0, sizeof w->psi);
    w->psi[0] = h0;
    w->tn = t;
    w->hused = 0.0;
    w->kused = 0;
    w->ns = 0;
    w->nq = 0;
    w->nq_order = 0;
    w->phase = 0;
    w->k = 1;
    w->h = h0;
    w->jac_ok = 0;
    w->jac_slow = 0;
    w->ss = NEWTON_SS_FRESH;
    w->cj_last = 0.0;
    w->grow_ok = 1;
}

/* ------------------------------------------------------------------ */
/* Driver                                                              */
/* ------------------------------------------------------------------ */

static int check_input(const bdf_problem *prob, const bdf_options *opt,
                       double t0, const double *x, const double *xd, int n_out,
                       const double *t_out, const double *x_out, char *msg,
                       int msg_len)
{
    int i, n;
#define BAD(...) do { format_msg(msg, msg_len, "bad input: " __VA_ARGS__); \
                      return BDF_BAD_INPUT; } while (0)
    if (!prob) BAD("prob is NULL");
    if (!opt) BAD("opt is NULL");
    n = prob->n;
    if (n <= 0) BAD("n = %d must be > 0", n);
    if (!prob->residual) BAD("residual callback is NULL");
    if (!prob->newton) BAD("newton callback is NULL");
    /* rtol >= 1 allows an error as large as the solution itself: a slip (t_end typed for
     * rtol), never a choice */
    if (!(opt->rtol > 0.0 && opt->rtol < 1.0))
        BAD("rtol = %g must be in (0, 1)", opt->rtol);
    if (!opt->atol) BAD("atol is NULL (n = %d entries required)", n);
    for (i = 0; i < n; i++)
        if (!(opt->atol[i] > 0.0) || !isfinite(opt->atol[i]))
            BAD("atol[%d] = %g must be finite and > 0", i, opt->atol[i]);
    if (opt->max_order < 1 || opt->max_order > MAX_ORDER)
        BAD("max_order = %d must be in 1..%d", opt->max_order, MAX_ORDER);
    if (opt->fixed_order < 0 || opt->fixed_order > opt->max_order)
        BAD("fixed_order = %d must be 0 or in 1..max_order = %d",
            opt->fixed_order, opt->max_order);
    if (!(opt->constraint_tol >= 0.0) || !isfinite(opt->constraint_tol))
        BAD("constraint_tol = %g must be finite and >= 0 (0: off)", opt->constraint_tol);
    if (!(opt->h_init >= 0.0) || !isfinite(opt->h_init))
        BAD("h_init = %g must be >= 0", opt->h_init);
    if (!(opt->h_max >= 0.0) || !isfinite(opt->h_max))
        BAD("h_max = %g must be >= 0", opt->h_max);
    if (!(opt->h_min >= 0.0) || !isfinite(opt->h_min))
        BAD("h_min = %g must be >= 0", opt->h_min);
    if (opt->h_max > 0.0 && opt->h_min > opt->h_max)
        BAD("h_min = %g > h_max = %g", opt->h_min, opt->h_max);
    if (!(opt->fixed_step >= 0.0) || !isfinite(opt->fixed_step))
        BAD("fixed_step = %g must be >= 0", opt->fixed_step);
    if (opt->max_steps <= 0) BAD("max_steps = %ld must be > 0", opt->max_steps);
    if (opt->n_tstops < 0) BAD("n_tstops = %d < 0", opt->n_tstops);
    if (opt->n_tstops > 0 && !opt->tstops) BAD("tstops is NULL, n_tstops = %d", opt->n_tstops);
    for (i = 0; i < opt->n_tstops; i++) {
        if (!isfinite(opt->tstops[i])) BAD("tstops[%d] is not finite", i);
        if (i > 0 && !(opt->tstops[i] > opt->tstops[i - 1]))
            BAD("tstops not strictly increasing at index %d (%.17g after %.17g)",
                i, opt->tstops[i], opt->tstops[i - 1]);
    }
    if (!isfinite(t0)) BAD("t0 is not finite");
    if (!x || !xd) BAD("x or xd is NULL");
    if (!all_finite(n, x)) BAD("initial x has non-finite entries");
    if (!all_finite(n, xd)) BAD("initial xd has non-finite entries");
    if (n_out <= 0) BAD("n_out = %d must be >= 1 (t_out[n_out-1] is the end time)", n_out);
    if (!t_out || !x_out) BAD("t_out or x_out is NULL");
    for (i = 0; i < n_out; i++) {
        if (!isfinite(t_out[i])) BAD("t_out[%d] is not finite", i);
        if (i == 0 && t_out[0] < t0)
            BAD("t_out[0] = %.17g < t0 = %.17g (forward integration only)", t_out[0], t0);
        if (i > 0 && t_out[i] < t_out[i - 1])
            BAD("t_out not non-decreasing at index %d (%.17g after %.17g)",
                i, t_out[i], t_out[i - 1]);
    }
#undef BAD
    return BDF_SUCCESS;
}

/* Lay the work space of n components out in dblock and iblock (zeroed), or with both
 * NULL only measure it; *nd, *ni (either may be NULL) get its doubles and ints. */
static void carve_work(bdf_work *w, int n, double *dblock, int *iblock, size_t *nd, size_t *ni)
{
    arena d = arena_at(dblock, sizeof(double)), i = arena_at(iblock, sizeof(int));
    const size_t nv = (size_t)n, nn = (size_t)n * n;
    int j;
    w->dblock = dblock;
    w->iblock = iblock;
    for (j = 0; j < MAX_ORDER + 2; j++) w->phi[j] = arena_doubles(&d, nv);
    w->yn = arena_doubles(&d, nv);
    w->ypn = arena_doubles(&d, nv);
    w->ysave = arena_doubles(&d, nv);
    w->ypsave = arena_doubles(&d, nv);
    w->ewt = arena_doubles(&d, nv);
    w->eewt = arena_doubles(&d, nv);
    w->nwt = arena_doubles(&d, nv);
    w->y = arena_doubles(&d, nv);
    w->yp = arena_doubles(&d, nv);
    w->ypred = arena_doubles(&d, nv);
    w->yppred = arena_doubles(&d, nv);
    w->ee = arena_doubles(&d, nv);
    w->delta = arena_doubles(&d, nv);
    w->res = arena_doubles(&d, nv);
    w->tmp = arena_doubles(&d, nv);
    w->J = arena_doubles(&d, nn);
    w->J2 = arena_doubles(&d, nn);
    w->is_diff = arena_ints(&i, nv);
    w->in_err = arena_ints(&i, nv);
    w->piv = arena_ints(&i, nv);
    if (nd) *nd = d.used / sizeof(double);
    if (ni) *ni = i.used / sizeof(int);
}

void bdf_work_size(int n, size_t *n_doubles, size_t *n_ints)
{
    bdf_work w;
    carve_work(&w, n, NULL, NULL, n_doubles, n_ints);
}

/* A zeroed work space of its own (freed by bdf_work_free); 0 when out of memory. */
int bdf_work_alloc(bdf_work *w, int n)
{
    size_t nd, ni;
    double *d;
    int *i;
    bdf_work_size(n, &nd, &ni);
    d = (double *)calloc(nd, sizeof(double));
    i = (int *)calloc(ni, sizeof(int));
    if (!d || !i) {
        free(d);
        free(i);
        return 0;
    }
    carve_work(w, n, d, i, NULL, NULL);
    return 1;
}

void bdf_work_free(bdf_work *w)
{
    free(w->dblock);
    free(w->iblock);
}

/* The caller's work space (bdf_work_size), zeroed as bdf_work_alloc's is: a call in it
 * computes the same numbers as one in a fresh allocation. */
void bdf_work_reuse(bdf_work *w, int n, double *dwork, int *iwork)
{
    size_t nd, ni;
    carve_work(w, n, dwork, iwork, &nd, &ni);
    memset(dwork, 0, nd * sizeof(double));
    memset(iwork, 0, ni * sizeof(int));
}

/* The problem and options into a fresh work space, with the component flags:
 * differential (algebraic == 0) and in the error test (error_mask, else differential). */
void bdf_work_attach(bdf_work *w, const bdf_problem *prob, const bdf_options *opt, bdf_stats *st)
{
    int i;
    w->n = prob->n;
    w->prob = prob;
    w->opt = opt;
    w->st = st;
    w->n_err = 0;
    for (i = 0; i < prob->n; i++) {
        w->is_diff[i] = prob->algebraic ? (prob->algebraic[i] == 0) : 1;
        w->in_err[i] = prob->error_mask ? (prob->error_mask[i] != 0) : w->is_diff[i];
        w->n_err += w->in_err[i];
    }
}

/* Write all outputs with t_out[*k_out] <= tn (interpolated inside the last
 * step; the step-point values at tn itself). */
static void write_outputs(bdf_work *w, int n_out, const double *t_out,
                          double *x_out, double *xd_out, int *k_out)
{
    const int n = w->n;
    while (*k_out < n_out && t_out[*k_out] <= w->tn) {
        double *xo = x_out + (size_t)(*k_out) * n;
        double *xdo = xd_out ? xd_out + (size_t)(*k_out) * n : NULL;
        if (t_out[*k_out] == w->tn || w->kused == 0) {
            memcpy(xo, w->yn, (size_t)n * sizeof(double));
            if (xdo) memcpy(xdo, w->ypn, (size_t)n * sizeof(double));
        } else {
            bdf_interpolate(n, w->kused, w->tn, w->psi, w->phi, t_out[*k_out], xo, xdo);
        }
        (*k_out)++;
    }
}

/* Integrate one segment [a, b] from the consistent state in yn, ypn. */
static int integrate_segment(bdf_work *w, double a, double b, int n_out,
                             const double *t_out, double *x_out, double *xd_out,
                             int *k_out, char *msg, int msg_len)
{
    const bdf_options *opt = w->opt;
    const int fixed = w->fixed_step > 0.0;
    int nef = 0, ncf = 0;

    /* the first step's floor keeps the segment's scale (start_history); the floor of every
     * step is the rounding at that step (below) */
    start_history(w, a, b - a,
                  dmax(opt->h_min, H_MIN_ROUNDOFF * UROUND * dmax(fabs(a), fabs(b))));
    while (w->tn < b) {
        double h = dmin(w->h, w->hmax), t_new, hmin;
        int landing = 0;
        try_result r;

        if (w->st->steps >= opt->max_steps) {
            format_msg(msg, msg_len,
                       "at t = %.10g s: too much work: max_steps = %ld steps "
                       "taken before reaching t = %.10g s (|h| = %.3g s, order %d)",
                       w->tn, opt->max_steps, b, w->hused, w->kused);
            return BDF_TOO_MUCH_WORK;
        }
        hmin = dmax(opt->h_min, H_MIN_ROUNDOFF * UROUND * dmax(fabs(w->tn), fabs(w->tn + h)));
        if (b - w->tn <= w->hmax &&
            (fixed ? (w->tn + h * (1.0 + FIXED_STOP_TOL) >= b)
                   : (w->tn + h * (1.0 + STOP_STRETCH) >= b))) {
            h = b - w->tn;
            landing = 1;
        }
        if (!landing && h < hmin) {
            format_msg(msg, msg_len,
                       "at t = %.10g s: step size |h| = %.3g s below h_min = "
                       "%.3g s; last order %d", w->tn, h, hmin, w->k);
            return BDF_STEP_TOO_SMALL;
        }
        t_new = landing ? b : w->tn + h;

        r = attempt_step(w, t_new, h);
        if (r == TRY_OK) {
            complete_step(w, t_new, h);
            write_outputs(w, n_out, t_out, x_out, xd_out, k_out);
            nef = ncf = 0;
            if (w->prob->monitor &&
                w->prob->monitor(w->prob->user, w->tn, w->yn, w->ypn, msg, msg_len))
                return BDF_STOPPED;
            continue;
        }

        /* failure handling */
        if (fixed) {
            format_msg(msg, msg_len,
                       "at t = %.10g s: fixed-step mode (h = %.3g s, order %d): "
                       "%s", w->tn, h, w->k, try_reason(r));
            return status_of(r);
        }
        w->phase = 1;
        if (r == TRY_ERR_FAIL) {
            double rr;
            nef++;
            w->st->error_test_failures++;
            w->grow_ok = 0;
            if (nef >= MAX_ERR_FAILS) {
                format_msg(msg, msg_len,
                           "at t = %.10g s: error test failed %d times in one "
                           "step, last |h| = %.3g s, order %d (weighted error "
                           "%.3g)", w->tn, nef, h, w->k, w->c.ck * w->enorm_k);
                return BDF_ERR_TEST_FAILURE;
            }
            if (nef == 1) {
                double err_knew = w->knew == w->k ? w->err_k : w->err_km1;
                w->k = w->knew;
                rr = H_ERRFAIL_SAFETY *
                     pow(ERR_SAFETY * err_knew + ERR_BIAS, -1.0 / (w->k + 1));
                rr = dmax(H_ERRFAIL_MIN, dmin(H_ERRFAIL_MAX, rr));
            } else if (nef == 2) {
                w->k = w->knew;
                rr = H_FAIL_FACTOR;
            } else {
                if (!w->fixed_order) w->k = 1;
                rr = H_FAIL_FACTOR;
            }
            w->h = h * rr;
        } else {
            ncf++;
            w->st->newton_failures++;
            if (ncf >= MAX_CONV_FAILS) {
                format_msg(msg, msg_len,
                           "at t = %.10g s: %d consecutive Newton failures in "
                           "one step, last because %s%s; last |h| = %.3g s, "
                           "order %d", w->tn, ncf, try_reason(r),
                           r == TRY_SINGULAR ? " (zero pivot)" : "", h, w->k);
                return status_of(r);
            }
            w->h = h * H_FAIL_FACTOR;
        }
        if (w->h < hmin) {
            format_msg(msg, msg_len,
                       "at t = %.10g s: step size |h| = %.3g s fell below h_min "
                       "= %.3g s after %s; last order %d", w->tn, w->h, hmin,
                       try_reason(r), w->k);
            return BDF_STEP_TOO_SMALL;
        }
    }
    return BDF_SUCCESS;
}

/* bdf_solve after its checks, in the work space w (allocated or the caller's). */
static int solve(bdf_work *w, const bdf_problem *prob, const bdf_options *opt, double t0,
                 double *x, double *xd, int n_out, const double *t_out,
                 double *x_out, double *xd_out, int *n_done, bdf_stats *stats,
                 char *msg, int msg_len)
{
    const int n = prob->n;
    double t_end, a;
    int status, k_out = 0, js = 0, seg = 0;

    bdf_work_attach(w, prob, opt, stats);
    w->fixed_order = opt->fixed_order;
    w->maxord = opt->fixed_order ? opt->fixed_order : opt->max_order;
    w->fixed_step = opt->fixed_step;
    w->hmax = opt->h_max > 0.0 ? opt->h_max : HUGE_VAL;

    t_end = t_out[n_out - 1];
    memcpy(w->yn, x, (size_t)n * sizeof(double));
    memcpy(w->ypn, xd, (size_t)n * sizeof(double));
    w->tn = t0;
    while (js < opt->n_tstops && opt->tstops[js] <= t0) js++;

    a = t0;
    for (;;) {
        double b = (js < opt->n_tstops && opt->tstops[js] < t_end) ? opt->tstops[js] : t_end;
        if (prob->segment) prob->segment(prob->user, a, b);
        if (seg > 0 || !opt->skip_init) {
            memcpy(w->ysave, w->yn, (size_t)n * sizeof(double));
            memcpy(w->ypsave, w->ypn, (size_t)n * sizeof(double));
            status = bdf_consistent_init(w, a, b - a, w->yn, w->ypn, msg, msg_len);
            if (status != BDF_SUCCESS) {   /* hand back the state before it */
                memcpy(w->yn, w->ysave, (size_t)n * sizeof(double));
                memcpy(w->ypn, w->ypsave, (size_t)n * sizeof(double));
                break;
            }
        }
        if (seg == 0) {
            w->tn = a;
            w->kused = 0;
            write_outputs(w, n_out, t_out, x_out, xd_out, &k_out);
        }
        if (b > a) {
            status = integrate_segment(w, a, b, n_out, t_out, x_out, xd_out,
                                       &k_out, msg, msg_len);
            if (status != BDF_SUCCESS) break;
        }
        if (b >= t_end) {
            status = BDF_SUCCESS;
            break;
        }
        a = b;
        js++;
        seg++;
        stats->restarts++;
    }

    memcpy(x, w->yn, (size_t)n * sizeof(double));
    memcpy(xd, w->ypn, (size_t)n * sizeof(double));
    stats->t_reached = w->tn;
    if (n_done) *n_done = k_out;
    if (status == BDF_SUCCESS)
        format_msg(msg, msg_len,
                   "success: reached t = %.10g s in %ld steps (%ld restarts)",
                   w->tn, stats->steps, stats->restarts);
    return status;
}

/* What bdf_solve and bdf_solve_in do before they integrate: the outputs reset, the
 * arguments checked. */
static int start(const bdf_problem *prob, const bdf_options *opt, double t0,
                 const double *x, const double *xd, int n_out, const double *t_out,
                 const double *x_out, int *n_done, bdf_stats *stats, char *msg, int msg_len)
{
    if (n_done) *n_done = 0;
    if (msg && msg_len > 0) msg[0] = '\0';
    memset(stats, 0, sizeof *stats);
    stats->t_reached = t0;
    return check_input(prob, opt, t0, x, xd, n_out, t_out, x_out, msg, msg_len);
}

int bdf_solve(const bdf_problem *prob, const bdf_options *opt, double t0,
              double *x, double *xd, int n_out, const double *t_out,
              double *x_out, double *xd_out, int *n_done, bdf_stats *stats,
              char *msg, int msg_len)
{
    size_t nd = 1, ni = 1;   /* (a bad prob: bdf_solve_in reports it) */
    double *dwork;
    int *iwork, status;
    if (prob && prob->n > 0) bdf_work_size(prob->n, &nd, &ni);
    dwork = (double *)malloc(nd * sizeof(double));
    iwork = (int *)malloc(ni * sizeof(int));
    if (!dwork || !iwork) {
        free(dwork);
        free(iwork);
        if (n_done) *n_done = 0;
        if (stats) {
            memset(stats, 0, sizeof *stats);
            stats->t_reached = t0;
        }
        format_msg(msg, msg_len, "at t = %.10g s: out of memory (n = %d)", t0, prob ? prob->n : 0);
        return BDF_NO_MEMORY;
    }
    status = bdf_solve_in(prob, opt, t0, x, xd, n_out, t_out, x_out, xd_out, n_done, stats, msg, msg_len,
                          dwork, iwork);
    free(dwork);
    free(iwork);
    return status;
}

int bdf_solve_in(const bdf_problem *prob, const bdf_options *opt, double t0,
                 double *x, double *xd, int n_out, const double *t_out,
                 double *x_out, double *xd_out, int *n_done, bdf_stats *stats,
                 char *msg, int msg_len, double *dwork, int *iwork)
{
    bdf_work w;
    bdf_stats local_stats;
    int status;

    if (!stats) stats = &local_stats;
    status = start(prob, opt, t0, x, xd, n_out, t_out, x_out, n_done, stats, msg, msg_len);
    if (status != BDF_SUCCESS) return status;
    if (!dwork || !iwork) {
        format_msg(msg, msg_len, "bad input: dwork or iwork is NULL");
        return BDF_BAD_INPUT;
    }
    memset(&w, 0, sizeof w);
    bdf_work_reuse(&w, prob->n, dwork, iwork);
    return solve(&w, prob, opt, t0, x, xd, n_out, t_out, x_out, xd_out, n_done, stats, msg, msg_len);
}
