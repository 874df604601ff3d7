/*
 * bdf_harness.c -- test problems driving bdf_solve (emdyn/runtime/bdf*.c).
 *
 * Built by tests/test_bdf.py as a shared library together with bdf*.c and
 * called through ctypes (harness_solve).  Compiled with -DHARNESS_MAIN it is
 * a stand-alone program running every problem once (for valgrind).
 */
#include "bdf.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

enum {
    P_SCALAR = 0,     /* xd - lam x = 0                       par: lam */
    P_OSC = 1,        /* x0' = x1, x1' = -w^2 x0              par: w */
    P_ROBER = 2,      /* Robertson, index-1 DAE with y0+y1+y2 = 1 */
    P_PR = 3,         /* Prothero-Robinson xd = lam (x - cos t) - sin t   par: lam */
    P_INIT_LIN = 4,   /* xd0 = -x0 + x1, 0 = x1 - 2 x0 - 1 */
    P_INIT_NL = 5,    /* xd0 = -x0 x1,   0 = exp(x1) - x0 - 2 */
    P_SWITCH = 6,     /* xd0 = z, 0 = z - u(t), u switches branch at par[0]:
                         u = par1 + par2 t before, par3 + par4 t after */
    P_FAIL = 7,       /* xd + x = 0, a callback fails for t > par0:
                         par1 = 0: residual returns 1, par1 = 1: residual
                         returns NaN with 0, par1 = 2: newton returns 1 */
    P_SINGULAR = 8,   /* xd + x = 0, newton returns the zero matrix */
    P_LINSYS = 9,     /* xd = A x, par[0] = n (<= 32), par[1..n*n] = A col-major;
                         par[0] = -n: the same equations in reverse row order */
    P_COUNT = 10
};

#define MAX_SEG 64

typedef struct {
    int problem;
    double par[8];
    int nlin;
    int reversed;  /* P_LINSYS rows in reverse order (row interchanges needed) */
    const double *A;
    long n_res, n_jac;
    int n_seg;
    double seg[MAX_SEG][4];   /* t_begin, t_end, min t, max t of residual calls */
} harness_user;

static const int ALG_ROBER[3] = {0, 0, 1};
static const int ALG_DAE2[2] = {0, 1};

int harness_dim(int problem)
{
    switch (problem) {
    case P_OSC: case P_INIT_LIN: case P_INIT_NL: case P_SWITCH: return 2;
    case P_ROBER: return 3;
    case P_SCALAR: case P_PR: case P_FAIL: case P_SINGULAR: return 1;
    default: return 0;
    }
}

static const int *harness_algebraic(int problem)
{
    switch (problem) {
    case P_ROBER: return ALG_ROBER;
    case P_INIT_LIN: case P_INIT_NL: case P_SWITCH: return ALG_DAE2;
    default: return NULL;
    }
}

static void note_t(harness_user *u, double t)
{
    if (u->n_seg > 0 && u->n_seg <= MAX_SEG) {
        double *s = u->seg[u->n_seg - 1];
        if (t < s[2]) s[2] = t;
        if (t > s[3]) s[3] = t;
    }
}

static double u_switch(const harness_user *u, double t)
{
    /* branch chosen by the current segment, not by t: a solver that stepped
       across the switch time would integrate the wrong input */
    const double *s = u->seg[u->n_seg > 0 ? u->n_seg - 1 : 0];
    if (u->n_seg == 0 || s[0] < u->par[0]) return u->par[1] + u->par[2] * t;
    return u->par[3] + u->par[4] * t;
}

