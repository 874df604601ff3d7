/*
 * rbd.c -- see rbd.h.  Exact rigid-body terms of an emdyn tree from tables.
 *
 * Notation.  Spatial motion m = (w, v), force f = (n, f), stored as 6 doubles.
 * Body-frame quantities refer to the body origin in body axes (dynamics.py);
 * world-frame quantities are Plücker coordinates at the world origin, in which
 * composite sums over a subtree are plain additions (no transforms).
 *
 * Derivatives (rbd_id_derivatives).  In world coordinates, with s_c the motion
 * column of velocity coordinate c (attached to its child body: S is constant in
 * the child frame for every joint type here), v_i, a_i the body velocities and
 * accelerations, I_i the spatial inertias and f_i = I_i a_i + v_i x* I_i v_i:
 *     tau_c = s_c . F_i,   F_i = sum of f_k over the subtree of link i.
 * Changing a position coordinate j of link J (parent P) by dq moves the whole
 * subtree of J rigidly by a twist t_j dq (t_j = s_j for 1-DOF joints; for a
 * free joint's 7 stored coordinates see free_twists()).  Seen from the moving
 * subtree this is a change of the velocity and acceleration flowing in from P:
 *     dv = -t_j x v_P,   da = -t_j x a_P,
 * under which, for every k in the subtree (relative velocities are fixed),
 *     d v_k = dv,   d a_k = da + dv x (v_k - v_P),
 *     d f_k = I_k (da - dv x v_P) + B_k dv,
 *     B_k   = [v_k x*] I_k - I_k [v_k x] + H(I_k v_k),  H(h) dv = dv x* h.
 * Summed over the subtree of link i (composites I^C_i, B^C_i):
 *     i in subtree(J):   dtau_c/dq_j = s_c^T (I^C_i da' + B^C_i dv),
 *                        da' = da - dv x v_P      (s_c moves with the subtree,
 *                                                  the rigid part cancels);
 *     i strict ancestor: dtau_c/dq_j = s_c . (t_j x* F_J + I^C_J da' + B^C_J dv).
 * A velocity coordinate j gives, by the same steps (d v_k = s_j and
 * d a_k = (v_J + v_P) x s_j - v_k x s_j):
 *     i in subtree(J):   dtau_c/dv_j = s_c^T (I^C_i c_j + B^C_i s_j),
 *     i strict ancestor: dtau_c/dv_j = s_c . (I^C_J c_j + B^C_J s_j),
 *                        c_j = (v_J + v_P) x s_j,
 * and M_cj = s_c^T I^C_i s_j (CRBA).  This is the structure of Carpentier &
 * Mansard (RSS 2018), derived here for emdyn's conventions; the per-pair work
 * is a few 6-vector dot products with row vectors s_c^T I^C_i, s_c^T B^C_i
 * stored per coordinate.
 */
#include "rbd.h"

#include "arena.h"

#include <math.h>
#include <stdint.h>
#include <string.h>

/* ---- 3-vector and 3x3 helpers (row-major) ---------------------------------- */

static inline void cross3(const double *a, const double *b, double *c)
{
    double c0 = a[1] * b[2] - a[2] * b[1];
    double c1 = a[2] * b[0] - a[0] * b[2];
    double c2 = a[0] * b[1] - a[1] * b[0];
    c[0] = c0;
    c[1] = c1;
    c[2] = c2;
}

static inline double dot3(const double *a, const double *b)
{
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

static double dot6(const double *a, const double *b)
{
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3] + a[4] * b[4] + a[5] * b[5];
}

/* y = A x */
static inline void mv3(const double *A, const double *x, double *y)
{
    double y0 = A[0] * x[0] + A[1] * x[1] + A[2] * x[2];
    double y1 = A[3] * x[0] + A[4] * x[1] + A[5] * x[2];
    double y2 = A[6] * x[0] + A[7] * x[1] + A[8] * x[2];
    y[0] = y0;
    y[1] = y1;
    y[2] = y2;
}

/* y = A^T x */
static inline void mtv3(const double *A, const double *x, double *y)
{
    double y0 = A[0] * x[0] + A[3] * x[1] + A[6] * x[2];
    double y1 = A[1] * x[0] + A[4] * x[1] + A[7] * x[2];
    double y2 = A[2] * x[0] + A[5] * x[1] + A[8] * x[2];
    y[0] = y0;
    y[1] = y1;
    y[2] = y2;
}

/* C = A B */
static void mm3(const double *A, const double *B, double *C)
{
    int r, c;
    for (r = 0; r < 3; r++)
        for (c = 0; c < 3; c++)
            C[3 * r + c] = A[3 * r] * B[c] + A[3 * r + 1] * B[3 + c] + A[3 * r + 2] * B[6 + c];
}

/* C = A B^T */
static void mmt3(const double *A, const double *B, double *C)
{
    int r, c;
    for (r = 0; r < 3; r++)
        for (c = 0; c < 3; c++)
            C[3 * r + c] = A[3 * r] * B[3 * c] + A[3 * r + 1] * B[3 * c + 1] + A[3 * r + 2] * B[3 * c + 2];
}

static void eye3(double *A)
{
    int k;
    for (k = 0; k < 9; k++)
        A[k] = (k % 4 == 0) ? 1.0 : 0.0;
}

/* Rotations that leave a coordinate axis fixed (a revolute joint about x, y or z
 * with axis-aligned frames; the identity counts as ROT_X).  Products with them
 * skip the entries that are exactly 0 or 1: the same numbers as mv3 / mtv3,
 * from 4 multiplications instead of 9.  The kind is read off the matrix itself. */
enum { ROT_GENERAL = 0, ROT_X = 1, ROT_Y = 2, ROT_Z = 3 };

static inline int rot_kind(const double *R)
{
    if (R[0] == 1.0 && R[1] == 0.0 && R[2] == 0.0 && R[3] == 0.0 && R[6] == 0.0)
        return ROT_X;
    if (R[4] == 1.0 && R[1] == 0.0 && R[3] == 0.0 && R[5] == 0.0 && R[7] == 0.0)
        return ROT_Y;
    if (R[8] == 1.0 && R[2] == 0.0 && R[5] == 0.0 && R[6] == 0.0 && R[7] == 0.0)
        return ROT_Z;
    return ROT_GENERAL;
}

/* y = R x, R of the given kind */
static inline void rot_mv(const double *R, int kind, const double *x, double *y)
{
    double y0, y1, y2;
    switch (kind) {
    case ROT_X:
        y0 = x[0], y1 = R[4] * x[1] + R[5] * x[2], y2 = R[7] * x[1] + R[8] * x[2];
        break;
    case ROT_Y:
        y0 = R[0] * x[0] + R[2] * x[2], y1 = x[1], y2 = R[6] * x[0] + R[8] * x[2];
        break;
    case ROT_Z:
        y0 = R[0] * x[0] + R[1] * x[1], y1 = R[3] * x[0] + R[4] * x[1], y2 = x[2];
        break;
    default:
        mv3(R, x, y);
        return;
    }
    y[0] = y0, y[1] = y1, y[2] = y2;
}

/* y = R^T x, R of the given kind */
static inline void rot_mtv(const double *R, int kind, const double *x, double *y)
{
    double y0, y1, y2;
    switch (kind) {
    case ROT_X:
        y0 = x[0], y1 = R[4] * x[1] + R[7] * x[2], y2 = R[5] * x[1] + R[8] * x[2];
        break;
    case ROT_Y:
        y0 = R[0] * x[0] + R[6] * x[2], y1 = x[1], y2 = R[2] * x[0] + R[8] * x[2];
        break;
    case ROT_Z:
        y0 = R[0] * x[0] + R[3] * x[1], y1 = R[1] * x[0] + R[4] * x[1], y2 = x[2];
        break;
    default:
        mtv3(R, x, y);
        return;
    }
    y[0] = y0, y[1] = y1, y[2] = y2;
}

/* ---- spatial helpers on 6-vectors ------------------------------------------ */

