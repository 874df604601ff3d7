/*
 * model_eval.c -- a generated model evaluated for the BDF integrator (sim_impl.h): the
 * bdf_problem callbacks, the driver inputs they see, the CasADi calls, the kernel
 * backend's terms, and the simulation context that holds their work space.
 *
 * Inputs: inside the segment [a, b] the integrator is on (bdf.h's contract), u(t)
 * is evaluated with side = +1 in the first half of the segment and side = -1 in its
 * second half (sim_input_side, sim_impl.h), so the whole closed segment sees one smooth
 * branch of every input: its right limit at a, its left limit at b.
 *
 * Newton matrix: CasADi returns it in compressed-column form; it is scattered into
 * the integrator's dense column-major matrix (zeros written once per call).
 */
/* clock_gettime is POSIX, not C99. Embedded builds without POSIX define EMDYN_NO_POSIX:
 * the clock is then C99's clock() (processor time, for measure_time and progress_after;
 * tests/test_generated.py builds the runtime so, -std=c99 -pedantic). */
#ifndef EMDYN_NO_POSIX
#define _POSIX_C_SOURCE 199309L
#endif
#include "sim_impl.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

/* Largest number of CasADi function arguments used (t, x, xd, p, u, cj). */
#define N_ARGS 6

double sim_now_seconds(void)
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
 * on the closed segment as the integrator sees it (right limit at a, left limit at b,
 * see the top of this file). Steps (piecewise-constant voltages or torques) are the
 * commonest inputs, and a table lookup in every residual call is not free
 * (benchmarks/README.md, "Design measurements: Constant inputs on a segment"). */
static int constant_on(const emdyn_signal *s, double a, double b)
{
    int i;
    if (s->kind != EMDYN_SIGNAL_TABLE || s->interpolation != EMDYN_INTERP_HOLD || s->n_points < 1) return 0;
    for (i = 0; i < s->n_points; ++i)
        if (s->times[i] > a && s->times[i] < b) return 0;
    return 1;
}

void sim_clear_fixed_inputs(sim_ctx *c)
{
    int k;
    for (k = 0; k < c->m->nu; ++k) c->u_fixed[k] = 0;
    c->u_t = NAN;
}

int sim_call(sim_ctx *c, const emdyn_function *f, double t, const double *x, const double *xd,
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
    if (c->hooks && c->hooks->measure_time) t0 = sim_now_seconds();
    status = f->eval(c->arg, c->res, c->iw, c->w, 0);
    if (c->hooks && c->hooks->measure_time) c->hooks->model_seconds += sim_now_seconds() - t0;
    return status;
}

/* Coupled (mimic) models: the full coordinates of rbd.c from the model's q, v and a. */
static void expand_coupled(const sim_ctx *c, const double *q, const double *v, const double *a)
{
    const emdyn_coupling *k = c->m->coupling;
    int f;
    for (f = 0; f < c->m->rbd->nq; ++f) c->rbd_q[f] = k->q_scale[f] * q[k->q_of[f]] + k->q_offset[f];
    for (f = 0; f < c->m->rbd->nv; ++f) {
        c->rbd_v[f] = k->v_scale[f] * v[k->v_of[f]];
        c->rbd_a[f] = k->v_scale[f] * a[k->v_of[f]];
    }
}

/* Kernel backend: add the mechanism's ID(q, v, a) to the dynamic rows. */
static int add_kernel_residual(sim_ctx *c, const double *x, const double *xd, double *F)
{
    const emdyn_model *m = c->m;
    const emdyn_coupling *k = m->coupling;
    const int nq = k ? k->nq : m->rbd->nq, nv = m->rbd->nv;
    const double *q = x, *v = x + nq, *a = xd + nq;
    int i;
    double t0 = 0.0;
    if (c->hooks && c->hooks->measure_time) t0 = sim_now_seconds();
    if (k) {
        expand_coupled(c, q, v, a);
        q = c->rbd_q, v = c->rbd_v, a = c->rbd_a;
    }
    if (rbd_id(m->rbd, c->p, q, v, a, c->rbd_tau, c->rbd_work)) return 1;
    for (i = 0; i < nv; ++i) {
        if (k)
            F[nq + k->v_of[i]] += k->v_scale[i] * c->rbd_tau[i];
        else
            F[nq + i] += c->rbd_tau[i];
    }
    if (c->hooks && c->hooks->measure_time) c->hooks->model_seconds += sim_now_seconds() - t0;
    return 0;
}

