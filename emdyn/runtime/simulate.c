/*
 * simulate.c -- a generated model driven by the BDF integrator (see simulate.h).
 *
 * Inputs: inside the segment [a, b] the integrator is on (bdf.h's contract), u(t)
 * is evaluated with side = +1 at t == a and side = -1 for t > a, so the whole closed
 * segment sees one smooth branch of every input, including its left limit at b.
 *
 * Newton matrix: CasADi returns it in compressed-column form; it is scattered into
 * the integrator's dense column-major matrix (zeros written once per call).
 */
/* clock_gettime and sigaction are POSIX, not C99. Embedded builds without POSIX define
 * EMDYN_NO_POSIX: the clock is then C99's clock() (processor time, for measure_time and
 * progress_after) and hooks->catch_sigint uses C99's signal() (tests/test_generated.py
 * builds the runtime so, -std=c99 -pedantic). */
#ifndef EMDYN_NO_POSIX
#define _POSIX_C_SOURCE 199309L
#endif
#include "simulate.h"

#include "arena.h"

#include <float.h>
#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

/* Models with at least this many states use the structured Newton solve; below it the
 * dense LU is cheaper (robot3, 9 states: 1068 instructions per structured solve against
 * ~870 dense, callgrind). */
#define STRUCTURED_MIN_NX 24

/* Largest number of CasADi function arguments used (t, x, xd, p, u, cj). */
#define N_ARGS 6

typedef struct {
    const emdyn_model *m;
    const double *p;
    const emdyn_signal *const *inputs;
    double seg_begin;   /* the segment the integrator is on, [seg_begin, seg_end] [s] */
    double seg_end;
    double *u;          /* nu */
    double u_t;         /* u holds the inputs at (u_t, u_side): the Newton iterations of a
                           step evaluate the residual at one t, the signals once */
    int u_side;
    int *u_fixed;       /* nu flags, during a segment: input k is constant on it ... */
    double *u_seg;      /* ... with this value (a hold table without a step inside) */
    double *stack;      /* scratch for signal programs */
    const double **arg; /* CasADi argument pointers */
    double **res;
    emdyn_int *iw;
    double *w;
    double *jac_nz;     /* nonzeros of the Newton matrix */
    double *mon;        /* n_monitor loop ratios */
    double *mon_hist;   /* per loop: t and ratio at the two previous accepted steps */
    double *mon_x;      /* states x, xd at those two steps (4 nx), then scratch (2 nx) */
    double *mon_i;      /* n_monitor ratios at an interpolated state */
    double *rbd_work;   /* kernel backend: rbd.c workspace, tau, dID/dq, dID/dv, M */
    double *rbd_tau, *rbd_dq, *rbd_dv, *rbd_M;
    /* structured Newton solve: per q block the LU of J_qq and Z = J_qq^-1 J_qv; the
     * rows of the rest against q, J_rq (nr x nq); the Schur complement S (nr x nr) */
    double *ls_block, *ls_Z, *ls_Jrq, *ls_S, *ls_y;
    int *ls_piv, *ls_bpiv;
    int ls_dense;       /* 1: this factorisation fell back to the dense LU (J kept in place) */
    double *ls_J;       /* the dense factors then */
    int n_hist;
    double *proj;       /* output projection: phi, A, jcv, B */
    double *rhs;
    int *piv;
    emdyn_hooks *hooks; /* NULL or instrumentation */
    double next_report; /* next progress time */
    double t_stop;      /* the loop monitor's singular time, when it lies before the step that found it */
    double wall_start;  /* [s] now_seconds() when the run began (progress_after) */
    int bad_input;      /* the last input found non-finite (-1: none), at bad_input_t: a */
    double bad_input_t; /* failed run names it, as the residual failure alone would not */
    double bad_input_value;
    void *block;        /* every buffer above, one allocation (ctx_init) */
    size_t block_size;  /* [bytes] */
} sim_ctx;

static double now_seconds(void)
{
#ifdef EMDYN_NO_POSIX
    return (double)clock() / (double)CLOCKS_PER_SEC;
#else
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
#endif
}

static void eval_inputs(sim_ctx *c, double t, int side)
{
    int k;
    if (t == c->u_t && side == c->u_side) return;
    c->u_t = t;
    c->u_side = side;
    for (k = 0; k < c->m->nu; ++k) {
        c->u[k] = c->u_fixed[k] ? c->u_seg[k] : emdyn_signal_eval(c->inputs[k], t, side, c->stack);
        if (!isfinite(c->u[k])) {
            c->bad_input = k;
            c->bad_input_t = t;
            c->bad_input_value = c->u[k];
        }
    }
}

/* 1 if signal s is a hold table with no step strictly inside (a, b): then it is constant
 * on the closed segment as the integrator sees it (right limit at a, left limits
 * after, see the top of this file). Steps (piecewise-constant voltages or torques) are
 * the commonest inputs, and a table lookup per residual costs ~80 instructions. */
static int constant_on(const emdyn_signal *s, double a, double b)
{
    int i;
    if (s->kind != EMDYN_SIGNAL_TABLE || s->interpolation != EMDYN_INTERP_HOLD || s->n_points < 1) return 0;
    for (i = 0; i < s->n_points; ++i)
        if (s->times[i] > a && s->times[i] < b) return 0;
    return 1;
}

/* Forget the per-segment constants (outside bdf_solve, inputs are evaluated as asked). */
static void clear_fixed_inputs(sim_ctx *c)
{
    int k;
    for (k = 0; k < c->m->nu; ++k) c->u_fixed[k] = 0;
    c->u_t = NAN;
}