/* motion cross: (w, v) x (w2, v2) = (w x w2, w x v2 + v x w2) */
static inline void cross_m(const double *m, const double *m2, double *out)
{
    double a[3], b[3], c[3];
    cross3(m, m2, a);
    cross3(m, m2 + 3, b);
    cross3(m + 3, m2, c);
    out[0] = a[0];
    out[1] = a[1];
    out[2] = a[2];
    out[3] = b[0] + c[0];
    out[4] = b[1] + c[1];
    out[5] = b[2] + c[2];
}

/* force cross: (w, v) x* (n, f) = (w x n + v x f, w x f) */
static inline void cross_f(const double *m, const double *f, double *out)
{
    double a[3], b[3], c[3];
    cross3(m, f, a);
    cross3(m + 3, f + 3, b);
    cross3(m, f + 3, c);
    out[0] = a[0] + b[0];
    out[1] = a[1] + b[1];
    out[2] = a[2] + b[2];
    out[3] = c[0];
    out[4] = c[1];
    out[5] = c[2];
}

/* y = A x for a 6x6 column-major A */
static void mv6(const double *A, const double *x, double *y)
{
    int r, c;
    double t[6] = {0, 0, 0, 0, 0, 0};
    for (c = 0; c < 6; c++)
        for (r = 0; r < 6; r++)
            t[r] += A[6 * c + r] * x[c];
    memcpy(y, t, sizeof t);
}

/* y = A^T x for a 6x6 column-major A */
static void mtv6(const double *A, const double *x, double *y)
{
    int c;
    for (c = 0; c < 6; c++)
        y[c] = dot6(A + 6 * c, x);
}

/* body-frame motion (origin p, axes R) -> world Plücker at the world origin */
static void motion_to_world(const double *R, const double *p, const double *mb, double *mw)
{
    double w[3], v[3], pxw[3];
    mv3(R, mb, w);
    mv3(R, mb + 3, v);
    cross3(p, w, pxw);
    mw[0] = w[0];
    mw[1] = w[1];
    mw[2] = w[2];
    mw[3] = v[0] + pxw[0];
    mw[4] = v[1] + pxw[1];
    mw[5] = v[2] + pxw[2];
}

/* ---- tables ------------------------------------------------------------------ */

static int link_nq(const rbd_model *m, int i)
{
    if (m->q_index[i] < 0)
        return 0;
    return m->type[i] == RBD_FREE ? 7 : 1;
}

static int link_nv(const rbd_model *m, int i)
{
    if (m->v_index[i] < 0)
        return 0;
    return m->type[i] == RBD_FREE ? 6 : 1;
}

static inline void param3(const rbd_model *m, const double *p, int i, int slot, double *out)
{
    const int *ix = m->p_index + RBD_NPAR * i + slot;
    out[0] = p[ix[0]];
    out[1] = p[ix[1]];
    out[2] = p[ix[2]];
}

typedef struct {
    double mass, com[3], Ic[9];
} body_inertia;

static inline void link_inertia(const rbd_model *m, const double *p, int i, body_inertia *b)
{
    const int *ix = m->p_index + RBD_NPAR * i;
    double xx = p[ix[RBD_P_INERTIA]], yy = p[ix[RBD_P_INERTIA + 1]], zz = p[ix[RBD_P_INERTIA + 2]];
    double xy = p[ix[RBD_P_INERTIA + 3]], xz = p[ix[RBD_P_INERTIA + 4]], yz = p[ix[RBD_P_INERTIA + 5]];
    b->mass = p[ix[RBD_P_MASS]];
    param3(m, p, i, RBD_P_COM, b->com);
    b->Ic[0] = xx, b->Ic[1] = xy, b->Ic[2] = xz;
    b->Ic[3] = xy, b->Ic[4] = yy, b->Ic[5] = yz;
    b->Ic[6] = xz, b->Ic[7] = yz, b->Ic[8] = zz;
}

/* Rotation of the quaternion (w, x, y, z), normalised inside (spatial.quat_matrix). */
static void quat_matrix(const double *qt, double *R)
{
    double w = qt[0], x = qt[1], y = qt[2], z = qt[3];
    double s = 2.0 / (w * w + x * x + y * y + z * z);
    R[0] = 1 - s * (y * y + z * z), R[1] = s * (x * y - w * z), R[2] = s * (x * z + w * y);
    R[3] = s * (x * y + w * z), R[4] = 1 - s * (x * x + z * z), R[5] = s * (y * z - w * x);
    R[6] = s * (x * z - w * y), R[7] = s * (y * z + w * x), R[8] = 1 - s * (x * x + y * y);
}

/* Rodrigues about a constant axis (spatial.axis_angle): I + sin K + (1 - cos) K^2,
 * K = [k]x.  K^2 is written out entry by entry (the products mm3(K, K) forms,
 * without its multiplications by the zeros of K): one sincos and 18 products. */
static void axis_angle(const double *k, double angle, double *R)
{
    double s = sin(angle), c1 = 1 - cos(angle);
    double x = k[0], y = k[1], z = k[2];
    R[0] = 1.0 + c1 * (-(z * z) - y * y);
    R[1] = -(s * z) + c1 * (y * x);
    R[2] = s * y + c1 * (z * x);
    R[3] = s * z + c1 * (x * y);
    R[4] = 1.0 + c1 * (-(z * z) - x * x);
    R[5] = -(s * x) + c1 * (z * y);
    R[6] = -(s * y) + c1 * (x * z);
    R[7] = s * x + c1 * (y * z);
    R[8] = 1.0 + c1 * (-(y * y) - x * x);
}

/* The joint's own motion J -> J': rotation Rm and translation pm (in J). */
static void joint_motion(const rbd_model *m, int i, const double *q, double *Rm, double *pm)
{
    const double *ax = m->axis + 3 * i;
    int qi = m->q_index[i];
    double qj = qi >= 0 ? q[qi] : m->q_lock[i];
    pm[0] = pm[1] = pm[2] = 0.0;
    switch (m->type[i]) {
    case RBD_REVOLUTE:
        axis_angle(ax, qj, Rm);
        break;
    case RBD_PRISMATIC:
        eye3(Rm);
        pm[0] = ax[0] * qj, pm[1] = ax[1] * qj, pm[2] = ax[2] * qj;
        break;
    case RBD_FREE:
        if (qi >= 0) {
            quat_matrix(q + qi + 3, Rm);
            pm[0] = q[qi], pm[1] = q[qi + 1], pm[2] = q[qi + 2];
        } else {
            eye3(Rm); /* a locked free joint sits at the identity, as in dynamics.py */
        }
        break;
    default:
        eye3(Rm);
        break;
    }
}

/* Joint frames are mostly the identity and child offsets mostly zero; testing
 * for that costs a few compares and saves the 3x3 products, which would only
 * multiply by ones and add zeros (the results are the same numbers). */
static inline int is_identity3(const double *A)
{
    return A[0] == 1.0 && A[4] == 1.0 && A[8] == 1.0 && A[1] == 0.0 && A[2] == 0.0 &&
           A[3] == 0.0 && A[5] == 0.0 && A[6] == 0.0 && A[7] == 0.0;
}

static inline int is_zero3(const double *x)
{
    return x[0] == 0.0 && x[1] == 0.0 && x[2] == 0.0;
}

/* The same tests on the bit patterns, without a branch per entry: x == 0.0
 * exactly when the bits other than the sign are zero, x == 1.0 when the bits
 * are those of 1.0 (NaNs compare unequal either way). */
#define RBD_NOSIGN UINT64_C(0x7fffffffffffffff)
#define RBD_ONE UINT64_C(0x3ff0000000000000)

static inline uint64_t dbits(double x)
{
    uint64_t u;
    memcpy(&u, &x, sizeof u);
    return u;
}

static inline int is_identity3_bits(const double *A)
{
    uint64_t z = dbits(A[1]) | dbits(A[2]) | dbits(A[3]) | dbits(A[5]) | dbits(A[6]) | dbits(A[7]);
    uint64_t o = (dbits(A[0]) ^ RBD_ONE) | (dbits(A[4]) ^ RBD_ONE) | (dbits(A[8]) ^ RBD_ONE);
    return ((z & RBD_NOSIGN) | o) == 0;
}

static inline int is_zero3_bits(const double *x)
{
    return ((dbits(x[0]) | dbits(x[1]) | dbits(x[2])) & RBD_NOSIGN) == 0;
}

