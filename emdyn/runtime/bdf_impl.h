/*
 * bdf_impl.h -- private to the integrator's files, not an API (bdf.h is): the work
 * space, the constants and helpers more than one of the files uses, and the functions
 * one of them calls in another.
 *   bdf.c     the stepping core (bdf_solve, bdf_solve_in) and the work space
 *   bdf_ic.c  the consistent initialisation, also as bdf_consistent_points
 *   bdf_lu.c  the dense LU (bdf_lu_factor, bdf_lu_solve)
 */
#ifndef EMDYN_BDF_IMPL_H
#define EMDYN_BDF_IMPL_H

#include "bdf.h"

#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

/* Functions the files share but the API does not include: hidden from the shared
 * library's exports (GCC, Clang), so that calls between the files are direct, with no
 * PLT indirection, and the library exports its API only. */
#ifndef EMDYN_INTERNAL
#if defined(__GNUC__) && !defined(_WIN32)
#define EMDYN_INTERNAL __attribute__((visibility("hidden")))
#else
#define EMDYN_INTERNAL
#endif
#endif

/* Constants bdf.c and bdf_ic.c share (the others are at the top of each file) */
#define MAX_ORDER BDF_MAX_ORDER
#define NEWTON_EPS 0.33           /* corrector convergence: ss*|delta| <= NEWTON_EPS; the
                                     initialisation's tolerance is a fraction of it */
#define H_INIT_FRACTION 1e-3      /* h0 = this * segment length; the initialisation's
                                     time scale of xd */

/* ------------------------------------------------------------------ */
/* Work space                                                          */
/* ------------------------------------------------------------------ */

/* Outcome of one step attempt (or of the Newton solve inside it). */
typedef enum {
    TRY_OK = 0,
    TRY_ERR_FAIL,     /* error test */
    TRY_CONV_FAIL,    /* Newton did not converge */
    TRY_RES_FAIL,     /* residual callback failed / non-finite */
    TRY_JAC_FAIL,     /* newton callback failed / non-finite */
    TRY_SINGULAR      /* zero pivot */
} try_result;

typedef struct {
    double psi[MAX_ORDER + 1], alpha[MAX_ORDER + 1], beta[MAX_ORDER + 1];
    double sigma[MAX_ORDER + 1], gamma[MAX_ORDER + 1];
    double cj, ck;
} bdf_coeffs;

typedef struct {
    int n;
    const bdf_problem *prob;
    const bdf_options *opt;
    bdf_stats *st;

    int *is_diff;        /* 1: differential (algebraic == 0) */
    int *in_err;         /* 1: in error test */
    int n_err;
    int maxord;          /* effective max order (fixed_order if set) */
    int fixed_order;     /* 0 or the fixed order */
    double fixed_step;   /* 0 or H */
    double hmax;         /* +inf if unlimited */

    /* accepted history */
    double *phi[MAX_ORDER + 2];
    double psi[MAX_ORDER + 1];
    double tn, hused;
    int kused, ns, phase;
    int nq, nq_order;    /* accepted steps in a row at order nq_order */
    double *yn, *ypn;    /* accepted state at tn */
    double *ysave, *ypsave;  /* state before a (re)initialisation */
    int in_init;             /* 1 while bdf_consistent_init runs: use init callbacks */
    double *ewt;         /* 1/(rtol |y| + atol): Newton convergence norm */
    double *eewt;        /* ewt on the error-test components, 0 elsewhere, so the
                            error norms need no mask test per component */
    double *nwt;         /* Newton-test weights: ewt, times |h| for index-2 rows */
    const double *nw;    /* the weights in use: nwt, or ewt without index-2 rows */
    double h_try;        /* step size of the current attempt */
    double pnorm;        /* wrms norm of the prediction in the weights nw */

    /* proposal for the next attempt */
    double h;
    int k;

    /* attempt */
    bdf_coeffs c;
    int ns_try;
    double *y, *yp, *ypred, *yppred, *ee, *delta, *res, *tmp;

    /* Newton matrix */
    double *J, *J2;
    int *piv;
    double cj_jac, ss;
    double cj_last;           /* cj of the last accepted step (0: none yet in this segment) */
    int jac_ok;
    int jac_slow;             /* the last measured rate asks for a new matrix */
    int grow_ok;              /* 0 after an error-test failure: the next step keeps h */
    int singular_col;

    /* error estimates of the last attempt */
    double err_k, err_km1, terr_k, terr_km1, enorm_k;
    int knew;

    /* one block for all double arrays, one for ints */
    double *dblock;
    int *iblock;
} bdf_work;