static int call(sim_ctx *c, const emdyn_function *f, double t, const double *x, const double *xd,
                const double *cj, double *out)
{
    static const double zero = 0.0;
    int status;
    double t0 = 0.0;
    c->arg[0] = &t;
    c->arg[1] = x;
    c->arg[2] = xd;
    c->arg[3] = c->p;
    c->arg[4] = c->u;
    c->arg[5] = cj ? cj : &zero;
    c->res[0] = out;
    if (c->hooks && c->hooks->measure_time) t0 = now_seconds();
    status = f->eval(c->arg, c->res, c->iw, c->w, 0);
    if (c->hooks && c->hooks->measure_time) c->hooks->model_seconds += now_seconds() - t0;
    return status;
}

/* The side the inputs are evaluated from at t in the segment: toward its interior, so
 * every point of [seg_begin, seg_end] sees the one smooth branch of every input (the
 * right limit at seg_begin, the left at seg_end). A step inside an expression is taken
 * at t shifted by 2^-32 |t| toward that side (signals.c); side -1 everywhere past
 * seg_begin made the first steps after a restart, ~1e-11 s long, see the input from
 * before its jump (24 V step at 1000 s: 3.7e-4 A off, 13 error-test failures). */
static int input_side(const sim_ctx *c, double t)
{
    return t - c->seg_begin <= c->seg_end - t ? 1 : -1;
}

/* Kernel backend: add the mechanism's ID(q, v, a) to the dynamic rows. */
static int add_kernel_residual(sim_ctx *c, const double *x, const double *xd, double *F)
{
    const emdyn_model *m = c->m;
    const int nq = m->rbd->nq, nv = m->rbd->nv;
    int i;
    double t0 = 0.0;
    if (c->hooks && c->hooks->measure_time) t0 = now_seconds();
    if (rbd_id(m->rbd, c->p, x, x + nq, xd + nq, c->rbd_tau, c->rbd_work)) return 1;
    for (i = 0; i < nv; ++i) F[nq + i] += c->rbd_tau[i];
    if (c->hooks && c->hooks->measure_time) c->hooks->model_seconds += now_seconds() - t0;
    return 0;
}

/* Kernel backend: dID/dq, dID/dv + cj M into the dynamic rows of the Newton matrix. */
static int add_kernel_newton(sim_ctx *c, const double *x, const double *xd, double cj, double *J)
{
    const emdyn_model *m = c->m;
    const int n = m->nx, nq = m->rbd->nq, nv = m->rbd->nv;
    int r, col;
    double t0 = 0.0;
    if (c->hooks && c->hooks->measure_time) t0 = now_seconds();
    if (rbd_id_derivatives(m->rbd, c->p, x, x + nq, xd + nq, NULL, c->rbd_dq, nv, c->rbd_dv, nv, c->rbd_M, nv,
                           c->rbd_work))
        return 1;
    for (col = 0; col < nq; ++col)
        for (r = 0; r < nv; ++r) J[(size_t)(nq + r) + (size_t)col * (size_t)n] += c->rbd_dq[r + col * nv];
    for (col = 0; col < nv; ++col)
        for (r = 0; r < nv; ++r)
            J[(size_t)(nq + r) + (size_t)(nq + col) * (size_t)n] +=
                c->rbd_dv[r + col * nv] + cj * c->rbd_M[r + col * nv];
    if (c->hooks && c->hooks->measure_time) c->hooks->model_seconds += now_seconds() - t0;
    return 0;
}

static int cb_residual(void *user, double t, const double *x, const double *xd, double *F)
{
    sim_ctx *c = (sim_ctx *)user;
    eval_inputs(c, t, input_side(c, t));
    if (call(c, &c->m->residual, t, x, xd, NULL, F)) return 1;
    return c->m->rbd ? add_kernel_residual(c, x, xd, F) : 0;
}

static int newton_into(sim_ctx *c, const emdyn_function *f, double t, const double *x, const double *xd,
                       double cj, double *J);

/* CasADi writes a dense pattern compressed as {nrow, ncol, 1}: a real compressed-column
 * pattern starts its column offsets with 0. */
static int sparsity_is_dense(const emdyn_int *sp)
{
    return sp[2] == 1;
}

static emdyn_int sparsity_nnz(const emdyn_int *sp)
{
    return sparsity_is_dense(sp) ? sp[0] * sp[1] : sp[2 + sp[1]];
}

static int cb_newton(void *user, double t, const double *x, const double *xd, double cj, double *J)
{
    sim_ctx *c = (sim_ctx *)user;
    if (newton_into(c, &c->m->newton, t, x, xd, cj, J)) return 1;
    return c->m->rbd ? add_kernel_newton(c, x, xd, cj, J) : 0;
}

static int cb_init_residual(void *user, double t, const double *x, const double *xd, double *F)
{
    sim_ctx *c = (sim_ctx *)user;
    eval_inputs(c, t, input_side(c, t));
    if (call(c, &c->m->init_residual, t, x, xd, NULL, F)) return 1;
    return c->m->rbd ? add_kernel_residual(c, x, xd, F) : 0;
}

static int cb_init_newton(void *user, double t, const double *x, const double *xd, double cj, double *J)
{
    sim_ctx *c = (sim_ctx *)user;
    if (newton_into(c, &c->m->init_newton, t, x, xd, cj, J)) return 1;
    return c->m->rbd ? add_kernel_newton(c, x, xd, cj, J) : 0;
}

/* Vertex (t*, r*) of the parabola through three (t, r) points; 0 if it has no minimum. */
static int parabola_min(const double *tt, const double *rr, double *t_star, double *r_star)
{
    double f01 = (rr[1] - rr[0]) / (tt[1] - tt[0]);
    double f12 = (rr[2] - rr[1]) / (tt[2] - tt[1]);
    double f012 = (f12 - f01) / (tt[2] - tt[0]);
    if (!(f012 > 0.0)) return 0;
    *t_star = 0.5 * (tt[0] + tt[1]) - f01 / (2.0 * f012);
    *r_star = rr[0] + f01 * (*t_star - tt[0]) + f012 * (*t_star - tt[0]) * (*t_star - tt[1]);
    return 1;
}

