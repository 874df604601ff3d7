/*
 * plant.c -- the plant (simulate.h: emdyn_plant_new, emdyn_plant_advance,
 * emdyn_plant_free), emdyn_advance without allocation for real-time loops, and
 * emdyn_advance itself: one sample interval with the inputs held, in a plant of its own.
 */
#include "sim_impl.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

struct emdyn_plant {
    const emdyn_model *m;
    sim_ctx ctx;            /* as sim_ctx_init left it: each advance runs in a copy, its block zeroed */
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
    if (sim_ctx_init(&w->ctx, m, NULL, w->inputs)) {
        emdyn_plant_free(w);
        return NULL;
    }
    return w;
}

void emdyn_plant_free(emdyn_plant *plant)
{
    if (!plant) return;
    sim_ctx_free(&plant->ctx);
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
    memset(c.block, 0, c.block_size); /* as sim_ctx_init's calloc left it: the numbers of a fresh run */
    c.p = p ? p : m->p_default;
    o = *opt;
    o.tstops = NULL;
    o.n_tstops = 0;
    if (stats) memset(stats, 0, sizeof *stats);
    status = sim_run_in(&c, &o, t, x, xd, 1, &t_next, plant->x_out, plant->xd_out, y, &n_done, stats, msg, msg_len,
                        NULL, plant->bdf_d, plant->bdf_i, &plant->scratch);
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