/* Child pose in the parent: rotation Rpc (child -> parent) and origin r (in P):
 * Rpc = R_pj Rm R_cj^T, r = p_pj + R_pj (pm - Rm R_cj^T p_cj).  pj_id, cj_id:
 * whether R_pj, R_cj are the identity; co = p_cj. */
static void pose_in_parent(const rbd_model *m, int i, const double *q, int pj_id, int cj_id,
                           const double *po, const double *co, double *Rpc, double *r)
{
    double Rm[9], pm[3], tmp[9], t1[3], t2[3];
    const double *Rpj = m->R_pj + 9 * i, *Rcj = m->R_cj + 9 * i;
    joint_motion(m, i, q, Rm, pm);
    if (pj_id && cj_id) {
        memcpy(Rpc, Rm, sizeof Rm);
    } else if (pj_id) {
        mmt3(Rm, Rcj, Rpc);
    } else if (cj_id) {
        mm3(Rpj, Rm, Rpc);
    } else {
        mm3(Rpj, Rm, tmp);
        mmt3(tmp, Rcj, Rpc);
    }
    if (is_zero3(co)) {
        t2[0] = pm[0], t2[1] = pm[1], t2[2] = pm[2];
    } else {
        if (cj_id)
            t1[0] = co[0], t1[1] = co[1], t1[2] = co[2];
        else
            mtv3(Rcj, co, t1);
        mv3(Rm, t1, t2);
        t2[0] = pm[0] - t2[0], t2[1] = pm[1] - t2[1], t2[2] = pm[2] - t2[2];
    }
    if (pj_id)
        t1[0] = t2[0], t1[1] = t2[1], t1[2] = t2[2];
    else
        mv3(Rpj, t2, t1);
    r[0] = po[0] + t1[0], r[1] = po[1] + t1[1], r[2] = po[2] + t1[2];
}

/* Motion-subspace columns in the child frame (6 doubles each); returns their
 * count.  cj_id: whether R_cj is the identity; co = p_cj. */
static int columns_in_child(const rbd_model *m, int i, int cj_id, const double *co, double *S)
{
    int nv = link_nv(m, i), c;
    const double *Rcj = m->R_cj + 9 * i, *ax = m->axis + 3 * i;
    if (nv == 0)
        return 0;
    if (m->type[i] == RBD_FREE) {
        memset(S, 0, sizeof(double) * 36);
        for (c = 0; c < 6; c++)
            S[6 * c + c] = 1.0;
        return 6;
    }
    if (m->type[i] == RBD_REVOLUTE) {
        /* the child origin moves on a circle about the joint point child_offset */
        if (cj_id)
            S[0] = ax[0], S[1] = ax[1], S[2] = ax[2];
        else
            mv3(Rcj, ax, S); /* axis in child coordinates */
        if (is_zero3(co))
            S[3] = S[4] = S[5] = 0.0;
        else
            cross3(co, S, S + 3);
    } else {
        S[0] = S[1] = S[2] = 0.0;
        if (cj_id)
            S[3] = ax[0], S[4] = ax[1], S[5] = ax[2];
        else
            mv3(Rcj, ax, S + 3);
    }
    return 1;
}

/* The hinge fast path's test: a revolute joint about coordinate axis a0 (the
 * axis exactly e_a0) at the child origin (co = p_cj zero), frames the
 * identity.  Returns a0, or -1 for any other joint. */
static inline int axis_hinge(const rbd_model *m, int i, const double *co)
{
    const double *ax = m->axis + 3 * i;
    uint64_t b0, b1, b2;
    int a0;
    if (m->type[i] != RBD_REVOLUTE || !is_zero3_bits(co))
        return -1;
    b0 = dbits(ax[0]), b1 = dbits(ax[1]) & RBD_NOSIGN, b2 = dbits(ax[2]) & RBD_NOSIGN;
    if (b0 == RBD_ONE && (b1 | b2) == 0)
        a0 = 0;
    else if (dbits(ax[1]) == RBD_ONE && ((b0 & RBD_NOSIGN) | b2) == 0)
        a0 = 1;
    else if (dbits(ax[2]) == RBD_ONE && ((b0 & RBD_NOSIGN) | b1) == 0)
        a0 = 2;
    else
        return -1;
    if (!is_identity3_bits(m->R_pj + 9 * i) || !is_identity3_bits(m->R_cj + 9 * i))
        return -1;
    return a0;
}

/* Pose of such a hinge: Rpc is the plain rotation about e_a0 (the entries
 * axis_angle forms for this axis, 1 - (1 - cos) included), r = p_pj. */
static inline void hinge_pose(int a0, double qj, const double *po, double *Rpc, double *r)
{
    int a1 = a0 == 2 ? 0 : a0 + 1, a2 = a0 == 0 ? 2 : a0 - 1;
    double s = sin(qj), cm = 1.0 - (1 - cos(qj));
    Rpc[4 * a0] = 1.0;
    Rpc[4 * a1] = Rpc[4 * a2] = cm;
    Rpc[3 * a2 + a1] = s;
    Rpc[3 * a1 + a2] = -s;
    Rpc[3 * a0 + a1] = Rpc[3 * a0 + a2] = Rpc[3 * a1 + a0] = Rpc[3 * a2 + a0] = 0.0;
    r[0] = po[0], r[1] = po[1], r[2] = po[2];
}

/* Both of the above from one look at the joint's frames and offsets (S may be
 * NULL: no columns, 0 returned).  *hinge (if not NULL) gets axis_hinge(). */
static inline int link_geometry(const rbd_model *m, const double *p, int i, const double *q,
                         double *Rpc, double *r, double *S, int *hinge)
{
    double po[3], co[3];
    const double *ax = m->axis + 3 * i;
    int cj_id, pj_id, a0;
    param3(m, p, i, RBD_P_PARENT_POS, po);
    param3(m, p, i, RBD_P_CHILD_POS, co);
    a0 = axis_hinge(m, i, co);
    if (hinge)
        *hinge = a0;
    if (a0 >= 0) {
        int qi = m->q_index[i];
        hinge_pose(a0, qi >= 0 ? q[qi] : m->q_lock[i], po, Rpc, r);
        if (!S || m->v_index[i] < 0)
            return 0;
        S[0] = ax[0], S[1] = ax[1], S[2] = ax[2];
        S[3] = S[4] = S[5] = 0.0;
        return 1;
    }
    cj_id = is_identity3(m->R_cj + 9 * i), pj_id = is_identity3(m->R_pj + 9 * i);
    pose_in_parent(m, i, q, pj_id, cj_id, po, co, Rpc, r);
    return S ? columns_in_child(m, i, cj_id, co, S) : 0;
}

/* Child pose in the parent alone. */
static void local_transform(const rbd_model *m, const double *p, int i, const double *q,
                            double *Rpc, double *r)
{
    link_geometry(m, p, i, q, Rpc, r, NULL, NULL);
}

/* ---- workspace ---------------------------------------------------------------- */

/* Per link: R0 9, p0 3, Rpc 9, r 3, vel 6, acc 6, frc 6, IC 36, BC 36. */
#define PER_LINK 120
/* Per velocity coordinate: s, r1, r2, wv, cv (6 each). */
#define PER_V 30
/* Per position coordinate: dv, da, wq (6 each). */
#define PER_Q 18

typedef struct {
    double *R0, *p0, *Rpc, *r, *vel, *acc, *frc, *IC, *BC;
    double *kind; /* body-frame sweeps: rotation kind of each Rpc (in IC's space) */
    double *hax;  /* ... and the axis of a coordinate-axis hinge with a velocity, else -1 */
    double *s, *r1, *r2, *wv, *cv;
    double *dv, *da, *wq;
} workspace;

size_t rbd_work_size(const rbd_model *m)
{
    return (size_t)m->n_links * PER_LINK + (size_t)m->nv * PER_V + (size_t)m->nq * PER_Q + 1;
}

