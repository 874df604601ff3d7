/*
 * standalone.h -- what the programs without Python (programs/main.c, programs/hil_main.c,
 * benchmarks/advance_driver.c) share: their command-line numbers, each a finite number
 * > 0 (rtol also < 1) or the program stops with status 2 and its usage, as it does on
 * surplus arguments, and the spec's nominal start with simulate()'s options.
 */
#ifndef EMDYN_STANDALONE_H
#define EMDYN_STANDALONE_H

#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "simulate.h"

/* argv[k] as a finite number > 0, or fallback when there are fewer arguments. */
static double emdyn_positive_arg(int argc, char **argv, int k, double fallback, const char *usage)
{
    char *end;
    double v;
    if (argc <= k) return fallback;
    v = strtod(argv[k], &end);
    if (end == argv[k] || *end != '\0' || !(v > 0.0) || !isfinite(v)) {
        fprintf(stderr, "argument %d ('%s') is not a finite number > 0; usage: %s %s\n", k, argv[k], argv[0], usage);
        exit(2);
    }
    return v;
}

/* argv[k] as a relative tolerance in (0, 1), or fallback when there are fewer
 * arguments: rtol >= 1 is always a slip (main.c's "t_end dt" given to hil_main.c). */
static double emdyn_rtol_arg(int argc, char **argv, int k, double fallback, const char *usage)
{
    double v = emdyn_positive_arg(argc, argv, k, fallback, usage);
    if (!(v < 1.0)) {
        fprintf(stderr, "argument %d ('%s') is rtol, which must be < 1; usage: %s %s\n", k, argv[k], argv[0], usage);
        exit(2);
    }
    return v;
}

/* Stops with status 2 and the usage when more than max_args arguments are given (a
 * surplus one was meant for another program, or a value went to the wrong place). */
static void emdyn_arg_count(int argc, char **argv, int max_args, const char *usage)
{
    if (argc - 1 > max_args) {
        fprintf(stderr, "%d arguments, at most %d; usage: %s %s\n", argc - 1, max_args, argv[0], usage);
        exit(2);
    }
}

/* x, xd: the spec's start (nx each); atol: nx entries of atol_value; opt: the defaults with
 * rtol, atol and, for closed loops, simulate()'s closure tolerance. */
static void emdyn_nominal_start(const emdyn_model *m, double rtol, double atol_value, double *x, double *xd,
                                double *atol, bdf_options *opt)
{
    int i;
    for (i = 0; i < m->nx; ++i) {
        x[i] = m->x0[i];
        xd[i] = m->xd0[i];
        atol[i] = atol_value;
    }
    bdf_default_options(opt);
    opt->rtol = rtol;
    opt->atol = atol;
    if (m->n_dep > 0) opt->constraint_tol = EMDYN_DEFAULT_CONSTRAINT_TOL;
}

#endif /* EMDYN_STANDALONE_H */