static int residual(void *user, double t, const double *x, const double *xd,
                    double *F)
{
    harness_user *u = (harness_user *)user;
    const double *p = u->par;
    u->n_res++;
    note_t(u, t);
    switch (u->problem) {
    case P_SCALAR:
        F[0] = xd[0] - p[0] * x[0];
        return 0;
    case P_OSC:
        F[0] = xd[0] - x[1];
        F[1] = xd[1] + p[0] * p[0] * x[0];
        return 0;
    case P_ROBER:
        F[0] = xd[0] + 0.04 * x[0] - 1e4 * x[1] * x[2];
        F[1] = xd[1] - 0.04 * x[0] + 1e4 * x[1] * x[2] + 3e7 * x[1] * x[1];
        F[2] = x[0] + x[1] + x[2] - 1.0;
        return 0;
    case P_PR:
        F[0] = xd[0] - p[0] * (x[0] - cos(t)) + sin(t);
        return 0;
    case P_INIT_LIN:
        F[0] = xd[0] + x[0] - x[1];
        F[1] = x[1] - 2.0 * x[0] - 1.0;
        return 0;
    case P_INIT_NL:
        F[0] = xd[0] + x[0] * x[1];
        F[1] = exp(x[1]) - x[0] - 2.0;
        return 0;
    case P_SWITCH:
        F[0] = xd[0] - x[1];
        F[1] = x[1] - u_switch(u, t);
        return 0;
    case P_FAIL:
        if (t > p[0] && p[1] != 2.0) {
            if (p[1] == 0.0) return 1;
            F[0] = NAN;
            return 0;
        }
        F[0] = xd[0] + x[0];
        return 0;
    case P_SINGULAR:
        F[0] = xd[0] + x[0];
        return 0;
    case P_LINSYS: {
        int i, j, n = u->nlin;
        for (i = 0; i < n; i++) {
            double s = xd[i];
            for (j = 0; j < n; j++) s -= u->A[i + j * n] * x[j];
            F[u->reversed ? n - 1 - i : i] = s;
        }
        return 0;
    }
    default:
        return 1;
    }
}

static int newton(void *user, double t, const double *x, const double *xd,
                  double cj, double *J)
{
    harness_user *u = (harness_user *)user;
    const double *p = u->par;
    (void)xd;
    u->n_jac++;
    switch (u->problem) {
    case P_SCALAR:
    case P_PR:
        J[0] = -p[0] + cj;
        return 0;
    case P_OSC:
        J[0] = cj;            J[2] = -1.0;
        J[1] = p[0] * p[0];   J[3] = cj;
        return 0;
    case P_ROBER:
        J[0] = 0.04 + cj;  J[3] = -1e4 * x[2];                      J[6] = -1e4 * x[1];
        J[1] = -0.04;      J[4] = 1e4 * x[2] + 6e7 * x[1] + cj;     J[7] = 1e4 * x[1];
        J[2] = 1.0;        J[5] = 1.0;                              J[8] = 1.0;
        return 0;
    case P_INIT_LIN:
        J[0] = 1.0 + cj;  J[2] = -1.0;
        J[1] = -2.0;      J[3] = 1.0;
        return 0;
    case P_INIT_NL:
        J[0] = x[1] + cj; J[2] = x[0];
        J[1] = -1.0;      J[3] = exp(x[1]);
        return 0;
    case P_SWITCH:
        J[0] = cj;   J[2] = -1.0;
        J[1] = 0.0;  J[3] = 1.0;
        return 0;
    case P_FAIL:
        if (t > p[0] && p[1] == 2.0) return 1;
        J[0] = 1.0 + cj;
        return 0;
    case P_SINGULAR:
        J[0] = 0.0;
        return 0;
    case P_LINSYS: {
        int i, j, n = u->nlin;
        for (j = 0; j < n; j++)
            for (i = 0; i < n; i++)
                J[(u->reversed ? n - 1 - i : i) + j * n] = -u->A[i + j * n] + (i == j ? cj : 0.0);
        return 0;
    }
    default:
        return 1;
    }
}

static void segment(void *user, double t_begin, double t_end)
{
    harness_user *u = (harness_user *)user;
    if (u->n_seg < MAX_SEG) {
        double *s = u->seg[u->n_seg];
        s[0] = t_begin;
        s[1] = t_end;
        s[2] = HUGE_VAL;
        s[3] = -HUGE_VAL;
    }
    u->n_seg++;
}

/*
 * par[7] != 0: error_mask = all ones (algebraic components in the error test); not for
 * P_LINSYS, whose par holds the matrix (its par[7] is an entry, and its n exceeds the mask).
 * seg_log: 4*MAX_SEG doubles (t_begin, t_end, min t, max t of the residual
 * calls of that segment), n_seg: number of segment calls,
 * counts[0..1]: residual and newton calls seen by the callbacks.
 */