/* Kernel backend: dID/dq, dID/dv + cj M into the dynamic rows of the Newton matrix. */
static int add_kernel_newton(sim_ctx *c, const double *x, const double *xd, double cj, double *J)
{
    const emdyn_model *m = c->m;
    const emdyn_coupling *k = m->coupling;
    const int n = m->nx, nq = m->rbd->nq, nv = m->rbd->nv;
    int r, col;
    double t0 = 0.0;
    if (c->hooks && c->hooks->measure_time) t0 = sim_now_seconds();
    if (k) {
        const int nqr = k->nq;
        expand_coupled(c, x, x + nqr, xd + nqr);
        if (rbd_id_derivatives(m->rbd, c->p, c->rbd_q, c->rbd_v, c->rbd_a, NULL, c->rbd_dq, nv, c->rbd_dv, nv,
                               c->rbd_M, nv, c->rbd_work))
            return 1;
        /* the chain rule through q_full = S q + offset, v_full = S v: S^T D S */
        for (col = 0; col < nq; ++col)
            for (r = 0; r < nv; ++r)
                J[(size_t)(nqr + k->v_of[r]) + (size_t)k->q_of[col] * (size_t)n] +=
                    k->v_scale[r] * k->q_scale[col] * c->rbd_dq[r + col * nv];
        for (col = 0; col < nv; ++col)
            for (r = 0; r < nv; ++r)
                J[(size_t)(nqr + k->v_of[r]) + (size_t)(nqr + k->v_of[col]) * (size_t)n] +=
                    k->v_scale[r] * k->v_scale[col] * (c->rbd_dv[r + col * nv] + cj * c->rbd_M[r + col * nv]);
        if (c->hooks && c->hooks->measure_time) c->hooks->model_seconds += sim_now_seconds() - t0;
        return 0;
    }
    if (rbd_id_derivatives(m->rbd, c->p, x, x + nq, xd + nq, NULL, c->rbd_dq, nv, c->rbd_dv, nv, c->rbd_M, nv,
                           c->rbd_work))
        return 1;
    for (col = 0; col < nq; ++col)
        for (r = 0; r < nv; ++r) J[(size_t)(nq + r) + (size_t)col * (size_t)n] += c->rbd_dq[r + col * nv];
    for (col = 0; col < nv; ++col)
        for (r = 0; r < nv; ++r)
            J[(size_t)(nq + r) + (size_t)(nq + col) * (size_t)n] +=
                c->rbd_dv[r + col * nv] + cj * c->rbd_M[r + col * nv];
    if (c->hooks && c->hooks->measure_time) c->hooks->model_seconds += sim_now_seconds() - t0;
    return 0;
}

