/*
 * sim_impl.h -- private to the files that drive a generated model with the integrator,
 * not an API (simulate.h is): the simulation context they share and the functions one
 * of them calls in another.
 *   model_eval.c    the model evaluated for the integrator: its callbacks, the driver
 *                   inputs, the CasADi calls, the kernel backend's terms, the context's
 *                   work space; emdyn_eval_outputs
 *   loop_monitor.c  the closed-loop singularity monitor
 *   schur.c         the structured Newton solve (emdyn_model.qblock)
 *   plant.c         the plant (emdyn_plant_*) and emdyn_advance
 *   simulate.c      one run (emdyn_simulate_ex), its outputs and their projection,
 *                   SIGINT and the progress report
 */
#ifndef EMDYN_SIM_IMPL_H
#define EMDYN_SIM_IMPL_H

#include "arena.h"
#include "simulate.h"

#include <stddef.h>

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
    double *rbd_q, *rbd_v, *rbd_a;   /* coupled models: the full coordinates (else NULL) */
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
    double wall_start;  /* [s] sim_now_seconds() when the run began (progress_after) */
    int bad_input;      /* the last input found non-finite (-1: none), at bad_input_t: a */
    double bad_input_t; /* failed run names it, as the residual failure alone would not */
    double bad_input_value;
    void *block;        /* every buffer above, one allocation (sim_ctx_init) */
    size_t block_size;  /* [bytes] */
} sim_ctx;

/* The side the inputs are evaluated from at t in the segment: toward its interior, so
 * every point of [seg_begin, seg_end] sees the one smooth branch of every input (the
 * right limit at seg_begin, the left at seg_end). A step inside an expression is taken
 * at t shifted by 2^-32 max(|t|, 1 s) toward that side (signals.c). The first steps
 * after a restart can be shorter than that shift (it grows with |t|): with side -1
 * everywhere past seg_begin they would see the input from before its jump
 * (benchmarks/README.md, "Design measurements: Input side after a restart"). */
static inline int sim_input_side(const sim_ctx *c, double t)
{
    return t - c->seg_begin <= c->seg_end - t ? 1 : -1;
}

/* Work space of outputs_pass (simulate.c) from a caller that allocates once. */
typedef struct {
    double *xs;
    double *bdf_d;
    int *bdf_i;
} outputs_scratch;

/* ---- model_eval.c ---- */

/* [s] a monotonic clock: POSIX's, or C99's clock() with EMDYN_NO_POSIX. */
EMDYN_INTERNAL double sim_now_seconds(void);
/* Sets the context up with its buffers in one zeroed block; returns 0 or BDF_NO_MEMORY
 * (c->block is then NULL: sim_ctx_free is still safe). */
EMDYN_INTERNAL int sim_ctx_init(sim_ctx *c, const emdyn_model *m, const double *p,
                                const emdyn_signal *const *inputs);
EMDYN_INTERNAL void sim_ctx_free(sim_ctx *c);
/* CasADi function f at (t, x, xd, the context's p and u, cj or 0) into out. */
EMDYN_INTERNAL int sim_call(sim_ctx *c, const emdyn_function *f, double t, const double *x, const double *xd,
                            const double *cj, double *out);
/* Forget the per-segment constants (outside bdf_solve, inputs are evaluated as asked). */
EMDYN_INTERNAL void sim_clear_fixed_inputs(sim_ctx *c);
/* The outputs y at (t, x, xd), the inputs taken from side. */
EMDYN_INTERNAL int sim_outputs_at(sim_ctx *c, double t, int side, const double *x, const double *xd, double *y);
/* One group's outputs (emdyn_model.output_groups) into y; group < 0 or a model without
 * groups: all outputs (sim_outputs_at). */
EMDYN_INTERNAL int sim_output_group_at(sim_ctx *c, double t, int side, const double *x, const double *xd, int group,
                                       double *y);
/* The bdf_problem callbacks (user: the context). */
EMDYN_INTERNAL int sim_cb_residual(void *user, double t, const double *x, const double *xd, double *F);
EMDYN_INTERNAL int sim_cb_newton(void *user, double t, const double *x, const double *xd, double cj, double *J);
EMDYN_INTERNAL int sim_cb_init_residual(void *user, double t, const double *x, const double *xd, double *F);
EMDYN_INTERNAL int sim_cb_init_newton(void *user, double t, const double *x, const double *xd, double cj,
                                      double *J);
EMDYN_INTERNAL void sim_cb_segment(void *user, double t_begin, double t_end);

/* ---- loop_monitor.c ---- */

/* After an accepted step of a model with loops: 1 (a message in msg) when a loop went
 * singular, at the step or between the last steps (then c->t_stop is that time). */
EMDYN_INTERNAL int sim_loop_monitor(void *user, double t, const double *x, const double *xd, char *msg,
                                    int msg_len);

/* ---- schur.c ---- */

/* bdf_problem.lsetup and lsolve for models with q blocks (user: the context), and the
 * layout of their work space in the context's block. */
EMDYN_INTERNAL int sim_ls_setup(void *user, double *J);
EMDYN_INTERNAL void sim_ls_solve(void *user, double *x);
EMDYN_INTERNAL void sim_ls_carve(sim_ctx *c, arena *k);

/* ---- simulate.c ---- */

/* One run in the context c (set up by sim_ctx_init, or an emdyn_plant's): emdyn_simulate_ex's
 * work after the allocation. xd_out must be given when y_out is; bdf_d, bdf_i (the
 * integrator's work space) and scratch may be NULL: then they are allocated. */
EMDYN_INTERNAL int sim_run_in(sim_ctx *c, const bdf_options *opt, double t0, double *x, double *xd, int n_out,
                              const double *t_out, double *x_out, double *xd_out, double *y_out, int *n_done,
                              bdf_stats *stats, char *msg, int msg_len, emdyn_hooks *hooks, double *bdf_d,
                              int *bdf_i, const outputs_scratch *scratch);

#endif /* EMDYN_SIM_IMPL_H */
