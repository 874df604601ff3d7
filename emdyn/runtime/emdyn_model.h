/*
 * emdyn_model.h -- what a generated model exposes to the runtime.
 *
 * A generated model is CasADi C code for three functions of (t, x, xd, p, u):
 *   residual -> F (nx)          the DAE F(t, x, xd, p, u) = 0
 *   newton   -> J (nx x nx)     dF/dx + cj dF/dxd (extra input cj), CasADi sparse
 *   outputs  -> y (ny)          named signals
 * (closed loops add the initialisation, monitor and projection functions below) plus
 * a descriptor (emdyn_model) with sizes, names, defaults and the spec's own input
 * signals, emitted beside it by emdyn.codegen.
 *
 * C99. The typedefs below match CasADi's generated interface with
 * casadi_real = double and casadi_int = long long int.
 */
#ifndef EMDYN_MODEL_H
#define EMDYN_MODEL_H

#include "rbd.h"
#include "signals.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef long long int emdyn_int;

typedef int (*emdyn_eval_fn)(const double **arg, double **res, emdyn_int *iw, double *w, int mem);
typedef int (*emdyn_work_fn)(emdyn_int *sz_arg, emdyn_int *sz_res, emdyn_int *sz_iw, emdyn_int *sz_w);
typedef const emdyn_int *(*emdyn_sparsity_fn)(emdyn_int i);

/* Kernel backend with mimic joints: rbd.c sees one coordinate per moving joint (the
 * "full" ones, rbd->nq and rbd->nv of them); the model's own q and v (nq, nv) map onto
 * them as q_full[f] = q_scale[f] q[q_of[f]] + q_offset[f] and v_full[f] = v_scale[f]
 * v[v_of[f]], so ID and its derivatives come back by the chain rule:
 * tau[v_of[f]] += v_scale[f] tau_full[f], and likewise for each matrix entry. */
typedef struct {
    int nq, nv;                 /* the model's coordinates */
    const int *q_of;            /* rbd->nq */
    const double *q_scale;      /* rbd->nq */
    const double *q_offset;     /* rbd->nq */
    const int *v_of;            /* rbd->nv */
    const double *v_scale;      /* rbd->nv */
} emdyn_coupling;

/* One CasADi-generated function: evaluation, work sizes, output sparsity. */
typedef struct {
    emdyn_eval_fn eval;
    emdyn_work_fn work;
    emdyn_sparsity_fn sparsity_out;
} emdyn_function;

typedef struct {
    const char *name;          /* spec name */
    int nx, np, nu, ny;
    emdyn_function residual, newton, outputs;
    const char *const *state_names;   /* nx */
    const char *const *output_names;  /* ny */
    const char *const *param_names;   /* np */
    const char *const *input_names;   /* nu */
    const double *p_default;          /* np nominal parameters */
    const double *x0;                 /* nx initial state of the spec */
    const double *xd0;                /* nx initial guess of its derivative (the runtime's
                                         consistent initialisation solves for it) */
    const int *algebraic;             /* nx flags */
    const int *error_mask;            /* nx flags */
    const emdyn_signal *const *inputs;/* nu: the spec's input signals */
    int n_breakpoints;                /* the spec inputs' discontinuity times in */
    const double *breakpoints;        /* (0, breakpoint_horizon] */
    double breakpoint_horizon;        /* [s]; past it periodic jumps are not listed */
    /* Closed loops (all zero / copies of residual and newton without loops): */
    emdyn_function init_residual, init_newton;  /* used by the consistent initialisation */
    emdyn_function monitor;           /* -> n_monitor loop-singularity ratios (eval may be NULL) */
    int n_monitor;
    const char *const *monitor_names; /* the cut joint of each ratio */
    double monitor_threshold;         /* a ratio below it stops the run (dead point) */
    const int *index2;                /* nx flags: loop multipliers (index-2 variables) */
    const int *constraint_rows;       /* nx flags: residual rows Phi = 0 and J_c v = 0 */
    /* Output projection: interpolated output states are put back on Phi = 0 and
     * J_c v = 0 by moving the n_dep dependent coordinates.  project(x, p) ->
     * (Phi (n_dep), dPhi/dq_dep (n_dep x n_dep), J_c v (n_dep), J_c[:, dep_v]). */
    emdyn_function project;
    int n_dep;
    const int *dep_q;                 /* indices into x */
    const int *dep_v;                 /* indices into x */
    /* Kernel backend (NULL: everything is in the CasADi functions).  residual and newton
     * then leave out the mechanism's ID(q, v, a) = rows nq..nq+nv-1 with a = xd[nq..],
     * which the runtime adds from rbd.c, with dID/dq, dID/dv + cj M in the Newton matrix. */
    const rbd_model *rbd;
    const emdyn_coupling *coupling;   /* NULL: rbd's coordinates are the model's */
    /* Outputs by group (a loop-free model): output_groups[g] writes the outputs
     * output_group_start[g] .. output_group_start[g + 1] - 1, so one signal can be read
     * without evaluating the others; `outputs` is then unused (eval NULL). 0 groups:
     * `outputs` writes all ny. */
    int n_output_groups;
    const emdyn_function *output_groups;   /* n_output_groups */
    const int *output_group_start;         /* n_output_groups + 1 */
    /* Structured Newton solve (n_qblocks = 0: dense LU).  Rows 0..nq-1 of F are the
     * kinematic rows q' - G(q) v; each joint's block couples only its own q and v:
     * qblock[4k..4k+3] = q start, q size, v start, v size of joint k (indices into x).
     * The runtime eliminates q block by block and factors the (nx - nq) Schur
     * complement, whose LU work is a fraction of the whole matrix's for a large tree
     * (benchmarks/README.md, "Design measurements: Structured Newton solve"). */
    int nq, n_qblocks;
    const int *qblock;
} emdyn_model;

#ifdef __cplusplus
}
#endif

#endif /* EMDYN_MODEL_H */
