/*
 * main.c -- standalone simulator of one generated model, no Python.
 *
 * Build (from a source checkout; EMDYN_MODEL names the generated descriptor) with the
 * runtime, every .c file directly in emdyn/runtime (the pattern ?*.c matches what *.c
 * would; a slash followed by a star would open a comment inside this one):
 *
 *   cc -O2 -std=c99 -Iemdyn/runtime -DEMDYN_MODEL=emdyn_robot3_model \
 *      generated/robot3/robot3_*.c emdyn/runtime/?*.c emdyn/runtime/programs/main.c \
 *      -lm -o robot3
 *
 *   ./robot3 [t_end=3] [dt=t_end/1000] [rtol=1e-6] [atol=1e-8] > robot3.csv
 *
 * Uses the spec's nominal parameters, inputs and initial state, and writes the same
 * CSV as emdyn's Result.to_csv(): header "t,<outputs>", one row per output time,
 * %.17g. Exit status 0 on success; on failure the rows computed so far are written,
 * the integrator's message goes to stderr and the status is 1. Arguments that are no
 * finite positive numbers, or more than EMDYN_MAX_OUTPUT_TIMES output intervals, are
 * refused (status 2).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "simulate.h"
#include "standalone.h"

#ifndef EMDYN_MODEL
#error "define EMDYN_MODEL as the generated descriptor, e.g. -DEMDYN_MODEL=emdyn_robot3_model"
#endif

extern const emdyn_model EMDYN_MODEL;

#define DEFAULT_T_END 3.0
#define DEFAULT_N_OUT 1000
#define DEFAULT_RTOL 1e-6
#define DEFAULT_ATOL 1e-8
#define MSG_LEN 1024
#define USAGE "[t_end] [dt] [rtol] [atol]"

int main(int argc, char **argv)
{
    const emdyn_model *m = &EMDYN_MODEL;
    double t_end, dt, rtol, atol_value;
    int n_out, k, i, n_done = 0, status;
    double rows, *t_out, *x_out, *y_out, *x, *xd, *atol;
    bdf_options opt;
    bdf_stats stats;
    char msg[MSG_LEN];

    emdyn_arg_count(argc, argv, 4, USAGE);
    t_end = emdyn_positive_arg(argc, argv, 1, DEFAULT_T_END, USAGE);
    dt = emdyn_positive_arg(argc, argv, 2, t_end / DEFAULT_N_OUT, USAGE);
    rtol = emdyn_rtol_arg(argc, argv, 3, DEFAULT_RTOL, USAGE);
    atol_value = emdyn_positive_arg(argc, argv, 4, DEFAULT_ATOL, USAGE);

    if (!(dt > 0.0)) { /* (the default t_end / 1000 can underflow) */
        fprintf(stderr, "dt = t_end / %d = %g is no step; give dt\n", DEFAULT_N_OUT, dt);
        return 2;
    }
    /* in double first: t_end / dt can exceed any int */
    rows = ceil(t_end / dt - EMDYN_GRID_SLACK);
    if (!(rows <= EMDYN_MAX_OUTPUT_TIMES)) {
        fprintf(stderr, "t_end / dt = %g output intervals; at most %d (give a larger dt)\n", rows,
                EMDYN_MAX_OUTPUT_TIMES);
        return 2;
    }
    if (t_end > m->breakpoint_horizon)
        fprintf(stderr, "warning: input breakpoints are listed up to %g s only; restarts past it are missed\n",
                m->breakpoint_horizon);
    /* the grid of emdyn.sim.options.output_grid, from the same expressions */
    n_out = (rows > 1.0 ? (int)rows : 1) + 1;
    t_out = (double *)malloc(sizeof(double) * (size_t)n_out);
    x_out = (double *)malloc(sizeof(double) * (size_t)n_out * (size_t)m->nx);
    y_out = (double *)malloc(sizeof(double) * (size_t)n_out * (size_t)m->ny);
    x = (double *)malloc(sizeof(double) * (size_t)m->nx);
    xd = (double *)malloc(sizeof(double) * (size_t)m->nx);
    atol = (double *)malloc(sizeof(double) * (size_t)m->nx);
    if (!t_out || !x_out || !y_out || !x || !xd || !atol) {
        fprintf(stderr, "out of memory for %d output rows\n", n_out);
        status = BDF_NO_MEMORY;
        goto done;
    }
    for (k = 0; k < n_out; ++k) t_out[k] = k * dt;
    t_out[n_out - 1] = t_end;
    emdyn_nominal_start(m, rtol, atol_value, x, xd, atol, &opt);
    opt.tstops = m->breakpoints;
    opt.n_tstops = m->n_breakpoints;
    status = emdyn_simulate(m, NULL, NULL, &opt, 0.0, x, xd, n_out, t_out, x_out, NULL, y_out, &n_done, &stats,
                            msg, MSG_LEN);
    printf("t");
    for (i = 0; i < m->ny; ++i) printf(",%s", m->output_names[i]);
    printf("\n");
    for (k = 0; k < n_done; ++k) {
        printf("%.17g", t_out[k]);
        for (i = 0; i < m->ny; ++i) printf(",%.17g", y_out[(size_t)k * (size_t)m->ny + (size_t)i]);
        printf("\n");
    }
    if (status != BDF_SUCCESS) fprintf(stderr, "%s: %s: %s\n", m->name, bdf_status_name(status), msg);
done:
    free(t_out);
    free(x_out);
    free(y_out);
    free(x);
    free(xd);
    free(atol);
    return status == BDF_SUCCESS ? 0 : 1;
}
