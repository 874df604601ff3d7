/*
 * schur.c -- the structured Newton solve (emdyn_model.qblock; sim_impl.h). The
 * kinematic rows q' - G(q) v couple each joint's q only with its own q and v, so the q
 * unknowns are eliminated joint block by joint block (each block's J_qq factored,
 * Z = J_qq^-1 J_qv) and only the Schur complement S = J_rr - J_rq Z of the other
 * nx - nq unknowns is factored densely; a matrix without that structure falls back to
 * the dense LU.
 */
#include "sim_impl.h"

#include <stddef.h>

#define QBLOCK_MAX 7 /* a free joint's q */

/* Column-major n x n matrix entry. */
#define AT(A, n, i, j) ((A)[(size_t)(i) + (size_t)(j) * (size_t)(n)])

int sim_ls_setup(void *user, double *J)
{
    sim_ctx *c = (sim_ctx *)user;
    const emdyn_model *m = c->m;
    const int n = m->nx, nq = m->nq, nr = n - nq;
    int b, i, j, k;
    double *blk = c->ls_block, *Z = c->ls_Z;
    /* the kinematic rows must couple a joint's q only with its own q and v; if they do
     * not (they always should), fall back to the dense LU rather than fail */
    c->ls_dense = 0;
    for (b = 0; b < m->n_qblocks && !c->ls_dense; ++b) {
        const int q0 = m->qblock[4 * b], nqb = m->qblock[4 * b + 1];
        const int v0 = m->qblock[4 * b + 2], nvb = m->qblock[4 * b + 3];
        for (i = q0; i < q0 + nqb && !c->ls_dense; ++i)
            for (j = 0; j < n; ++j) {
                int inside = (j >= q0 && j < q0 + nqb) || (j >= v0 && j < v0 + nvb);
                if (!inside && AT(J, n, i, j) != 0.0) {
                    c->ls_dense = 1;
                    break;
                }
            }
    }
    if (c->ls_dense) {
        c->ls_J = J;
        return bdf_lu_factor(n, J, c->ls_piv) ? 1 : 0;
    }
    /* per block: factor J_qq, Z_b = J_qq^-1 J_qv (nqb x nvb), kept block after block */
    for (b = 0, k = 0; b < m->n_qblocks; ++b) {
        const int q0 = m->qblock[4 * b], nqb = m->qblock[4 * b + 1];
        const int v0 = m->qblock[4 * b + 2], nvb = m->qblock[4 * b + 3];
        double *A = blk + QBLOCK_MAX * QBLOCK_MAX * b, *Zb = Z + k;
        for (j = 0; j < nqb; ++j)
            for (i = 0; i < nqb; ++i) A[i + j * nqb] = AT(J, n, q0 + i, q0 + j);
        if (bdf_lu_factor(nqb, A, c->ls_bpiv + QBLOCK_MAX * b)) return 1;
        for (j = 0; j < nvb; ++j) {
            for (i = 0; i < nqb; ++i) Zb[i + j * nqb] = AT(J, n, q0 + i, v0 + j);
            bdf_lu_solve(nqb, A, c->ls_bpiv + QBLOCK_MAX * b, Zb + j * nqb);
        }
        k += nqb * nvb;
    }
    /* S = J_rr - J_rq Z, rows and columns of the rest (x[nq..]) */
    for (j = 0; j < nr; ++j)
        for (i = 0; i < nr; ++i) AT(c->ls_S, nr, i, j) = AT(J, n, nq + i, nq + j);
    for (j = 0; j < nq; ++j)
        for (i = 0; i < nr; ++i) AT(c->ls_Jrq, nr, i, j) = AT(J, n, nq + i, j);
    for (b = 0, k = 0; b < m->n_qblocks; ++b) {
        const int q0 = m->qblock[4 * b], nqb = m->qblock[4 * b + 1];
        const int v0 = m->qblock[4 * b + 2], nvb = m->qblock[4 * b + 3];
        const double *Zb = Z + k;
        int a, r;
        for (j = 0; j < nvb; ++j)
            for (a = 0; a < nqb; ++a) {
                double z = Zb[a + j * nqb];
                const double *col = c->ls_Jrq + (size_t)(q0 + a) * (size_t)nr;
                double *s = c->ls_S + (size_t)(v0 + j - nq) * (size_t)nr;
                if (z == 0.0) continue;
                for (r = 0; r < nr; ++r) s[r] -= col[r] * z;
            }
        k += nqb * nvb;
    }
    return bdf_lu_factor(nr, c->ls_S, c->ls_piv) ? 1 : 0;
}

void sim_ls_solve(void *user, double *x)
{
    sim_ctx *c = (sim_ctx *)user;
    const emdyn_model *m = c->m;
    const int n = m->nx, nq = m->nq, nr = n - nq;
    double *y = c->ls_y, *xr = x + nq;
    int b, i, j, k;
    if (c->ls_dense) {
        bdf_lu_solve(n, c->ls_J, c->ls_piv, x);
        return;
    }
    /* y = J_qq^-1 b_q block by block */
    for (b = 0; b < m->n_qblocks; ++b) {
        const int q0 = m->qblock[4 * b], nqb = m->qblock[4 * b + 1];
        for (i = 0; i < nqb; ++i) y[q0 + i] = x[q0 + i];
        bdf_lu_solve(nqb, c->ls_block + QBLOCK_MAX * QBLOCK_MAX * b, c->ls_bpiv + QBLOCK_MAX * b, y + q0);
    }
    /* S x_r = b_r - J_rq y */
    for (j = 0; j < nq; ++j) {
        const double yj = y[j], *col = c->ls_Jrq + (size_t)j * (size_t)nr;
        if (yj == 0.0) continue;
        for (i = 0; i < nr; ++i) xr[i] -= col[i] * yj;
    }
    bdf_lu_solve(nr, c->ls_S, c->ls_piv, xr);
    /* x_q = y - Z x_v */
    for (b = 0, k = 0; b < m->n_qblocks; ++b) {
        const int q0 = m->qblock[4 * b], nqb = m->qblock[4 * b + 1];
        const int v0 = m->qblock[4 * b + 2], nvb = m->qblock[4 * b + 3];
        const double *Zb = c->ls_Z + k;
        for (i = 0; i < nqb; ++i) {
            double s = y[q0 + i];
            for (j = 0; j < nvb; ++j) s -= Zb[i + j * nqb] * x[v0 + j];
            x[q0 + i] = s;
        }
        k += nqb * nvb;
    }
}

void sim_ls_carve(sim_ctx *c, arena *k)
{
    const emdyn_model *m = c->m;
    const size_t n = (size_t)m->nx, nq = (size_t)m->nq, nr = n - nq, nb = (size_t)m->n_qblocks;
    size_t nz = 0, b;
    for (b = 0; b < nb; ++b) nz += (size_t)(m->qblock[4 * b + 1] * m->qblock[4 * b + 3]);
    c->ls_block = arena_doubles(k, nb * QBLOCK_MAX * QBLOCK_MAX + 1);
    c->ls_Z = arena_doubles(k, nz + 1);
    c->ls_Jrq = arena_doubles(k, nr * nq + 1);
    c->ls_S = arena_doubles(k, nr * nr + 1);
    c->ls_y = arena_doubles(k, nq + 1);
    c->ls_piv = arena_ints(k, n + 1); /* n: the dense fallback uses it too */
    c->ls_bpiv = arena_ints(k, nb * QBLOCK_MAX + 1);
}