static workspace carve(const rbd_model *m, double *w)
{
    workspace ws;
    arena a = arena_at(w, sizeof(double));
    size_t L = (size_t)m->n_links, V = (size_t)m->nv, Q = (size_t)m->nq;
    ws.R0 = arena_doubles(&a, 9 * L);
    ws.p0 = arena_doubles(&a, 3 * L);
    ws.Rpc = arena_doubles(&a, 9 * L);
    ws.r = arena_doubles(&a, 3 * L);
    ws.vel = arena_doubles(&a, 6 * L);
    ws.acc = arena_doubles(&a, 6 * L);
    ws.frc = arena_doubles(&a, 6 * L);
    ws.IC = arena_doubles(&a, 36 * L);
    ws.kind = ws.IC;
    ws.hax = ws.IC + L;
    ws.BC = arena_doubles(&a, 36 * L);
    ws.s = arena_doubles(&a, 6 * V);
    ws.r1 = arena_doubles(&a, 6 * V);
    ws.r2 = arena_doubles(&a, 6 * V);
    ws.wv = arena_doubles(&a, 6 * V);
    ws.cv = arena_doubles(&a, 6 * V);
    ws.dv = arena_doubles(&a, 6 * Q);
    ws.da = arena_doubles(&a, 6 * Q);
    ws.wq = arena_doubles(&a, 6 * Q);
    return ws;
}

int rbd_check(const rbd_model *m, int np)
{
    int i, k, qn = 0, vn = 0;
    if (!m || m->n_links < 0 || m->nq < 0 || m->nv < 0 || m->n_markers < 0)
        return RBD_BAD_INPUT;
    for (i = 0; i < m->n_links; i++) {
        int t = m->type[i], nq, nv;
        if (m->parent[i] < -1 || m->parent[i] >= i)
            return RBD_BAD_INPUT;
        if (t != RBD_FIXED && t != RBD_REVOLUTE && t != RBD_PRISMATIC && t != RBD_FREE)
            return RBD_BAD_INPUT;
        if ((m->q_index[i] < 0) != (m->v_index[i] < 0) || (t == RBD_FIXED && m->q_index[i] >= 0))
            return RBD_BAD_INPUT;
        nq = link_nq(m, i), nv = link_nv(m, i);
        if (nq && (m->q_index[i] + nq > m->nq || m->v_index[i] + nv > m->nv))
            return RBD_BAD_INPUT;
        qn += nq, vn += nv;
        for (k = 0; k < RBD_NPAR; k++)
            if (m->p_index[RBD_NPAR * i + k] < 0 || m->p_index[RBD_NPAR * i + k] >= np)
                return RBD_BAD_INPUT;
    }
    if (qn != m->nq || vn != m->nv)
        return RBD_BAD_INPUT;
    for (k = 0; k < 3; k++)
        if (m->p_gravity[k] < 0 || m->p_gravity[k] >= np)
            return RBD_BAD_INPUT;
    for (k = 0; k < m->n_markers; k++)
        if (m->marker_link[k] < 0 || m->marker_link[k] >= m->n_links)
            return RBD_BAD_INPUT;
    return RBD_OK;
}

/* ---- inverse dynamics (body frame, as dynamics.inverse_dynamics) ---------------- */

/* Momentum I (w, v) of a body about its origin (spatial.inertia_times). */
static inline void inertia_times(const body_inertia *b, const double *mo, double *out)
{
    double t[3], f[3], n[3], cf[3];
    cross3(mo, b->com, t);
    f[0] = b->mass * (mo[3] + t[0]);
    f[1] = b->mass * (mo[4] + t[1]);
    f[2] = b->mass * (mo[5] + t[2]);
    mv3(b->Ic, mo, n);
    cross3(b->com, f, cf);
    out[0] = n[0] + cf[0], out[1] = n[1] + cf[1], out[2] = n[2] + cf[2];
    out[3] = f[0], out[4] = f[1], out[5] = f[2];
}

/* Mass and inertia all exactly zero: a massless frame (an intermediate body
 * of joints in series), whose own force I a + v x* I v is exactly zero. */
static inline int massless(const rbd_model *m, const double *p, int i)
{
    const int *ix = m->p_index + RBD_NPAR * i;
    uint64_t u = dbits(p[ix[RBD_P_MASS]]);
    int k;
    for (k = 0; k < 6; k++)
        u |= dbits(p[ix[RBD_P_INERTIA + k]]);
    return (u & RBD_NOSIGN) == 0;
}

/* Motion mp of the parent in child coordinates: (E w, E (v + w x r)), E = Rpc^T. */
static inline void motion_to_child(const double *Rpc, int kind, const double *r, const double *mp,
                            double *mc)
{
    double t[3];
    rot_mtv(Rpc, kind, mp, mc);
    if (is_zero3(r)) {
        rot_mtv(Rpc, kind, mp + 3, mc + 3);
    } else {
        cross3(mp, r, t);
        t[0] += mp[3], t[1] += mp[4], t[2] += mp[5];
        rot_mtv(Rpc, kind, t, mc + 3);
    }
}

/* The joint's own motion S x (nc columns, 6 doubles each). */
static inline void joint_column_sum(const double *S, int nc, const double *x, double *out)
{
    int c, k;
    if (nc == 1) {
        for (k = 0; k < 6; k++)
            out[k] = S[k] * x[0];
        return;
    }
    for (k = 0; k < 6; k++)
        out[k] = 0.0;
    for (c = 0; c < nc; c++)
        for (k = 0; k < 6; k++)
            out[k] += S[6 * c + k] * x[c];
}

/* Rotation of a coordinate-axis hinge (hinge_pose) by its two values cm, s:
 * y = R^T x and y = R x, the numbers rot_mtv / rot_mv form from the matrix
 * (the same products and sums, only without loading the entries). */
static inline void hinge_mtv(int a0, int a1, int a2, double cm, double s, const double *x, double *y)
{
    double x1 = x[a1], x2 = x[a2];
    y[a0] = x[a0];
    y[a1] = cm * x1 + s * x2;
    y[a2] = cm * x2 - s * x1;
}

static inline void hinge_mv(int a0, int a1, int a2, double cm, double s, const double *x, double *y)
{
    double x1 = x[a1], x2 = x[a2];
    y[a0] = x[a0];
    y[a1] = cm * x1 - s * x2;
    y[a2] = s * x1 + cm * x2;
}

/* Motion mp of the parent in the child of such a hinge (motion_to_child). */
static inline void hinge_to_child(int a0, int a1, int a2, double cm, double s, const double *r,
                                  int rzero, const double *mp, double *mc)
{
    double t[3];
    hinge_mtv(a0, a1, a2, cm, s, mp, mc);
    if (rzero) {
        hinge_mtv(a0, a1, a2, cm, s, mp + 3, mc + 3);
    } else {
        cross3(mp, r, t);
        t[0] += mp[3], t[1] += mp[4], t[2] += mp[5];
        hinge_mtv(a0, a1, a2, cm, s, t, mc + 3);
    }
}

/* The body's own force f = I a + v x* I v (body frame), from the parameters
 * loaded once through its row ix of p_index (massless() included). */
static inline void body_force_row(const int *ix, const double *p, const double *vel,
                                  const double *acc, double *f)
{
    body_inertia b;
    double h[6], ia[6], cf[6];
    double ms = p[ix[RBD_P_MASS]];
    double xx = p[ix[RBD_P_INERTIA]], yy = p[ix[RBD_P_INERTIA + 1]], zz = p[ix[RBD_P_INERTIA + 2]];
    double xy = p[ix[RBD_P_INERTIA + 3]], xz = p[ix[RBD_P_INERTIA + 4]], yz = p[ix[RBD_P_INERTIA + 5]];
    int k;
    if (((dbits(ms) | dbits(xx) | dbits(yy) | dbits(zz) | dbits(xy) | dbits(xz) | dbits(yz)) &
         RBD_NOSIGN) == 0) {
        for (k = 0; k < 6; k++)
            f[k] = 0.0;
        return;
    }
    b.mass = ms;
    b.com[0] = p[ix[RBD_P_COM]], b.com[1] = p[ix[RBD_P_COM + 1]], b.com[2] = p[ix[RBD_P_COM + 2]];
    b.Ic[0] = xx, b.Ic[1] = xy, b.Ic[2] = xz;
    b.Ic[3] = xy, b.Ic[4] = yy, b.Ic[5] = yz;
    b.Ic[6] = xz, b.Ic[7] = yz, b.Ic[8] = zz;
    inertia_times(&b, vel, h);
    inertia_times(&b, acc, ia);
    cross_f(vel, h, cf);
    for (k = 0; k < 6; k++)
        f[k] = ia[k] + cf[k];
}