int harness_solve(int problem, const double *par, const bdf_options *opt,
                  double t0, double *x, double *xd, int n_out,
                  const double *t_out, double *x_out, double *xd_out,
                  int *n_done, bdf_stats *stats, char *msg, int msg_len,
                  double *seg_log, int *n_seg, long *counts)
{
    static const int ALL_ONES[3] = {1, 1, 1};
    harness_user u;
    bdf_problem prob;
    memset(&prob, 0, sizeof prob);
    int i, status;
    memset(&u, 0, sizeof u);
    u.problem = problem;
    for (i = 0; i < 8; i++) u.par[i] = par ? par[i] : 0.0;
    prob.n = harness_dim(problem);
    if (problem == P_LINSYS) {
        u.nlin = par ? (int)fabs(par[0]) : 0;
        u.reversed = par ? par[0] < 0 : 0;
        u.A = par ? par + 1 : NULL;
        prob.n = u.nlin;
    }
    prob.residual = residual;
    prob.newton = newton;
    prob.segment = segment;
    prob.user = &u;
    prob.algebraic = harness_algebraic(problem);
    prob.error_mask = problem != P_LINSYS && u.par[7] != 0.0 ? ALL_ONES : NULL;
    status = bdf_solve(&prob, opt, t0, x, xd, n_out, t_out, x_out, xd_out,
                       n_done, stats, msg, msg_len);
    if (seg_log)
        for (i = 0; i < u.n_seg && i < MAX_SEG; i++)
            memcpy(seg_log + 4 * i, u.seg[i], 4 * sizeof(double));
    if (n_seg) *n_seg = u.n_seg;
    if (counts) {
        counts[0] = u.n_res;
        counts[1] = u.n_jac;
    }
    return status;
}

int harness_max_seg(void) { return MAX_SEG; }

#ifdef HARNESS_MAIN
/* Run every problem once; exit code 0 iff every run returned its expected
 * status.  For valgrind / sanitizers. */