/* Successive parabolic steps on the interpolated ratio after a local minimum. */
#define MONITOR_REFINE_ITERS 4

/* Cubic Hermite interpolation of (x, xd) between two accepted steps (O(h^4) in x,
 * enough to evaluate a loop ratio at a time between them). */
static void hermite(int n, double ta, const double *xa, const double *xda, double tb, const double *xb,
                    const double *xdb, double t, double *x, double *xd)
{
    const double h = tb - ta, s = (t - ta) / h;
    const double h00 = (1.0 + 2.0 * s) * (1.0 - s) * (1.0 - s), h10 = s * (1.0 - s) * (1.0 - s);
    const double h01 = s * s * (3.0 - 2.0 * s), h11 = s * s * (s - 1.0);
    const double d00 = 6.0 * s * (s - 1.0) / h, d10 = (1.0 - s) * (1.0 - 3.0 * s);
    const double d01 = -d00, d11 = s * (3.0 * s - 2.0);
    int i;
    for (i = 0; i < n; ++i) {
        x[i] = h00 * xa[i] + h10 * h * xda[i] + h01 * xb[i] + h11 * h * xdb[i];
        xd[i] = d00 * xa[i] + d10 * xda[i] + d01 * xb[i] + d11 * xdb[i];
    }
}

/* The ratio of loop k at time ts in [tt[0], tt[2]], from the states of the three
 * accepted steps tt (the last one is x, xd). Returns 0 and sets *r, or 1. */
static int ratio_between(sim_ctx *c, int k, const double *tt, const double *x, const double *xd, double ts,
                         double *r)
{
    const int n = c->m->nx;
    const double *x0 = c->mon_x, *xd0 = x0 + n, *x1 = x0 + 2 * n, *xd1 = x0 + 3 * n;
    double *xi = c->mon_x + 4 * n, *xdi = xi + n;
    if (ts <= tt[1]) hermite(n, tt[0], x0, xd0, tt[1], x1, xd1, ts, xi, xdi);
    else hermite(n, tt[1], x1, xd1, tt[2], x, xd, ts, xi, xdi);
    if (call(c, &c->m->monitor, ts, xi, xdi, NULL, c->mon_i)) return 1;
    *r = c->mon_i[k];
    return 0;
}

/* Stop at a loop singularity. The ratio r = det(J J^T)/det(J0 J0^T) of a cut joint's
 * constraint Jacobian J goes to zero like (t - t*)^2 where J loses rank. BDF steps
 * usually straddle t* (a mechanism can pass a change point on the wrong branch without
 * any Newton trouble), so besides r < threshold at a step, a local minimum of r over
 * three accepted steps is located by successive parabolas through the ratio at states
 * interpolated between the steps: a value below the threshold there is a crossing.
 * (The vertex of the first parabola alone is not enough: r is a parabola only to
 * O((t - t*)^3); on a parallelogram four-bar with steps of 0.06 s it read 1.7e-6 where
 * the interpolated ratio is 4e-9.) */
static int cb_monitor(void *user, double t, const double *x, const double *xd, char *msg, int msg_len)
{
    sim_ctx *c = (sim_ctx *)user;
    const double thr = c->m->monitor_threshold;
    const int n = c->m->nx;
    int k;
    if (call(c, &c->m->monitor, t, x, xd, NULL, c->mon)) return 0;
    for (k = 0; k < c->m->n_monitor; ++k) {
        double *h = c->mon_hist + 4 * k; /* t_a, r_a, t_b, r_b */
        double r = c->mon[k], tt[3], rr[3], t_star, r_star;
        const char *name = c->m->monitor_names[k];
        if (r < thr) {
            if (msg && msg_len > 0)
                snprintf(msg, (size_t)msg_len,
                         "at t = %.10g s: the loop closed by cut joint '%s' is singular: its constraint "
                         "Jacobian lost rank (det(J J^T) fell to %.3g of its start value, threshold %.3g); "
                         "a dead point or change point of the mechanism", t, name, r, thr);
            return 1;
        }
        if (c->n_hist >= 2) {
            tt[0] = h[0]; rr[0] = h[1]; tt[1] = h[2]; rr[1] = h[3]; tt[2] = t; rr[2] = r;
            if (rr[1] <= rr[0] && rr[1] <= rr[2]) {
                double pt[3] = {tt[0], tt[1], tt[2]}, pr[3] = {rr[0], rr[1], rr[2]};
                int it;
                for (it = 0; it < MONITOR_REFINE_ITERS; ++it) {
                    double r_i;
                    if (!parabola_min(pt, pr, &t_star, &r_star) || !(t_star > pt[0] && t_star < pt[2])) break;
                    if (ratio_between(c, k, tt, x, xd, t_star, &r_i)) break;
                    if (r_i < thr) {
                        if (msg && msg_len > 0)
                            snprintf(msg, (size_t)msg_len,
                                     "at t = %.10g s: the loop closed by cut joint '%s' passed through a "
                                     "singular configuration at t = %.6g s (det(J J^T) at the interpolated "
                                     "state there %.3g of its start value, threshold %.3g): a dead point or "
                                     "change point, past which the motion is not unique",
                                     t, name, t_star, r_i, thr);
                        c->t_stop = t_star; /* the outputs past it are cut off (emdyn_simulate_ex) */
                        return 1;
                    }
                    if (!(r_i < pr[1])) break; /* no deeper valley between the steps */
                    /* keep the new lowest point and its two neighbours */
                    if (t_star < pt[1]) { pt[2] = pt[1]; pr[2] = pr[1]; }
                    else { pt[0] = pt[1]; pr[0] = pr[1]; }
                    pt[1] = t_star;
                    pr[1] = r_i;
                }
            }
        }
        h[0] = h[2]; h[1] = h[3]; h[2] = t; h[3] = r;
    }
    /* the states of the last two steps, for ratio_between */
    memcpy(c->mon_x, c->mon_x + 2 * n, sizeof(double) * (size_t)(2 * n));
    memcpy(c->mon_x + 2 * n, x, sizeof(double) * (size_t)n);
    memcpy(c->mon_x + 3 * n, xd, sizeof(double) * (size_t)n);
    if (c->n_hist < 2) c->n_hist++;
    return 0;
}

