/*
 * advance_driver.c -- the sampled PID loop of bench_closed_loop.py in C: robot3's three
 * joints driven by emdyn_plant_advance (simulate.h; all allocation once, before the loop)
 * one sample at a time, as embedded or hardware-in-the-loop code would, with each
 * sample's wall time measured.
 *
 *   ./advance_driver <period [s]> <t_end [s]> <rtol> <atol>
 *
 * Prints one line: "samples steps total_s median_us p99_us max_us q1 q2 q3" (the joint angles at
 * t_end). The controller is bench_closed_loop.py's (and the README's): the same gains,
 * the same target, the integral updated with the error at the sample.
 */
#define _POSIX_C_SOURCE 199309L /* clock_gettime under -std=c99 */
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "simulate.h"
#include "standalone.h"

extern const emdyn_model emdyn_robot3_model;

#define KP 100.0 /* V/rad */
#define KI 200.0 /* V/(rad s) */
#define KD 10.0  /* V s/rad */
static const double TARGET[3] = {0.3, -0.2, 0.1}; /* rad */

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static int by_value(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int main(int argc, char **argv)
{
    const char *usage = "<period> <t_end> <rtol> <atol>";
    const emdyn_model *m = &emdyn_robot3_model;
    double period = emdyn_positive_arg(argc, argv, 1, 1e-3, usage);
    double t_end = emdyn_positive_arg(argc, argv, 2, 1.0, usage);
    double rtol = emdyn_rtol_arg(argc, argv, 3, 1e-6, usage);
    double atol_value = emdyn_positive_arg(argc, argv, 4, 1e-8, usage);
    long n = (long)ceil(t_end / period - EMDYN_GRID_SLACK), k, steps = 0;
    double x[16], xd[16], atol[16], u[3], integral[3] = {0.0, 0.0, 0.0}, *wall, t0, total;
    char msg[512];
    bdf_options opt;
    bdf_stats stats;
    int i;
    emdyn_plant *plant;
    if (m->nx > 16 || m->nu != 3) return 1;
    wall = (double *)malloc(sizeof(double) * (size_t)n);
    plant = emdyn_plant_new(m);
    if (!wall || !plant) return 1;
    emdyn_nominal_start(m, rtol, atol_value, x, xd, atol, &opt);
    opt.order_wait = 1; /* a restart every sample: bdf.h, "Order selection" */
    t0 = now();
    for (k = 0; k < n; ++k) {
        double t = (double)k * period, t_next = k + 1 < n ? (double)(k + 1) * period : t_end, started = now();
        for (i = 0; i < 3; ++i) { /* states: q1..q3, qd1..qd3, currents */
            double error = TARGET[i] - x[i];
            integral[i] += period * error;
            u[i] = KP * error + KI * integral[i] - KD * x[3 + i];
        }
        if (emdyn_plant_advance(plant, NULL, &opt, t, t_next, u, x, xd, NULL, &stats, msg, (int)sizeof msg)
            != BDF_SUCCESS) {
            fprintf(stderr, "sample %ld: %s\n", k + 1, msg);
            return 1;
        }
        steps += stats.steps;
        wall[k] = now() - started;
    }
    total = now() - t0;
    qsort(wall, (size_t)n, sizeof(double), by_value);
    printf("%ld %ld %.9g %.6g %.6g %.6g %.17g %.17g %.17g\n", n, steps, total, 1e6 * wall[n / 2],
           1e6 * wall[(n * 99) / 100], 1e6 * wall[n - 1], x[0], x[1], x[2]);
    free(wall);
    emdyn_plant_free(plant);
    return 0;
}
