/*
 * loop_monitor.c -- the closed-loop singularity monitor (sim_impl.h): after every
 * accepted step of a model with loops, the ratio det(J J^T)/det(J0 J0^T) of each cut
 * joint's constraint Jacobian, and a stop where one goes to zero (a dead point or
 * change point of the mechanism, past which the motion is not unique).
 */
#include "sim_impl.h"

#include <stdio.h>
#include <string.h>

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
    if (sim_call(c, &c->m->monitor, ts, xi, xdi, NULL, c->mon_i)) return 1;
    *r = c->mon_i[k];
    return 0;
}

/* Stop at a loop singularity. The ratio r = det(J J^T)/det(J0 J0^T) of a cut joint's
 * constraint Jacobian J goes to zero like (t - t*)^2 where J loses rank. BDF steps
 * usually straddle t* (a mechanism can pass a change point on the wrong branch without
 * any Newton trouble), so besides r < threshold at a step, a local minimum of r over
 * three accepted steps is located by successive parabolas through the ratio at states
 * interpolated between the steps: a value below the threshold there is a crossing.
 * The vertex of the first parabola alone is not enough: r is a parabola only to
 * O((t - t*)^3), so over long steps the vertex can read the minimum orders of magnitude
 * too high and miss the crossing (benchmarks/README.md, "Design measurements: Loop
 * singularity monitor"). */
int sim_loop_monitor(void *user, double t, const double *x, const double *xd, char *msg, int msg_len)
{
    sim_ctx *c = (sim_ctx *)user;
    const double thr = c->m->monitor_threshold;
    const int n = c->m->nx;
    int k;
    if (sim_call(c, &c->m->monitor, t, x, xd, NULL, c->mon)) return 0;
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