static int newton_into(sim_ctx *c, const emdyn_function *f, double t, const double *x, const double *xd,
                       double cj, double *J)
{
    const emdyn_int *sp = f->sparsity_out(0);
    emdyn_int n = sp[0], ncol = sp[1];
    const emdyn_int *colind = sp + 2, *row = sp + 2 + ncol + 1;
    double *nz = c->jac_nz;
    emdyn_int j, k;
    int status;
    eval_inputs(c, t, input_side(c, t));
    if (sparsity_is_dense(sp)) return call(c, f, t, x, xd, &cj, J); /* column-major already */
    status = call(c, f, t, x, xd, &cj, nz);
    if (status) return status;
    memset(J, 0, sizeof(double) * (size_t)(n * ncol));
    for (j = 0; j < ncol; ++j)
        for (k = colind[j]; k < colind[j + 1]; ++k)
            J[row[k] + j * n] = nz[k];
    return 0;
}

/* ---- structured Newton solve (emdyn_model.qblock) ---------------------------------- */
#define QBLOCK_MAX 7 /* a free joint's q */

/* Column-major n x n matrix entry. */
#define AT(A, n, i, j) ((A)[(size_t)(i) + (size_t)(j) * (size_t)(n)])

static int ls_setup(void *user, double *J)
{
    sim_ctx *c = (sim_ctx *)user;
    const emdyn_model *m = c->m;
    const int n = m->nx, nq = m->nq, nr = n - nq;
    int b, i, j, k;
    double *blk = c->ls_block, *Z = c->ls_Z;
    /* the kinematic rows must couple a joint's q only with its own q and v; if they do
     * not (they always should), fall back to the dense LU rather than fail */
    c->ls_dense = 0;
    for (b = 0; b < m->n_qblocks && !c->ls_dense; ++b) {
        const int q0 = m->qblock[4 * b], nqb = m->qblock[4 * b + 1];
        const int v0 = m->qblock[4 * b + 2], nvb = m->qblock[4 * b + 3];
        for (i = q0; i < q0 + nqb && !c->ls_dense; ++i)
            for (j = 0; j < n; ++j) {
                int inside = (j >= q0 && j < q0 + nqb) || (j >= v0 && j < v0 + nvb);
                if (!inside && AT(J, n, i, j) != 0.0) {
                    c->ls_dense = 1;
                    break;
                }
            }
    }
    if (c->ls_dense) {
        c->ls_J = J;
        return bdf_lu_factor(n, J, c->ls_piv) ? 1 : 0;
    }
    /* per block: factor J_qq, Z_b = J_qq^-1 J_qv (nqb x nvb), kept block after block */
    for (b = 0, k = 0; b < m->n_qblocks; ++b) {
        const int q0 = m->qblock[4 * b], nqb = m->qblock[4 * b + 1];
        const int v0 = m->qblock[4 * b + 2], nvb = m->qblock[4 * b + 3];
        double *A = blk + QBLOCK_MAX * QBLOCK_MAX * b, *Zb = Z + k;
        for (j = 0; j < nqb; ++j)
            for (i = 0; i < nqb; ++i) A[i + j * nqb] = AT(J, n, q0 + i, q0 + j);
        if (bdf_lu_factor(nqb, A, c->ls_bpiv + QBLOCK_MAX * b)) return 1;
        for (j = 0; j < nvb; ++j) {
            for (i = 0; i < nqb; ++i) Zb[i + j * nqb] = AT(J, n, q0 + i, v0 + j);
            bdf_lu_solve(nqb, A, c->ls_bpiv + QBLOCK_MAX * b, Zb + j * nqb);
        }
        k += nqb * nvb;
    }
    /* S = J_rr - J_rq Z, rows and columns of the rest (x[nq..]) */
    for (j = 0; j < nr; ++j)
        for (i = 0; i < nr; ++i) AT(c->ls_S, nr, i, j) = AT(J, n, nq + i, nq + j);
    for (j = 0; j < nq; ++j)
        for (i = 0; i < nr; ++i) AT(c->ls_Jrq, nr, i, j) = AT(J, n, nq + i, j);
    for (b = 0, k = 0; b < m->n_qblocks; ++b) {
        const int q0 = m->qblock[4 * b], nqb = m->qblock[4 * b + 1];
        const int v0 = m->qblock[4 * b + 2], nvb = m->qblock[4 * b + 3];
        const double *Zb = Z + k;
        int a, r;
        for (j = 0; j < nvb; ++j)
            for (a = 0; a < nqb; ++a) {
                double z = Zb[a + j * nqb];
                const double *col = c->ls_Jrq + (size_t)(q0 + a) * (size_t)nr;
                double *s = c->ls_S + (size_t)(v0 + j - nq) * (size_t)nr;
                if (z == 0.0) continue;
                for (r = 0; r < nr; ++r) s[r] -= col[r] * z;
            }
        k += nqb * nvb;
    }
    return bdf_lu_factor(nr, c->ls_S, c->ls_piv) ? 1 : 0;
}