int main(void)
{
    static const double PAR[P_COUNT][8] = {
        {-1.0}, {1.0}, {0.0}, {-1e6}, {0.0}, {0.0},
        {0.5, 1.0, 0.0, -2.0, 1.0}, {1.0, 1.0}, {0.0}};
    static const double X0[P_COUNT][3] = {
        {1.0}, {1.0, 0.0}, {1.0, 0.0, 0.0}, {2.0}, {1.0, 0.0}, {1.0, 5.0},
        {0.0, 0.0}, {1.0}, {1.0}};
    static const int EXPECT[P_COUNT] = {
        BDF_SUCCESS, BDF_SUCCESS, BDF_SUCCESS, BDF_SUCCESS, BDF_SUCCESS,
        BDF_SUCCESS, BDF_SUCCESS, -1 /* callback or step too small */,
        BDF_SINGULAR};
    const double tstops[1] = {0.5};
    double t_out[5] = {0.0, 0.3, 0.5, 1.3, 2.0};
    double x_out[5 * 3], xd_out[5 * 3], atol[3] = {1e-8, 1e-10, 1e-8};
    char msg[512];
    int p, bad = 0;
    for (p = 0; p < P_LINSYS; p++) {
        bdf_options opt;
        bdf_stats st;
        double x[3], xd[3] = {0.0, 0.0, 0.0};
        int n_done, status;
        bdf_default_options(&opt);
        opt.atol = atol;
        if (p == P_SWITCH) { opt.tstops = tstops; opt.n_tstops = 1; }
        if (p == P_SINGULAR) opt.skip_init = 1;
        memcpy(x, X0[p], sizeof x);
        status = harness_solve(p, PAR[p], &opt, 0.0, x, xd, 5, t_out, x_out,
                               xd_out, &n_done, &st, msg, (int)sizeof msg,
                               NULL, NULL, NULL);
        printf("problem %d: %s n_done=%d steps=%ld  %s\n", p,
               bdf_status_name(status), n_done, st.steps, msg);
        if (EXPECT[p] >= 0 ? status != EXPECT[p]
                           : (status != BDF_CALLBACK_FAILURE &&
                              status != BDF_STEP_TOO_SMALL))
            bad = 1;
    }
    {   /* fixed order, fixed step; and bad input */
        bdf_options opt;
        double x[1] = {1.0}, xd[1] = {0.0}, xo[1];
        double t1[1] = {1.0};
        int n_done, status;
        bdf_default_options(&opt);
        opt.atol = atol;
        opt.fixed_order = 5;
        opt.fixed_step = 0.01;
        opt.h_init = 1e-4;
        status = harness_solve(P_SCALAR, PAR[0], &opt, 0.0, x, xd, 1, t1, xo,
                               NULL, &n_done, NULL, msg, (int)sizeof msg,
                               NULL, NULL, NULL);
        printf("fixed: %s x(1) - exp(-1) = %.3g\n", bdf_status_name(status),
               xo[0] - exp(-1.0));
        if (status != BDF_SUCCESS) bad = 1;
        opt.rtol = -1.0;
        status = harness_solve(P_SCALAR, PAR[0], &opt, 0.0, x, xd, 1, t1, xo,
                               NULL, &n_done, NULL, msg, (int)sizeof msg,
                               NULL, NULL, NULL);
        printf("bad input: %s  %s\n", bdf_status_name(status), msg);
        if (status != BDF_BAD_INPUT) bad = 1;
    }
    {   /* init failure, max_steps, newton failure, many tstops, larger n */
        static const double nl_par[8] = {0.0}, fail_par[8] = {1.0, 2.0};
        static const double stops[4] = {0.2, 0.4, 0.6, 0.8};
        double lin_par[1 + 10 * 10];
        bdf_options opt;
        bdf_stats st;
        double x[10], xd[10], xo[5 * 10], xdo[5 * 10], at[10];
        int n_done, status, i, j;
        for (i = 0; i < 10; i++) at[i] = 1e-10;
        bdf_default_options(&opt);
        opt.atol = at;
        x[0] = -2.5; x[1] = 0.0; xd[0] = xd[1] = 0.0;
        status = harness_solve(P_INIT_NL, nl_par, &opt, 0.0, x, xd, 5, t_out,
                               xo, xdo, &n_done, &st, msg, (int)sizeof msg,
                               NULL, NULL, NULL);
        printf("init failure: %s  %s\n", bdf_status_name(status), msg);
        if (status != BDF_INIT_FAILURE) bad = 1;
        x[0] = 1.0; xd[0] = 0.0;
        opt.max_steps = 7;
        status = harness_solve(P_SCALAR, PAR[0], &opt, 0.0, x, xd, 5, t_out,
                               xo, xdo, &n_done, &st, msg, (int)sizeof msg,
                               NULL, NULL, NULL);
        printf("max steps: %s  %s\n", bdf_status_name(status), msg);
        if (status != BDF_TOO_MUCH_WORK) bad = 1;
        opt.max_steps = 500000;
        x[0] = 1.0; xd[0] = 0.0;
        status = harness_solve(P_FAIL, fail_par, &opt, 0.0, x, xd, 5, t_out,
                               xo, xdo, &n_done, &st, msg, (int)sizeof msg,
                               NULL, NULL, NULL);
        printf("newton failure: %s  %s\n", bdf_status_name(status), msg);
        if (status != BDF_CALLBACK_FAILURE && status != BDF_STEP_TOO_SMALL) bad = 1;
        opt.tstops = stops;
        opt.n_tstops = 4;
        lin_par[0] = 10;
        for (j = 0; j < 10; j++)
            for (i = 0; i < 10; i++)
                lin_par[1 + i + 10 * j] = (i == j ? -2.0 - i : 0.0) + (i == j + 1 ? 1.0 : 0.0)
                                          + (j == i + 3 ? 0.5 : 0.0);
        for (i = 0; i < 10; i++) { x[i] = 1.0 + i; xd[i] = 0.0; }
        status = harness_solve(P_LINSYS, lin_par, &opt, 0.0, x, xd, 5, t_out,
                               xo, xdo, &n_done, &st, msg, (int)sizeof msg,
                               NULL, NULL, NULL);
        printf("linsys n=10 with tstops: %s  %s\n", bdf_status_name(status), msg);
        if (status != BDF_SUCCESS) bad = 1;
    }
    return bad;
}
#endif
