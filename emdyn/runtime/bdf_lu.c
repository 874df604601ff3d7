/*
 * bdf_lu.c -- the integrator's dense LU with partial pivoting (bdf.h: bdf_lu_factor,
 * bdf_lu_solve), column-major and in place: the Newton matrix of bdf.c and the mixed
 * Jacobian of bdf_ic.c, unless the problem brings its own solver (lsetup, lsolve), and
 * callers' small systems.
 */
#include "bdf.h"

#include <math.h>
#include <stddef.h>

/* Dense LU with partial pivoting, column-major, in place.
 * Returns 0, or j+1 if the pivot of column j is exactly zero / non-finite. */
int bdf_lu_factor(int n, double *a, int *piv)
{
    int i, j, k, p;
    for (k = 0; k < n; k++) {
        double *ck = a + (size_t)k * n, amax = fabs(ck[k]), pivot;
        p = k;
        for (i = k + 1; i < n; i++)
            if (fabs(ck[i]) > amax) { amax = fabs(ck[i]); p = i; }
        piv[k] = p;
        if (amax == 0.0 || !isfinite(amax)) return k + 1;
        if (p != k)
            for (j = 0; j < n; j++) {
                double *cj = a + (size_t)j * n, t = cj[k];
                cj[k] = cj[p];
                cj[p] = t;
            }
        pivot = 1.0 / ck[k];
        ck[k] = pivot;
        for (i = k + 1; i < n; i++) ck[i] *= pivot;
        for (j = k + 1; j < n; j++) {
            double *cj = a + (size_t)j * n, akj = cj[k];
            if (akj == 0.0) continue;
            for (i = k + 1; i < n; i++) cj[i] -= ck[i] * akj;
        }
    }
    return 0;
}

/* Solve A z = b with the factors of bdf_lu_factor; b overwritten by z. */
void bdf_lu_solve(int n, const double *lu, const int *piv, double *b)
{
    int i, k;
    for (k = 0; k < n; k++) {
        int p = piv[k];
        if (p != k) { double t = b[k]; b[k] = b[p]; b[p] = t; }
    }
    /* L y = P b, unit diagonal, two columns a pass. One column a pass would start its
     * update one element later each time, so every vector load of b would straddle two
     * stores of the pass before and wait for them (store forwarding fails); this solve,
     * run in every Newton iteration, is a large share of a small model's cycles
     * (benchmarks/README.md, "Design measurements: Dense LU solve"). Pairs keep the loop's
     * start even. Same operations in the same order as column by column, so the same
     * numbers. */
    for (k = 0; k + 1 < n; k += 2) {
        const double *c0 = lu + (size_t)k * n, *c1 = c0 + n;
        const double b0 = b[k], b1 = b[k + 1] - c0[k + 1] * b0;
        b[k + 1] = b1;
        if (b0 == 0.0 && b1 == 0.0) continue;
        for (i = k + 2; i < n; i++) b[i] = (b[i] - c0[i] * b0) - c1[i] * b1;
    }
    /* U z = y (the diagonal holds 1/u_kk), also two columns a pass: half the passes
     * over b, each a chain of loads and stores the next one waits for. */
    for (k = n - 1; k >= 1; k -= 2) {
        const double *c0 = lu + (size_t)k * n, *c1 = c0 - n;
        const double b0 = b[k] * c0[k], b1 = (b[k - 1] - c0[k - 1] * b0) * c1[k - 1];
        b[k] = b0;
        b[k - 1] = b1;
        if (b0 == 0.0 && b1 == 0.0) continue;
        for (i = 0; i < k - 1; i++) b[i] = (b[i] - c0[i] * b0) - c1[i] * b1;
    }
    if (k == 0) b[0] *= lu[0];
}