/* Body-frame velocities (and accelerations if a != NULL) of every link into
 * ws.vel / ws.acc, poses into ws.Rpc / ws.r, body columns into ws.s; with
 * a != NULL also each body's own force I a + v x* I v into ws.frc, formed as
 * soon as the body's motion is known (it is still in cache).
 * Per link, body_sweep also leaves in the IC space (unused by rbd_id / rbd_energy):
 * kind[i] = a0 (0..2) for a coordinate-axis hinge, whose Rpc then holds only
 * cm, s (Rpc[0], Rpc[1]), else 3 + rot_kind(Rpc) with the full Rpc;
 * hax[i] = a0 for such a hinge with a velocity, else -1; rz[i] = 1 if the
 * child origin r is exactly zero, else 0.  Hinge columns are not stored in
 * ws.s (no reader: rbd_id projects on e_a0 directly). */
static void body_sweep(const rbd_model *m, const double *p, const double *q, const double *v,
                       const double *a, const workspace *ws)
{
    double base[6] = {0, 0, 0, 0, 0, 0}, base_acc[6] = {0, 0, 0, 0, 0, 0};
    double *rz = ws->hax + m->n_links;
    int i, k;
    base_acc[3] = -p[m->p_gravity[0]], base_acc[4] = -p[m->p_gravity[1]];
    base_acc[5] = -p[m->p_gravity[2]];
    for (i = 0; i < m->n_links; i++) {
        double *Rpc = ws->Rpc + 9 * i, *r = ws->r + 3 * i;
        const double *pw = base, *pa = base_acc;
        const int *ix = m->p_index + RBD_NPAR * i;
        /* local copies: stores into the workspace could alias the tables (all
         * doubles), which would make the compiler reload them after each one */
        double vel[6], acc[6], co[3];
        int vi = m->v_index[i], par = m->parent[i], nc, kind, a0;
        if (par >= 0)
            pw = ws->vel + 6 * par, pa = ws->acc + 6 * par;
        co[0] = p[ix[RBD_P_CHILD_POS]], co[1] = p[ix[RBD_P_CHILD_POS + 1]];
        co[2] = p[ix[RBD_P_CHILD_POS + 2]];
        a0 = axis_hinge(m, i, co);
        if (a0 >= 0) {
            /* coordinate-axis hinge (link_geometry's fast path, inline): the
             * rotation by its values cm, s; S = (e_a0, 0), so S q' has the one
             * entry a0 and v x S q' the entries below (the same numbers the
             * general products give: theirs only add exact zeros) */
            int qi = m->q_index[i], r0;
            double qj = qi >= 0 ? q[qi] : m->q_lock[i], s = sin(qj), cm = 1.0 - (1 - cos(qj));
            double po[3];
            po[0] = p[ix[RBD_P_PARENT_POS]], po[1] = p[ix[RBD_P_PARENT_POS + 1]];
            po[2] = p[ix[RBD_P_PARENT_POS + 2]];
            r[0] = po[0], r[1] = po[1], r[2] = po[2];
            Rpc[0] = cm, Rpc[1] = s;
            r0 = is_zero3(po);
            nc = vi >= 0;
            ws->kind[i] = (double)a0;
            ws->hax[i] = nc ? (double)a0 : -1.0;
            rz[i] = (double)r0;
            /* the motions for each axis by constant indices (kept in registers) */
#define RBD_HINGE_MOTION(A0, A1, A2)                                                       \
    do {                                                                                   \
        hinge_to_child(A0, A1, A2, cm, s, po, r0, pw, vel);                                \
        if (nc)                                                                            \
            vel[A0] += v[vi];                                                              \
        if (a) {                                                                           \
            hinge_to_child(A0, A1, A2, cm, s, po, r0, pa, acc);                            \
            if (nc) {                                                                      \
                double x = v[vi];                                                          \
                acc[A0] += a[vi];                                                          \
                acc[A1] += vel[A2] * x;                                                    \
                acc[A2] -= vel[A1] * x;                                                    \
                acc[3 + A1] += vel[3 + A2] * x;                                            \
                acc[3 + A2] -= vel[3 + A1] * x;                                            \
            }                                                                              \
        }                                                                                  \
    } while (0)
            if (a0 == 0)
                RBD_HINGE_MOTION(0, 1, 2);
            else if (a0 == 1)
                RBD_HINGE_MOTION(1, 2, 0);
            else
                RBD_HINGE_MOTION(2, 0, 1);
#undef RBD_HINGE_MOTION
            memcpy(ws->vel + 6 * i, vel, sizeof vel);
            if (!a)
                continue;
        } else {
            double jv[6] = {0, 0, 0, 0, 0, 0}, ja[6] = {0, 0, 0, 0, 0, 0}, cx[6];
            double *S = vi >= 0 ? ws->s + 6 * vi : NULL;
            nc = link_geometry(m, p, i, q, Rpc, r, S, NULL);
            kind = rot_kind(Rpc);
            ws->kind[i] = (double)(3 + kind);
            ws->hax[i] = -1.0;
            rz[i] = (double)is_zero3(r);
            motion_to_child(Rpc, kind, r, pw, vel);
            if (nc)
                joint_column_sum(S, nc, v + vi, jv);
            for (k = 0; k < 6; k++)
                vel[k] += jv[k];
            memcpy(ws->vel + 6 * i, vel, sizeof vel);
            if (!a)
                continue;
            if (nc)
                joint_column_sum(S, nc, a + vi, ja);
            motion_to_child(Rpc, kind, r, pa, acc);
            cross_m(vel, jv, cx); /* velocity-product term v x S q' */
            for (k = 0; k < 6; k++)
                acc[k] += ja[k] + cx[k];
        }
        memcpy(ws->acc + 6 * i, acc, sizeof acc);
        body_force_row(ix, p, vel, acc, ws->frc + 6 * i);
    }
}

int rbd_id(const rbd_model *m, const double *p, const double *q, const double *v,
           const double *a, double *tau, double *work)
{
    workspace ws = carve(m, work);
    const double *rz = ws.hax + m->n_links;
    int i, c;
    body_sweep(m, p, q, v, a, &ws);
    for (i = m->n_links - 1; i >= 0; i--) {
        const double *nf = ws.frc + 6 * i, *Rpc = ws.Rpc + 9 * i, *r = ws.r + 3 * i;
        int vi = m->v_index[i], par = m->parent[i], a0 = (int)ws.hax[i];
        if (a0 >= 0) {
            tau[vi] = nf[a0]; /* s = (e_a0, 0) */
        } else {
            int nv = link_nv(m, i);
            for (c = 0; c < nv; c++) /* B^T: project on the joint's axes */
                tau[vi + c] = dot3(ws.s + 6 * (vi + c), nf) + dot3(ws.s + 6 * (vi + c) + 3, nf + 3);
        }
        if (par >= 0) {
            double fp[3], np_[3], rxf[3];
            double *pf = ws.frc + 6 * par;
            int g = (int)ws.kind[i];
            if (g == 0) { /* hinges: constant indices, as in body_sweep */
                hinge_mv(0, 1, 2, Rpc[0], Rpc[1], nf + 3, fp);
                hinge_mv(0, 1, 2, Rpc[0], Rpc[1], nf, np_);
            } else if (g == 1) {
                hinge_mv(1, 2, 0, Rpc[0], Rpc[1], nf + 3, fp);
                hinge_mv(1, 2, 0, Rpc[0], Rpc[1], nf, np_);
            } else if (g == 2) {
                hinge_mv(2, 0, 1, Rpc[0], Rpc[1], nf + 3, fp);
                hinge_mv(2, 0, 1, Rpc[0], Rpc[1], nf, np_);
            } else {
                rot_mv(Rpc, g - 3, nf + 3, fp);
                rot_mv(Rpc, g - 3, nf, np_);
            }
            if (rz[i] != 0.0) {
                pf[0] += np_[0], pf[1] += np_[1], pf[2] += np_[2];
            } else {
                cross3(r, fp, rxf);
                pf[0] += np_[0] + rxf[0], pf[1] += np_[1] + rxf[1], pf[2] += np_[2] + rxf[2];
            }
            pf[3] += fp[0], pf[4] += fp[1], pf[5] += fp[2];
        }
    }
    return RBD_OK;
}

