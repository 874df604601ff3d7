/*
 * main_args.h -- the command-line numbers of the standalone programs (main.c,
 * hil_main.c): each a finite number > 0, or the program stops with status 2 and its usage.
 */
#ifndef EMDYN_MAIN_ARGS_H
#define EMDYN_MAIN_ARGS_H

#include <math.h>
#include <stdio.h>
#include <stdlib.h>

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

#endif /* EMDYN_MAIN_ARGS_H */