static void ls_solve(void *user, double *x)
{
    sim_ctx *c = (sim_ctx *)user;
    const emdyn_model *m = c->m;
    const int n = m->nx, nq = m->nq, nr = n - nq;
    double *y = c->ls_y, *xr = x + nq;
    int b, i, j, k;
    if (c->ls_dense) {
        bdf_lu_solve(n, c->ls_J, c->ls_piv, x);
        return;
    }
    /* y = J_qq^-1 b_q block by block */
    for (b = 0; b < m->n_qblocks; ++b) {
        const int q0 = m->qblock[4 * b], nqb = m->qblock[4 * b + 1];
        for (i = 0; i < nqb; ++i) y[q0 + i] = x[q0 + i];
        bdf_lu_solve(nqb, c->ls_block + QBLOCK_MAX * QBLOCK_MAX * b, c->ls_bpiv + QBLOCK_MAX * b, y + q0);
    }
    /* S x_r = b_r - J_rq y */
    for (j = 0; j < nq; ++j) {
        const double yj = y[j], *col = c->ls_Jrq + (size_t)j * (size_t)nr;
        if (yj == 0.0) continue;
        for (i = 0; i < nr; ++i) xr[i] -= col[i] * yj;
    }
    bdf_lu_solve(nr, c->ls_S, c->ls_piv, xr);
    /* x_q = y - Z x_v */
    for (b = 0, k = 0; b < m->n_qblocks; ++b) {
        const int q0 = m->qblock[4 * b], nqb = m->qblock[4 * b + 1];
        const int v0 = m->qblock[4 * b + 2], nvb = m->qblock[4 * b + 3];
        const double *Zb = c->ls_Z + k;
        for (i = 0; i < nqb; ++i) {
            double s = y[q0 + i];
            for (j = 0; j < nvb; ++j) s -= Zb[i + j * nqb] * x[v0 + j];
            x[q0 + i] = s;
        }
        k += nqb * nvb;
    }
}

static void ls_carve(sim_ctx *c, arena *k)
{
    const emdyn_model *m = c->m;
    const size_t n = (size_t)m->nx, nq = (size_t)m->nq, nr = n - nq, nb = (size_t)m->n_qblocks;
    size_t nz = 0, b;
    for (b = 0; b < nb; ++b) nz += (size_t)(m->qblock[4 * b + 1] * m->qblock[4 * b + 3]);
    c->ls_block = arena_doubles(k, nb * QBLOCK_MAX * QBLOCK_MAX + 1);
    c->ls_Z = arena_doubles(k, nz + 1);
    c->ls_Jrq = arena_doubles(k, nr * nq + 1);
    c->ls_S = arena_doubles(k, nr * nr + 1);
    c->ls_y = arena_doubles(k, nq + 1);
    c->ls_piv = arena_ints(k, n + 1); /* n: the dense fallback uses it too */
    c->ls_bpiv = arena_ints(k, nb * QBLOCK_MAX + 1);
}

static void cb_segment(void *user, double t_begin, double t_end)
{
    sim_ctx *c = (sim_ctx *)user;
    int k;
    c->seg_begin = t_begin;
    c->seg_end = t_end;
    clear_fixed_inputs(c);
    for (k = 0; k < c->m->nu; ++k)
        if (constant_on(c->inputs[k], t_begin, t_end)) {
            c->u_seg[k] = emdyn_signal_eval(c->inputs[k], t_begin, 1, c->stack);
            c->u_fixed[k] = 1;
        }
}

static void work_size(const emdyn_function *f, emdyn_int *sz_arg, emdyn_int *sz_res, emdyn_int *sz_iw,
                      emdyn_int *sz_w)
{
    emdyn_int a = 0, r = 0, i = 0, w = 0;
    f->work(&a, &r, &i, &w);
    if (a > *sz_arg) *sz_arg = a;
    if (r > *sz_res) *sz_res = r;
    if (i > *sz_iw) *sz_iw = i;
    if (w > *sz_w) *sz_w = w;
}

static int max_stack(const emdyn_model *m, const emdyn_signal *const *inputs)
{
    int k, s = 1;
    for (k = 0; k < m->nu; ++k)
        if (inputs[k]->kind == EMDYN_SIGNAL_PROGRAM && inputs[k]->max_stack > s) s = inputs[k]->max_stack;
    return s;
}

/* The sizes ctx_carve lays out, from the model's CasADi functions and the inputs. */
typedef struct {
    emdyn_int arg, res, iw, w, nnz;
    int stack;
} ctx_sizes;