/* ---- world-frame sweeps (mass matrix, derivatives) -------------------------------- */

/* Spatial inertia of body b (pose R, p) at the world origin, 6x6 column-major:
 * [[I_O, [m c]x], [-[m c]x, m 1]], c the world com, I_O = I_c + m (|c|^2 1 - c c^T). */
static void world_inertia(const body_inertia *b, const double *R, const double *p, double *I6)
{
    double c[3], RI[9], Iw[9], h[3], cc;
    int r, k;
    mv3(R, b->com, c);
    c[0] += p[0], c[1] += p[1], c[2] += p[2];
    mm3(R, b->Ic, RI);
    mmt3(RI, R, Iw);
    cc = dot3(c, c);
    for (r = 0; r < 3; r++)
        for (k = 0; k < 3; k++)
            I6[6 * k + r] = Iw[3 * r + k] + b->mass * ((r == k ? cc : 0.0) - c[r] * c[k]);
    h[0] = b->mass * c[0], h[1] = b->mass * c[1], h[2] = b->mass * c[2];
    /* upper right [h]x (rows 0-2, cols 3-5), lower left -[h]x, lower right m 1 */
    {
        double hx[9] = {0, -h[2], h[1], h[2], 0, -h[0], -h[1], h[0], 0};
        for (r = 0; r < 3; r++)
            for (k = 0; k < 3; k++) {
                I6[6 * (k + 3) + r] = hx[3 * r + k];
                I6[6 * k + r + 3] = -hx[3 * r + k];
                I6[6 * (k + 3) + r + 3] = r == k ? b->mass : 0.0;
            }
    }
}

/* B = [v x*] I - I [v x] + H(I v), with A = [v x*] I giving -I [v x] = A^T. */
static void coriolis_block(const double *I6, const double *vel, const double *h, double *B)
{
    int r, c;
    double A[36];
    for (c = 0; c < 6; c++)
        cross_f(vel, I6 + 6 * c, A + 6 * c);
    for (c = 0; c < 6; c++)
        for (r = 0; r < 6; r++)
            B[6 * c + r] = A[6 * c + r] + A[6 * r + c];
    /* H(h) dv = dv x* h: [[-[n]x, -[f]x], [-[f]x, 0]] */
    {
        const double *n = h, *f = h + 3;
        double nx[9] = {0, -n[2], n[1], n[2], 0, -n[0], -n[1], n[0], 0};
        double fx[9] = {0, -f[2], f[1], f[2], 0, -f[0], -f[1], f[0], 0};
        for (r = 0; r < 3; r++)
            for (c = 0; c < 3; c++) {
                B[6 * c + r] -= nx[3 * r + c];
                B[6 * (c + 3) + r] -= fx[3 * r + c];
                B[6 * c + r + 3] -= fx[3 * r + c];
            }
    }
}

/* World twists of a free joint's 7 stored coordinates: a change dq_k moves the
 * child (and its subtree) by t_k dq_k.  Position k translates it along column k
 * of R_0J; quaternion component k rotates it about the J' origin c with
 * angular velocity R_0J w_k, w_k = (2/|q|^2) vec(e_k (x) q*) (the normalisation
 * removes the component along q, which vec(q (x) q*) = 0 already ignores). */
static void free_twists(const rbd_model *m, const double *p, int i, const double *q,
                        const double *R0p, const double *p0p, double *t)
{
    double R0J[9], Rm[9], pm[3], c[3], po[3], tmp[3];
    const double *qt = q + m->q_index[i] + 3;
    double w = qt[0], x = qt[1], y = qt[2], z = qt[3];
    double s = 2.0 / (w * w + x * x + y * y + z * z);
    double wj[4][3] = {{-x, -y, -z}, {w, z, -y}, {-z, w, x}, {y, -x, w}};
    int k;
    mm3(R0p, m->R_pj + 9 * i, R0J);
    joint_motion(m, i, q, Rm, pm);
    param3(m, p, i, RBD_P_PARENT_POS, po);
    mv3(m->R_pj + 9 * i, pm, tmp);
    tmp[0] += po[0], tmp[1] += po[1], tmp[2] += po[2];
    mv3(R0p, tmp, c);
    c[0] += p0p[0], c[1] += p0p[1], c[2] += p0p[2];
    memset(t, 0, sizeof(double) * 42);
    for (k = 0; k < 3; k++) {
        t[6 * k + 3] = R0J[k];
        t[6 * k + 4] = R0J[3 + k];
        t[6 * k + 5] = R0J[6 + k];
    }
    for (k = 0; k < 4; k++) {
        double wl[3], *tk = t + 6 * (3 + k);
        wl[0] = s * wj[k][0], wl[1] = s * wj[k][1], wl[2] = s * wj[k][2];
        mv3(R0J, wl, tk);
        cross3(c, tk, tk + 3);
    }
}

/* Forward sweep in world coordinates: poses, world columns s, and (with v, a)
 * velocities, accelerations, each body's own force f, inertia and B block,
 * and the position-coordinate inputs dv, da' (q twists held in wq). */
static void world_forward(const rbd_model *m, const double *p, const double *q, const double *v,
                          const double *a, const workspace *ws)
{
    double g[3], Sb[36];
    int i, c, k;
    g[0] = p[m->p_gravity[0]], g[1] = p[m->p_gravity[1]], g[2] = p[m->p_gravity[2]];
    for (i = 0; i < m->n_links; i++) {
        double *R0 = ws->R0 + 9 * i, *p0 = ws->p0 + 3 * i, *Rpc = ws->Rpc + 9 * i, *r = ws->r + 3 * i;
        double *IC = ws->IC + 36 * i;
        double I3[9], z3[3] = {0, 0, 0};
        const double *R0p = I3, *p0p = z3;
        double vp[6] = {0, 0, 0, 0, 0, 0}, ap[6] = {0, 0, 0, 0, 0, 0};
        int vi = m->v_index[i], qi = m->q_index[i], nc, par = m->parent[i], mless;
        body_inertia b;
        eye3(I3);
        if (par >= 0) {
            R0p = ws->R0 + 9 * par, p0p = ws->p0 + 3 * par;
            if (v) {
                memcpy(vp, ws->vel + 6 * par, sizeof vp);
                memcpy(ap, ws->acc + 6 * par, sizeof ap);
            }
        } else {
            ap[3] = -g[0], ap[4] = -g[1], ap[5] = -g[2];
        }
        nc = link_geometry(m, p, i, q, Rpc, r, vi >= 0 ? Sb : NULL, NULL);
        mm3(R0p, Rpc, R0);
        mv3(R0p, r, p0);
        p0[0] += p0p[0], p0[1] += p0p[1], p0[2] += p0p[2];
        for (c = 0; c < nc; c++)
            motion_to_world(R0, p0, Sb + 6 * c, ws->s + 6 * (vi + c));
        /* a massless frame adds nothing to the composites: zero I, B and f */
        mless = massless(m, p, i);
        if (mless) {
            memset(IC, 0, sizeof(double) * 36);
        } else {
            link_inertia(m, p, i, &b);
            world_inertia(&b, R0, p0, IC);
        }
        if (!v)
            continue;
        {
            double *vel = ws->vel + 6 * i, *acc = ws->acc + 6 * i, *frc = ws->frc + 6 * i;
            double sq[6] = {0, 0, 0, 0, 0, 0}, sa[6] = {0, 0, 0, 0, 0, 0}, cx[6], h[6], vpv[6];
            for (c = 0; c < nc; c++)
                for (k = 0; k < 6; k++) {
                    sq[k] += ws->s[6 * (vi + c) + k] * v[vi + c];
                    sa[k] += ws->s[6 * (vi + c) + k] * a[vi + c];
                }
            for (k = 0; k < 6; k++)
                vel[k] = vp[k] + sq[k];
            cross_m(vel, sq, cx);
            for (k = 0; k < 6; k++)
                acc[k] = ap[k] + sa[k] + cx[k];
            if (mless) {
                memset(frc, 0, sizeof(double) * 6);
                memset(ws->BC + 36 * i, 0, sizeof(double) * 36);
            } else {
                mv6(IC, vel, h);
                mv6(IC, acc, frc);
                cross_f(vel, h, cx);
                for (k = 0; k < 6; k++)
                    frc[k] += cx[k];
                coriolis_block(IC, vel, h, ws->BC + 36 * i);
            }
            /* velocity columns: c_j = (v_J + v_P) x s_j */
            for (k = 0; k < 6; k++)
                vpv[k] = vel[k] + vp[k];
            for (c = 0; c < nc; c++)
                cross_m(vpv, ws->s + 6 * (vi + c), ws->cv + 6 * (vi + c));
            /* position columns: twists t (kept in wq), dv = -t x v_P, da' = -t x a_P - dv x v_P */
            if (qi >= 0) {
                int nq = link_nq(m, i);
                double *t = ws->wq + 6 * qi;
                if (m->type[i] == RBD_FREE)
                    free_twists(m, p, i, q, R0p, p0p, t);
                else
                    memcpy(t, ws->s + 6 * vi, sizeof(double) * 6);
                for (c = 0; c < nq; c++) {
                    double *dv = ws->dv + 6 * (qi + c), *da = ws->da + 6 * (qi + c), t1[6], t2[6];
                    cross_m(t + 6 * c, vp, t1);
                    cross_m(t + 6 * c, ap, t2);
                    for (k = 0; k < 6; k++)
                        dv[k] = -t1[k];
                    cross_m(dv, vp, t1);
                    for (k = 0; k < 6; k++)
                        da[k] = -t2[k] - t1[k];
                }
            }
        }
    }
}

