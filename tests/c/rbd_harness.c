/*
 * rbd_harness.c -- timing loops and an ABI probe for the rigid-body kernel
 * (emdyn/runtime/rbd.c), driven through ctypes by tests/test_rbd.py and
 * benchmarks/bench_rbd.py.  Timing in C so that no Python call overhead enters
 * the per-evaluation times.
 */
#define _POSIX_C_SOURCE 199309L
#include <stddef.h>
#include <time.h>

#include "rbd.h"

enum { H_ID = 0, H_MASS = 1, H_DERIV = 2, H_KIN_JAC = 3 };

size_t rbd_harness_sizeof_model(void)
{
    return sizeof(rbd_model);
}

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* Seconds for `reps` evaluations of function `which`; `out` must hold
 * nv + nv*nq + 2 nv*nv + nq*nq + nq*nv doubles (sizes of at least 1).  The
 * accumulated checksum keeps the compiler from dropping the calls. */
double rbd_harness_time(const rbd_model *m, const double *p, const double *q, const double *v,
                        const double *a, int which, long reps, double *work, double *out,
                        double *checksum)
{
    int nv = m->nv > 0 ? m->nv : 1, nq = m->nq > 0 ? m->nq : 1;
    double *tau = out, *dq = out + nv, *dv = dq + (size_t)nv * (size_t)nq, *M = dv + (size_t)nv * (size_t)nv;
    double t0, sum = 0.0;
    long k;
    t0 = now();
    for (k = 0; k < reps; k++) {
        switch (which) {
        case H_ID:
            rbd_id(m, p, q, v, a, tau, work);
            break;
        case H_MASS:
            rbd_mass_matrix(m, p, q, M, nv, work);
            break;
        case H_DERIV:
            rbd_id_derivatives(m, p, q, v, a, tau, dq, nv, dv, nv, M, nv, work);
            break;
        default:
            rbd_kinematics_jacobian(m, q, v, dq, nq, dq + (size_t)nq * (size_t)nq, nq);
            break;
        }
        sum += out[k % nv];
    }
    *checksum = sum;
    return now() - t0;
}