static void ctx_carve(sim_ctx *c, arena *k, const ctx_sizes *z)
{
    const emdyn_model *m = c->m;
    const size_t nu = (size_t)(m->nu > 0 ? m->nu : 1);
    c->u = arena_doubles(k, nu);
    c->u_seg = arena_doubles(k, nu);
    c->u_fixed = arena_ints(k, nu);
    c->stack = arena_doubles(k, (size_t)z->stack);
    c->arg = (const double **)arena_piece(k, (size_t)z->arg, sizeof(double *));
    c->res = (double **)arena_piece(k, (size_t)z->res, sizeof(double *));
    c->iw = (emdyn_int *)arena_piece(k, (size_t)(z->iw > 0 ? z->iw : 1), sizeof(emdyn_int));
    c->w = arena_doubles(k, (size_t)(z->w > 0 ? z->w : 1));
    c->jac_nz = arena_doubles(k, (size_t)(z->nnz > 0 ? z->nnz : 1));
    c->mon = arena_doubles(k, (size_t)(m->n_monitor > 0 ? m->n_monitor : 1));
    if (m->rbd) {
        size_t nv = (size_t)m->rbd->nv, nq = (size_t)m->rbd->nq;
        c->rbd_work = arena_doubles(k, rbd_work_size(m->rbd) + nv * (1 + nq + 2 * nv) + 1);
        if (c->rbd_work) {
            c->rbd_tau = c->rbd_work + rbd_work_size(m->rbd);
            c->rbd_dq = c->rbd_tau + nv;
            c->rbd_dv = c->rbd_dq + nv * nq;
            c->rbd_M = c->rbd_dv + nv * nv;
        }
    }
    if (m->n_qblocks > 0) ls_carve(c, k);
    c->mon_hist = arena_doubles(k, (size_t)(4 * m->n_monitor + 1));
    c->mon_x = arena_doubles(k, m->n_monitor > 0 ? (size_t)(6 * m->nx) : 1);
    c->mon_i = arena_doubles(k, (size_t)(m->n_monitor + 1));
    c->proj = arena_doubles(k, (size_t)(2 * m->n_dep * (m->n_dep + 1) + 1));
    c->rhs = arena_doubles(k, (size_t)(m->n_dep + 1));
    c->piv = arena_ints(k, (size_t)(m->n_dep + 1));
}

/* Sets the context up with its buffers in one zeroed block; returns 0 or BDF_NO_MEMORY
 * (c->block is then NULL: ctx_free is still safe). */
static int ctx_init(sim_ctx *c, const emdyn_model *m, const double *p, const emdyn_signal *const *inputs)
{
    ctx_sizes z = {N_ARGS, 1, 0, 0, 0, 1};
    arena k = arena_at(NULL, ARENA_ALIGN);
    z.nnz = sparsity_nnz(m->newton.sparsity_out(0));
    memset(c, 0, sizeof *c);
    c->m = m;
    c->u_t = NAN; /* no inputs evaluated yet */
    c->t_stop = HUGE_VAL;
    c->seg_end = HUGE_VAL;
    c->bad_input = -1;
    c->p = p ? p : m->p_default;
    c->inputs = inputs ? inputs : m->inputs;
    work_size(&m->residual, &z.arg, &z.res, &z.iw, &z.w);
    work_size(&m->newton, &z.arg, &z.res, &z.iw, &z.w);
    work_size(&m->outputs, &z.arg, &z.res, &z.iw, &z.w);
    work_size(&m->init_residual, &z.arg, &z.res, &z.iw, &z.w);
    work_size(&m->init_newton, &z.arg, &z.res, &z.iw, &z.w);
    if (m->n_monitor > 0) work_size(&m->monitor, &z.arg, &z.res, &z.iw, &z.w);
    if (m->n_dep > 0) {
        work_size(&m->project, &z.arg, &z.res, &z.iw, &z.w);
        if (z.res < 4) z.res = 4;
    }
    if (sparsity_nnz(m->init_newton.sparsity_out(0)) > z.nnz) z.nnz = sparsity_nnz(m->init_newton.sparsity_out(0));
    z.stack = max_stack(m, c->inputs);
    ctx_carve(c, &k, &z);                 /* measure */
    c->block = calloc(k.used, 1);
    if (!c->block) return BDF_NO_MEMORY;
    c->block_size = k.used;
    k = arena_at(c->block, ARENA_ALIGN);
    ctx_carve(c, &k, &z);                 /* lay out */
    return 0;
}

static void ctx_free(sim_ctx *c)
{
    free(c->block);
    c->block = NULL;
}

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

static int outputs_at(sim_ctx *c, double t, int side, const double *x, const double *xd, double *y)
{
    eval_inputs(c, t, side);
    return call(c, &c->m->outputs, t, x, xd, NULL, y);
}

int emdyn_eval_outputs(const emdyn_model *m, const double *p, const emdyn_signal *const *inputs,
                       double t, int side, const double *x, const double *xd, double *y)
{
    sim_ctx c;
    int status = ctx_init(&c, m, p, inputs);
    if (status == 0) status = outputs_at(&c, t, side, x, xd, y);
    ctx_free(&c);
    return status;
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

/* The integrator's view of the model (callbacks on c). */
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
        if (now_seconds() - c->wall_start >= c->hooks->progress_after &&
            c->hooks->progress(c->hooks->progress_user, t)) {
            if (msg && msg_len > 0) snprintf(msg, (size_t)msg_len, "at t = %.10g s: stopped by the progress callback", t);
            return 1;
        }
    }
    return c->m->n_monitor > 0 ? cb_monitor(user, t, x, xd, msg, msg_len) : 0;
}