static void add6x6(double *dst, const double *src)
{
    int k;
    for (k = 0; k < 36; k++)
        dst[k] += src[k];
}

static void zero_block(double *A, int rows, int cols, int ld)
{
    int c;
    for (c = 0; c < cols; c++)
        memset(A + (size_t)c * (size_t)ld, 0, sizeof(double) * (size_t)rows);
}

int rbd_mass_matrix(const rbd_model *m, const double *p, const double *q, double *M, int ld,
                    double *work)
{
    workspace ws = carve(m, work);
    int i, d, c, e;
    world_forward(m, p, q, NULL, NULL, &ws);
    for (i = m->n_links - 1; i >= 0; i--) {
        int vi = m->v_index[i], nv = link_nv(m, i);
        for (c = 0; c < nv; c++)
            mv6(ws.IC + 36 * i, ws.s + 6 * (vi + c), ws.r1 + 6 * (vi + c));
        if (m->parent[i] >= 0)
            add6x6(ws.IC + 36 * m->parent[i], ws.IC + 36 * i);
    }
    zero_block(M, m->nv, m->nv, ld);
    for (d = 0; d < m->n_links; d++) {
        int vd = m->v_index[d], nd = link_nv(m, d);
        if (!nd)
            continue;
        for (i = d; i >= 0; i = m->parent[i]) {
            int vi = m->v_index[i], ni = link_nv(m, i);
            for (c = 0; c < nd; c++)
                for (e = 0; e < ni; e++) {
                    double x = dot6(ws.r1 + 6 * (vd + c), ws.s + 6 * (vi + e));
                    M[(size_t)(vi + e) * (size_t)ld + (size_t)(vd + c)] = x;
                    M[(size_t)(vd + c) * (size_t)ld + (size_t)(vi + e)] = x;
                }
        }
    }
    return RBD_OK;
}

int rbd_id_derivatives(const rbd_model *m, const double *p, const double *q,
                       const double *v, const double *a, double *tau,
                       double *dtau_dq, int ldq, double *dtau_dv, int ldv,
                       double *M, int ldm, double *work)
{
    workspace ws = carve(m, work);
    int i, d, c, e, k;
    world_forward(m, p, q, v, a, &ws);
    /* backward: composites, then per-coordinate rows and columns */
    for (i = m->n_links - 1; i >= 0; i--) {
        const double *IC = ws.IC + 36 * i, *BC = ws.BC + 36 * i, *F = ws.frc + 6 * i;
        int vi = m->v_index[i], nv = link_nv(m, i), qi = m->q_index[i], nq = link_nq(m, i);
        for (c = 0; c < nv; c++) {
            const double *s = ws.s + 6 * (vi + c);
            double t1[6], t2[6];
            if (tau)
                tau[vi + c] = dot6(s, F);
            mv6(IC, s, ws.r1 + 6 * (vi + c));        /* (s^T I^C)^T, I^C symmetric */
            mtv6(BC, s, ws.r2 + 6 * (vi + c));       /* (s^T B^C)^T */
            mv6(IC, ws.cv + 6 * (vi + c), t1);
            mv6(BC, s, t2);
            for (k = 0; k < 6; k++)
                ws.wv[6 * (vi + c) + k] = t1[k] + t2[k];
        }
        for (c = 0; c < nq; c++) {
            double *wq = ws.wq + 6 * (qi + c), t1[6], t2[6], t3[6];
            cross_f(wq, F, t1); /* wq holds the twist t until here */
            mv6(IC, ws.da + 6 * (qi + c), t2);
            mv6(BC, ws.dv + 6 * (qi + c), t3);
            for (k = 0; k < 6; k++)
                wq[k] = t1[k] + t2[k] + t3[k];
        }
        if (m->parent[i] >= 0) {
            int pa = m->parent[i];
            add6x6(ws.IC + 36 * pa, IC);
            add6x6(ws.BC + 36 * pa, BC);
            for (k = 0; k < 6; k++)
                ws.frc[6 * pa + k] += F[k];
        }
    }
    zero_block(dtau_dq, m->nv, m->nq, ldq);
    zero_block(dtau_dv, m->nv, m->nv, ldv);
    if (M)
        zero_block(M, m->nv, m->nv, ldm);
    /* every (descendant d, ancestor-or-self i) pair of links, O(1) per coordinate pair */
    for (d = 0; d < m->n_links; d++) {
        int vd = m->v_index[d], nvd = link_nv(m, d), qd = m->q_index[d], nqd = link_nq(m, d);
        if (!nvd)
            continue;
        for (i = d; i >= 0; i = m->parent[i]) {
            int vi = m->v_index[i], nvi = link_nv(m, i), qi = m->q_index[i], nqi = link_nq(m, i);
            if (!nvi)
                continue;
            if (nvd == 1 && nvi == 1 && nqd == 1 && nqi == 1) {
                /* the common pair of two 1-DOF joints, without the loops */
                const double *r1 = ws.r1 + 6 * vd, *r2 = ws.r2 + 6 * vd, *s = ws.s + 6 * vi;
                dtau_dq[(size_t)qi * (size_t)ldq + (size_t)vd] =
                    dot6(r1, ws.da + 6 * qi) + dot6(r2, ws.dv + 6 * qi);
                dtau_dv[(size_t)vi * (size_t)ldv + (size_t)vd] = dot6(r1, ws.cv + 6 * vi) + dot6(r2, s);
                if (M) {
                    double x = dot6(r1, s);
                    M[(size_t)vi * (size_t)ldm + (size_t)vd] = x;
                    M[(size_t)vd * (size_t)ldm + (size_t)vi] = x;
                }
                if (i != d) {
                    dtau_dq[(size_t)qd * (size_t)ldq + (size_t)vi] = dot6(s, ws.wq + 6 * qd);
                    dtau_dv[(size_t)vd * (size_t)ldv + (size_t)vi] = dot6(s, ws.wv + 6 * vd);
                }
                continue;
            }
            /* rows of d (in the subtree of i), columns of i */
            for (c = 0; c < nvd; c++) {
                const double *r1 = ws.r1 + 6 * (vd + c), *r2 = ws.r2 + 6 * (vd + c);
                size_t row = (size_t)(vd + c);
                for (e = 0; e < nqi; e++)
                    dtau_dq[(size_t)(qi + e) * (size_t)ldq + row] =
                        dot6(r1, ws.da + 6 * (qi + e)) + dot6(r2, ws.dv + 6 * (qi + e));
                for (e = 0; e < nvi; e++) {
                    dtau_dv[(size_t)(vi + e) * (size_t)ldv + row] =
                        dot6(r1, ws.cv + 6 * (vi + e)) + dot6(r2, ws.s + 6 * (vi + e));
                    if (M) {
                        double x = dot6(r1, ws.s + 6 * (vi + e));
                        M[(size_t)(vi + e) * (size_t)ldm + row] = x;
                        M[row * (size_t)ldm + (size_t)(vi + e)] = x;
                    }
                }
            }
            if (i == d)
                continue;
            /* rows of the strict ancestor i, columns of d */
            for (c = 0; c < nvi; c++) {
                const double *s = ws.s + 6 * (vi + c);
                size_t row = (size_t)(vi + c);
                for (e = 0; e < nqd; e++)
                    dtau_dq[(size_t)(qd + e) * (size_t)ldq + row] = dot6(s, ws.wq + 6 * (qd + e));
                for (e = 0; e < nvd; e++)
                    dtau_dv[(size_t)(vd + e) * (size_t)ldv + row] = dot6(s, ws.wv + 6 * (vd + e));
            }
        }
    }
    return RBD_OK;
}