/* ------------------------------------------------------------------ */
/* Helpers of bdf.c and bdf_ic.c                                       */
/* ------------------------------------------------------------------ */
static inline void format_msg(char *msg, int msg_len, const char *fmt, ...)
{
    va_list ap;
    if (!msg || msg_len <= 0) return;
    va_start(ap, fmt);
    vsnprintf(msg, (size_t)msg_len, fmt, ap);
    va_end(ap);
}

/* 1 if every v[i] is finite. Integer work on the IEEE-754 bits: the 11-bit exponent
 * plus one reaches 0x800 only for inf and nan, and an OR over the elements keeps that
 * bit; the loop vectorises, which a floating-point test per element would not, and
 * every Newton matrix (n^2 entries) is checked (benchmarks/README.md, "Design
 * measurements: Finite check"). */
static inline int all_finite(int n, const double *v)
{
    uint64_t acc = 0;
    int i;
    for (i = 0; i < n; i++) {
        uint64_t bits;
        memcpy(&bits, v + i, sizeof bits);
        acc |= ((bits >> 52) & 0x7ffu) + 1u;
    }
    return (acc & 0x800u) == 0;
}

/* ewt = 1/(rtol |y| + atol); eewt = ewt where in_err, else 0. */
static inline void set_weights(int n, double rtol, const double *atol, const double *y,
                               const int *in_err, double *ewt, double *eewt)
{
    int i;
    for (i = 0; i < n; i++) {
        ewt[i] = 1.0 / (rtol * fabs(y[i]) + atol[i]);
        eewt[i] = in_err[i] ? ewt[i] : 0.0;
    }
}

/* ------------------------------------------------------------------ */
/* Callbacks with bookkeeping                                          */
/* ------------------------------------------------------------------ */
static inline int call_residual(bdf_work *w, double t, const double *y,
                                const double *yp, double *F)
{
    int rc;
    bdf_residual_fn fn = w->in_init && w->prob->init_residual ? w->prob->init_residual
                                                              : w->prob->residual;
    w->st->residual_evals++;
    rc = fn(w->prob->user, t, y, yp, F);
    if (rc != 0 || !all_finite(w->n, F)) return 1;
    return 0;
}

static inline int call_newton(bdf_work *w, double t, const double *y,
                              const double *yp, double cj, double *J)
{
    int rc;
    bdf_newton_fn fn = w->in_init && w->prob->init_newton ? w->prob->init_newton
                                                          : w->prob->newton;
    w->st->newton_evals++;
    rc = fn(w->prob->user, t, y, yp, cj, J);
    if (rc != 0 || !all_finite(w->n * w->n, J)) return 1;
    return 0;
}

/* ------------------------------------------------------------------ */
/* Across the files                                                    */
/* ------------------------------------------------------------------ */

/* bdf.c: the work space of n components, zeroed, in an allocation of its own (0 when out
 * of memory; released by bdf_work_free) or in the caller's dwork, iwork (bdf_work_size);
 * bdf_work_attach puts the problem and options in it. */
EMDYN_INTERNAL int bdf_work_alloc(bdf_work *w, int n);
EMDYN_INTERNAL void bdf_work_free(bdf_work *w);
EMDYN_INTERNAL void bdf_work_reuse(bdf_work *w, int n, double *dwork, int *iwork);
EMDYN_INTERNAL void bdf_work_attach(bdf_work *w, const bdf_problem *prob, const bdf_options *opt,
                                    bdf_stats *st);

/* bdf_ic.c: solve F(t, x, xd) = 0 for xd (differential) and x (algebraic) in place, with
 * the initialisation callbacks; seglen scales xd in the convergence test (0: a point,
 * not a segment). Returns BDF_SUCCESS or BDF_INIT_FAILURE with a message. */
EMDYN_INTERNAL int bdf_consistent_init(bdf_work *w, double t, double seglen, double *x, double *xd,
                                       char *msg, int msg_len);

#endif /* EMDYN_BDF_IMPL_H */