int sim_cb_residual(void *user, double t, const double *x, const double *xd, double *F)
{
    sim_ctx *c = (sim_ctx *)user;
    eval_inputs(c, t, sim_input_side(c, t));
    if (sim_call(c, &c->m->residual, t, x, xd, NULL, F)) return 1;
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

int sim_cb_newton(void *user, double t, const double *x, const double *xd, double cj, double *J)
{
    sim_ctx *c = (sim_ctx *)user;
    if (newton_into(c, &c->m->newton, t, x, xd, cj, J)) return 1;
    return c->m->rbd ? add_kernel_newton(c, x, xd, cj, J) : 0;
}

int sim_cb_init_residual(void *user, double t, const double *x, const double *xd, double *F)
{
    sim_ctx *c = (sim_ctx *)user;
    eval_inputs(c, t, sim_input_side(c, t));
    if (sim_call(c, &c->m->init_residual, t, x, xd, NULL, F)) return 1;
    return c->m->rbd ? add_kernel_residual(c, x, xd, F) : 0;
}

int sim_cb_init_newton(void *user, double t, const double *x, const double *xd, double cj, double *J)
{
    sim_ctx *c = (sim_ctx *)user;
    if (newton_into(c, &c->m->init_newton, t, x, xd, cj, J)) return 1;
    return c->m->rbd ? add_kernel_newton(c, x, xd, cj, J) : 0;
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
    eval_inputs(c, t, sim_input_side(c, t));
    if (sparsity_is_dense(sp)) return sim_call(c, f, t, x, xd, &cj, J); /* column-major already */
    status = sim_call(c, f, t, x, xd, &cj, nz);
    if (status) return status;
    memset(J, 0, sizeof(double) * (size_t)(n * ncol));
    for (j = 0; j < ncol; ++j)
        for (k = colind[j]; k < colind[j + 1]; ++k)
            J[row[k] + j * n] = nz[k];
    return 0;
}

void sim_cb_segment(void *user, double t_begin, double t_end)
{
    sim_ctx *c = (sim_ctx *)user;
    int k;
    c->seg_begin = t_begin;
    c->seg_end = t_end;
    sim_clear_fixed_inputs(c);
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
        c->rbd_q = c->rbd_v = c->rbd_a = NULL;
        if (m->coupling) {
            c->rbd_q = arena_doubles(k, nq + 1);
            c->rbd_v = arena_doubles(k, nv + 1);
            c->rbd_a = arena_doubles(k, nv + 1);
        }
    }
    if (m->n_qblocks > 0) sim_ls_carve(c, k);
    c->mon_hist = arena_doubles(k, (size_t)(4 * m->n_monitor + 1));
    c->mon_x = arena_doubles(k, m->n_monitor > 0 ? (size_t)(6 * m->nx) : 1);
    c->mon_i = arena_doubles(k, (size_t)(m->n_monitor + 1));
    c->proj = arena_doubles(k, (size_t)(2 * m->n_dep * (m->n_dep + 1) + 1));
    c->rhs = arena_doubles(k, (size_t)(m->n_dep + 1));
    c->piv = arena_ints(k, (size_t)(m->n_dep + 1));
}

int sim_ctx_init(sim_ctx *c, const emdyn_model *m, const double *p, const emdyn_signal *const *inputs)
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
    if (m->n_output_groups > 0) {
        int g;
        for (g = 0; g < m->n_output_groups; ++g) work_size(&m->output_groups[g], &z.arg, &z.res, &z.iw, &z.w);
    } else {
        work_size(&m->outputs, &z.arg, &z.res, &z.iw, &z.w);
    }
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

void sim_ctx_free(sim_ctx *c)
{
    free(c->block);
    c->block = NULL;
}

int sim_outputs_at(sim_ctx *c, double t, int side, const double *x, const double *xd, double *y)
{
    const emdyn_model *m = c->m;
    int g;
    eval_inputs(c, t, side);
    if (m->n_output_groups == 0) return sim_call(c, &m->outputs, t, x, xd, NULL, y);
    for (g = 0; g < m->n_output_groups; ++g)
        if (sim_call(c, &m->output_groups[g], t, x, xd, NULL, y + m->output_group_start[g])) return 1;
    return 0;
}

int sim_output_group_at(sim_ctx *c, double t, int side, const double *x, const double *xd, int group, double *y)
{
    if (group < 0 || group >= c->m->n_output_groups) return sim_outputs_at(c, t, side, x, xd, y);
    eval_inputs(c, t, side);
    return sim_call(c, &c->m->output_groups[group], t, x, xd, NULL, y);
}

int emdyn_eval_outputs(const emdyn_model *m, const double *p, const emdyn_signal *const *inputs,
                       double t, int side, const double *x, const double *xd, double *y)
{
    sim_ctx c;
    int status = sim_ctx_init(&c, m, p, inputs);
    if (status == 0) status = sim_outputs_at(&c, t, side, x, xd, y);
    sim_ctx_free(&c);
    return status;
}