/* ---- kinematic rows --------------------------------------------------------------- */

int rbd_kinematics(const rbd_model *m, const double *q, const double *v, const double *qd,
                   double *res)
{
    int i;
    for (i = 0; i < m->n_links; i++) {
        int qi = m->q_index[i], vi = m->v_index[i];
        if (qi < 0)
            continue;
        if (m->type[i] == RBD_FREE) {
            const double *qt = q + qi + 3, *w = v + vi;
            double R[9], Rv[3];
            quat_matrix(qt, R);
            mv3(R, v + vi + 3, Rv);
            res[qi] = qd[qi] - Rv[0];
            res[qi + 1] = qd[qi + 1] - Rv[1];
            res[qi + 2] = qd[qi + 2] - Rv[2];
            /* spatial.quat_rate: 0.5 quat (x) (0, w) */
            res[qi + 3] = qd[qi + 3] - 0.5 * (-qt[1] * w[0] - qt[2] * w[1] - qt[3] * w[2]);
            res[qi + 4] = qd[qi + 4] - 0.5 * (qt[0] * w[0] + qt[2] * w[2] - qt[3] * w[1]);
            res[qi + 5] = qd[qi + 5] - 0.5 * (qt[0] * w[1] + qt[3] * w[0] - qt[1] * w[2]);
            res[qi + 6] = qd[qi + 6] - 0.5 * (qt[0] * w[2] + qt[1] * w[1] - qt[2] * w[0]);
        } else {
            res[qi] = qd[qi] - v[vi];
        }
    }
    return RBD_OK;
}

int rbd_kinematics_jacobian(const rbd_model *m, const double *q, const double *v,
                            double *dq, int ldq, double *dv, int ldv)
{
    int i, r, c;
    zero_block(dq, m->nq, m->nq, ldq);
    zero_block(dv, m->nq, m->nv, ldv);
    for (i = 0; i < m->n_links; i++) {
        int qi = m->q_index[i], vi = m->v_index[i];
        if (qi < 0)
            continue;
        if (m->type[i] == RBD_FREE) {
            const double *qt = q + qi + 3, *w = v + vi;
            double qw = qt[0], qx = qt[1], qy = qt[2], qz = qt[3];
            double R[9], Rv[3];
            double s = 2.0 / (qw * qw + qx * qx + qy * qy + qz * qz);
            /* d(R x)/dq_k = w_k x (R x), w_k as in free_twists (J coordinates) */
            double wj[4][3] = {{-qx, -qy, -qz}, {qw, qz, -qy}, {-qz, qw, qx}, {qy, -qx, qw}};
            /* d quat_rate / d quat (rows: rate components, cols: w x y z), times 0.5 */
            double Wm[4][4] = {{0, -w[0], -w[1], -w[2]}, {w[0], 0, w[2], -w[1]},
                               {w[1], -w[2], 0, w[0]}, {w[2], w[1], -w[0], 0}};
            /* d quat_rate / d w, times 0.5 */
            double Qm[4][3] = {{-qx, -qy, -qz}, {qw, -qz, qy}, {qz, qw, -qx}, {-qy, qx, qw}};
            quat_matrix(qt, R);
            mv3(R, v + vi + 3, Rv);
            for (c = 0; c < 4; c++) {
                double wl[3], d3[3];
                wl[0] = s * wj[c][0], wl[1] = s * wj[c][1], wl[2] = s * wj[c][2];
                cross3(wl, Rv, d3);
                for (r = 0; r < 3; r++)
                    dq[(size_t)(qi + 3 + c) * (size_t)ldq + (size_t)(qi + r)] = -d3[r];
                for (r = 0; r < 4; r++)
                    dq[(size_t)(qi + 3 + c) * (size_t)ldq + (size_t)(qi + 3 + r)] = -0.5 * Wm[r][c];
            }
            for (r = 0; r < 3; r++)
                for (c = 0; c < 3; c++)
                    dv[(size_t)(vi + 3 + c) * (size_t)ldv + (size_t)(qi + r)] = -R[3 * r + c];
            for (r = 0; r < 4; r++)
                for (c = 0; c < 3; c++)
                    dv[(size_t)(vi + c) * (size_t)ldv + (size_t)(qi + 3 + r)] = -0.5 * Qm[r][c];
        } else {
            dv[(size_t)vi * (size_t)ldv + (size_t)qi] = -1.0;
        }
    }
    return RBD_OK;
}

/* ---- poses, markers, energy --------------------------------------------------------- */

int rbd_poses(const rbd_model *m, const double *p, const double *q, double *R, double *pos,
              double *work)
{
    int i;
    (void)work;
    for (i = 0; i < m->n_links; i++) {
        double Rpc[9], r[3], I3[9], z3[3] = {0, 0, 0};
        const double *R0p = I3, *p0p = z3;
        int par = m->parent[i];
        eye3(I3);
        if (par >= 0)
            R0p = R + 9 * par, p0p = pos + 3 * par;
        local_transform(m, p, i, q, Rpc, r);
        mm3(R0p, Rpc, R + 9 * i);
        mv3(R0p, r, pos + 3 * i);
        pos[3 * i] += p0p[0], pos[3 * i + 1] += p0p[1], pos[3 * i + 2] += p0p[2];
    }
    return RBD_OK;
}

int rbd_markers(const rbd_model *m, const double *p, const double *q, double *xyz,
                double *work)
{
    workspace ws = carve(m, work);
    int k;
    rbd_poses(m, p, q, ws.R0, ws.p0, NULL);
    for (k = 0; k < m->n_markers; k++) {
        int l = m->marker_link[k];
        mv3(ws.R0 + 9 * l, m->marker_pos + 3 * k, xyz + 3 * k);
        xyz[3 * k] += ws.p0[3 * l];
        xyz[3 * k + 1] += ws.p0[3 * l + 1];
        xyz[3 * k + 2] += ws.p0[3 * l + 2];
    }
    return RBD_OK;
}

int rbd_energy(const rbd_model *m, const double *p, const double *q, const double *v,
               double *kinetic, double *potential, double *work)
{
    workspace ws = carve(m, work);
    double g[3], ke = 0.0, pe = 0.0;
    int i;
    g[0] = p[m->p_gravity[0]], g[1] = p[m->p_gravity[1]], g[2] = p[m->p_gravity[2]];
    body_sweep(m, p, q, v, NULL, &ws);
    rbd_poses(m, p, q, ws.R0, ws.p0, NULL);
    for (i = 0; i < m->n_links; i++) {
        body_inertia b;
        double h[6], c[3];
        link_inertia(m, p, i, &b);
        inertia_times(&b, ws.vel + 6 * i, h);
        ke += 0.5 * dot6(ws.vel + 6 * i, h);
        mv3(ws.R0 + 9 * i, b.com, c);
        c[0] += ws.p0[3 * i], c[1] += ws.p0[3 * i + 1], c[2] += ws.p0[3 * i + 2];
        pe -= b.mass * dot3(g, c);
    }
    *kinetic = ke;
    *potential = pe;
    return RBD_OK;
}