static void fill_problem(sim_ctx *c, bdf_problem *prob)
{
    const emdyn_model *m = c->m;
    int k;
    memset(prob, 0, sizeof *prob);
    prob->n = m->nx;
    prob->init_residual = cb_init_residual;
    prob->init_newton = cb_init_newton;
    prob->monitor = m->n_monitor > 0 || (c->hooks && (c->hooks->progress || c->hooks->catch_sigint)) ? cb_step
                                                                                                      : NULL;
    /* index-2 weighting only where there are index-2 variables (loop multipliers) */
    for (k = 0; m->index2 && k < m->nx && !prob->index2; ++k)
        if (m->index2[k]) prob->index2 = m->index2;
    if (m->n_qblocks > 0 && m->nx >= STRUCTURED_MIN_NX) {
        prob->lsetup = ls_setup;
        prob->lsolve = ls_solve;
    }
    prob->constraint_rows = m->constraint_rows;
    prob->residual = cb_residual;
    prob->newton = cb_newton;
    prob->segment = cb_segment;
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
 * after a step-size change (robot3_parallelogram, stabilized, rtol 1e-8: |d lambda| up
 * to 3 N for 0.1 s after the restart at 1 s, against 2e-3 N elsewhere). For models with
 * index-2 variables the outputs are therefore evaluated at a copy of each point whose
 * algebraic variables and xd are solved again from its q, v by the initialisation
 * equations (bdf_consistent_points, tolerances opt): the multipliers the state
 * determines (then 6e-6 N from a tight reference). The states themselves stay as the
 * integrator left them: the solve costs about twice a run's integration on
 * robot3_parallelogram, paid only when outputs are read.
 * scratch: NULL, or the work space of a caller that allocates once (emdyn_plant): 2 n_out
 * nx doubles for the copies, and bdf_work_size(nx) for the solve.
 * Returns the number of failed rows, or -1 when out of memory. */
typedef struct {
    double *xs;
    double *bdf_d;
    int *bdf_i;
} outputs_scratch;

static int outputs_pass(sim_ctx *c, const bdf_options *opt, double t0, int n_tstops, const double *tstops,
                        int n_out, const double *t_out, const double *x_out, const double *xd_out,
                        double *y_out, const outputs_scratch *scratch)
{
    const emdyn_model *m = c->m;
    const size_t nx = (size_t)m->nx, nxo = (size_t)n_out * nx;
    bdf_problem prob;
    double *xs = NULL, *bdf_d = NULL;
    int *bdf_i = NULL;
    int k, b, failed = 0;
    fill_problem(c, &prob);
    clear_fixed_inputs(c);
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
         * of them per output row was quadratic); t's segment is the one the state was
         * integrated on: at a breakpoint after t0 the one ending there (the left limit) */
        while (b < n_tstops && tstops[b] < t) ++b;
        c->seg_begin = b > 0 && tstops[b - 1] > t0 ? tstops[b - 1] : t0;
        c->seg_end = b < n_tstops && tstops[b] > t0 ? tstops[b] : HUGE_VAL;
        if (xs) { /* the multipliers the point's q, v determine, on its own segment's inputs */
            bdf_consistent_points_in(&prob, opt, 1, &t_out[k], xk, xdk, bdf_d, bdf_i);
        }
        if (outputs_at(c, t, input_side(c, t), xs ? xk : x_out + (size_t)k * nx, xs ? xdk : xd_out + (size_t)k * nx,
                       y_out + (size_t)k * (size_t)m->ny)) {
            int i;
            for (i = 0; i < m->ny; ++i) y_out[(size_t)k * (size_t)m->ny + (size_t)i] = NAN;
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

int emdyn_outputs(const emdyn_model *m, const double *p, const emdyn_signal *const *inputs,
                  const bdf_options *opt, double t0, int n_out, const double *t_out, const double *x_out,
                  const double *xd_out, double *y_out)
{
    sim_ctx c;
    int status;
    if (!m || !opt || (n_out > 0 && (!t_out || !x_out || !xd_out || !y_out))) return -1;
    status = ctx_init(&c, m, p, inputs);
    if (status == 0)
        status = outputs_pass(&c, opt, t0, opt->n_tstops, opt->tstops, n_out, t_out, x_out, xd_out, y_out, NULL);
    else status = -1;
    ctx_free(&c);
    return status;
}

static int run_in(sim_ctx *c, const bdf_options *opt, double t0, double *x, double *xd, int n_out,
                  const double *t_out, double *x_out, double *xd_out, double *y_out, int *n_done, bdf_stats *stats,
                  char *msg, int msg_len, emdyn_hooks *hooks, double *bdf_d, int *bdf_i,
                  const outputs_scratch *scratch);

/* ---- the plant: emdyn_advance without allocation --------------------------------- */
struct emdyn_plant {
    const emdyn_model *m;
    sim_ctx ctx;            /* as ctx_init left it: each advance runs in a copy, its block zeroed */
    emdyn_signal *held;     /* nu one-point hold tables of u */
    const emdyn_signal **inputs;
    double *u;              /* nu: the held values */
    double *x_out, *xd_out; /* nx each: the row at t_next */
    double *bdf_d;          /* the integrator's work space (bdf_work_size), which the */
    int *bdf_i;             /* outputs' loop re-solve reuses after it */
    outputs_scratch scratch;
    void *block;            /* all of the above but ctx's, one allocation */
};

/* a one-point hold table is its value at every t */
static const double HELD_FROM = 0.0;

static void plant_carve(emdyn_plant *w, arena *k)
{
    const emdyn_model *m = w->m;
    const size_t nu = (size_t)m->nu + 1, nx = (size_t)m->nx;
    size_t nd, ni;
    bdf_work_size(m->nx, &nd, &ni);
    w->held = (emdyn_signal *)arena_piece(k, nu, sizeof(emdyn_signal));
    w->inputs = (const emdyn_signal **)arena_piece(k, nu, sizeof(emdyn_signal *));
    w->u = arena_doubles(k, nu);
    w->x_out = arena_doubles(k, nx);
    w->xd_out = arena_doubles(k, nx);
    w->bdf_d = arena_doubles(k, nd);
    w->bdf_i = arena_ints(k, ni);
    w->scratch.xs = arena_doubles(k, 2 * nx);
    w->scratch.bdf_d = w->bdf_d;
    w->scratch.bdf_i = w->bdf_i;
}

emdyn_plant *emdyn_plant_new(const emdyn_model *m)
{
    emdyn_plant *w;
    arena k = arena_at(NULL, ARENA_ALIGN);
    int j;
    if (!m) return NULL;
    w = (emdyn_plant *)calloc(1, sizeof *w);
    if (!w) return NULL;
    w->m = m;
    plant_carve(w, &k); /* measure */
    w->block = calloc(k.used, 1);
    if (!w->block) {
        free(w);
        return NULL;
    }
    k = arena_at(w->block, ARENA_ALIGN);
    plant_carve(w, &k); /* lay out */
    for (j = 0; j < m->nu; ++j) {
        w->held[j].kind = EMDYN_SIGNAL_TABLE;
        w->held[j].interpolation = EMDYN_INTERP_HOLD;
        w->held[j].n_points = 1;
        w->held[j].times = &HELD_FROM;
        w->held[j].values = w->u + j;
        w->inputs[j] = w->held + j;
    }
    if (ctx_init(&w->ctx, m, NULL, w->inputs)) {
        emdyn_plant_free(w);
        return NULL;
    }
    return w;
}

void emdyn_plant_free(emdyn_plant *plant)
{
    if (!plant) return;
    ctx_free(&plant->ctx);
    free(plant->block);
    free(plant);
}

int emdyn_plant_advance(emdyn_plant *plant, const double *p, const bdf_options *opt, double t, double t_next,
                        const double *u, double *x, double *xd, double *y, bdf_stats *stats, char *msg, int msg_len)
{
    const emdyn_model *m;
    sim_ctx c;
    bdf_options o;
    int k, n_done = 0, status;
    if (!plant || !opt || !x || !xd || (plant->m->nu > 0 && !u)) {
        if (msg && msg_len > 0) snprintf(msg, (size_t)msg_len, "bad input: plant, opt, x, xd or u is NULL");
        return BDF_BAD_INPUT;
    }
    m = plant->m;
    for (k = 0; k < m->nu; ++k) {
        if (!isfinite(u[k])) { /* (the consistent initialisation would fail on it, less clearly) */
            if (msg && msg_len > 0)
                snprintf(msg, (size_t)msg_len, "bad input: u[%d] (%s) = %g at t = %.10g s is not finite", k,
                         m->input_names[k], u[k], t);
            return BDF_BAD_INPUT;
        }
        plant->u[k] = u[k];
    }
    c = plant->ctx;
    memset(c.block, 0, c.block_size); /* as ctx_init's calloc left it: the numbers of a fresh run */
    c.p = p ? p : m->p_default;
    o = *opt;
    o.tstops = NULL;
    o.n_tstops = 0;
    if (stats) memset(stats, 0, sizeof *stats);
    status = run_in(&c, &o, t, x, xd, 1, &t_next, plant->x_out, plant->xd_out, y, &n_done, stats, msg, msg_len, NULL,
                    plant->bdf_d, plant->bdf_i, &plant->scratch);
    /* the output row is the state reached, projected onto the loop constraints (the
     * outputs y are of it; Python's closed loop carries it on too) */
    if (status == BDF_SUCCESS && n_done == 1) memcpy(x, plant->x_out, sizeof(double) * (size_t)m->nx);
    return status;
}

int emdyn_advance(const emdyn_model *m, const double *p, const bdf_options *opt, double t, double t_next,
                  const double *u, double *x, double *xd, double *y, bdf_stats *stats, char *msg, int msg_len)
{
    emdyn_plant *plant;
    int status;
    if (!m || !opt || !x || !xd || (m->nu > 0 && !u)) {
        if (msg && msg_len > 0) snprintf(msg, (size_t)msg_len, "bad input: m, opt, x, xd or u is NULL");
        return BDF_BAD_INPUT;
    }
    plant = emdyn_plant_new(m);
    if (!plant) {
        if (msg && msg_len > 0) snprintf(msg, (size_t)msg_len, "at t = %.10g s: out of memory", t);
        return BDF_NO_MEMORY;
    }
    status = emdyn_plant_advance(plant, p, opt, t, t_next, u, x, xd, y, stats, msg, msg_len);
    emdyn_plant_free(plant);
    return status;
}

/* One run in the context c (set up by ctx_init, or an emdyn_plant's): emdyn_simulate_ex's
 * work after the allocation. xd_out must be given when y_out is; bdf_d, bdf_i (the
 * integrator's work space) and scratch may be NULL: then they are allocated. */
static int run_in(sim_ctx *c, const bdf_options *opt, double t0, double *x, double *xd, int n_out,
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
        t_start = now_seconds();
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
    clear_fixed_inputs(c);
    sigint_restore(&sigint);
    if (hooks) hooks->total_seconds = now_seconds() - t_start;
    /* the output pass is not integration: keep it out of model_seconds, whose share of
     * total_seconds is the figure of merit */
    c->hooks = NULL;
    if (m->n_dep > 0)
        for (k = 0; k < *n_done; ++k) project_state(c, x_out + (size_t)k * (size_t)m->nx);
    if (y_out && xd_out &&
        outputs_pass(c, opt, t0, opt->n_tstops, opt->tstops, *n_done, t_out, x_out, xd_out, y_out, scratch) < 0 &&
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
    status = ctx_init(&c, m, p, inputs);
    /* the outputs need the derivatives: a buffer of its own when the caller wants none */
    if (!status && !xd_buf && y_out && n_out > 0) {
        xd_buf = (double *)calloc((size_t)n_out * (size_t)m->nx, sizeof(double));
        if (!xd_buf) status = BDF_NO_MEMORY;
    }
    if (status) {
        ctx_free(&c);
        if (msg && msg_len > 0) snprintf(msg, (size_t)msg_len, "out of memory allocating model work space");
        return status;
    }
    status = run_in(&c, opt, t0, x, xd, n_out, t_out, x_out, xd_buf, y_out, n_done, stats, msg, msg_len, hooks,
                    NULL, NULL, NULL);
    if (xd_buf != xd_out) free(xd_buf);
    ctx_free(&c);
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
