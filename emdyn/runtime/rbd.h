/*
 * rbd.h -- exact rigid-body terms of an emdyn kinematic tree from data tables:
 * inverse dynamics, mass matrix, their exact partial derivatives, the
 * kinematic rows q' - G(q) v, world poses, marker positions and energies.
 *
 * It evaluates exactly the mechanics emdyn builds symbolically in
 * emdyn/mechanics/dynamics.py (same frames, coordinates and parameters), so a
 * model's generated C can carry the tree as tables (emdyn/codegen/rbd_tables.py)
 * instead of expanded CasADi expressions whose size grows with n^2..n^3.
 *
 * Conventions (those of emdyn/mechanics/dynamics.py and spatial.py):
 *   - links ordered parents-first; parent[i] < i, -1 for world;
 *   - joint i: parent_frame (R_pj, p_pj in the parent body frame), child_frame
 *     (R_cj, p_cj in the child body frame), axis in the joint frame;
 *     child pose T_PC(q) = parent_frame * M(q) * child_frame^-1;
 *   - revolute / prismatic: one coordinate; free: q = (position of J' in J (3),
 *     quaternion (w, x, y, z) of J -> J', normalised inside), v = (w, v) of the
 *     child in child coordinates; fixed (and locked = fixed at q_lock): none;
 *   - spatial pairs (w, v), v the velocity of the body-frame origin; gravity
 *     enters as the base acceleration -g;
 *   - rotations are row-major 3x3 (columns = the frame's axes);
 *   - matrices returned are dense, column-major, with a leading dimension.
 *
 * Algorithms:
 *   rbd_id            recursive Newton-Euler in body coordinates, the same
 *                     sweep as dynamics.inverse_dynamics (O(n));
 *   rbd_mass_matrix   composite rigid bodies in world coordinates (O(n d));
 *   rbd_id_derivatives  tau, M, dtau/dq and dtau/dv in one pass: the analytic
 *                     recursive derivatives of Carpentier & Mansard ("Analytical
 *                     derivatives of rigid body dynamics algorithms", RSS 2018),
 *                     re-derived for these conventions in rbd.c: one forward
 *                     sweep, one backward sweep of composite world-frame 6x6
 *                     quantities, then O(1) work per (ancestor, descendant)
 *                     pair of coordinates.  dtau/dq is with respect to the
 *                     coordinates as stored (a free joint's 7, quaternion
 *                     included, through its normalised rotation matrix).
 *
 * C99, libm only, no global state, no allocation: every function with a work
 * argument takes a caller-owned workspace of rbd_work_size(model) doubles.
 * The evaluation functions return RBD_OK and do not validate the tables:
 * call rbd_check once per model (it returns RBD_BAD_INPUT for malformed ones).
 * Compile with -O2 or higher (the runtime library is built at -O3, emdyn/codegen/build.py):
 * -Os makes the derivative pass markedly slower on small trees (benchmarks/README.md,
 * "Design measurements: Kernel optimisation level").
 */
#ifndef EMDYN_RBD_H
#define EMDYN_RBD_H

#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Joint types (stable values; emdyn/codegen/rbd_tables.py reads them from here). A locked
 * revolute or prismatic joint keeps its type with q_index = -1 and its position q_lock. */
enum { RBD_FIXED = 0, RBD_REVOLUTE = 1, RBD_PRISMATIC = 2, RBD_FREE = 3 };

/* Slots of a link's parameter offsets p_index[RBD_NPAR * i + slot]: which entry
 * of emdyn's parameter vector p holds each number. */
enum {
    RBD_P_MASS = 0,
    RBD_P_COM = 1,         /* x, y, z: slots 1..3 */
    RBD_P_INERTIA = 4,     /* xx, yy, zz, xy, xz, yz about the com: slots 4..9 */
    RBD_P_PARENT_POS = 10, /* parent_frame.position x, y, z: slots 10..12 */
    RBD_P_CHILD_POS = 13,  /* child_frame.position x, y, z: slots 13..15 */
    RBD_NPAR = 16
};

enum { RBD_OK = 0, RBD_BAD_INPUT = -1 };

typedef struct {
    int n_links, nq, nv;
    const int *parent;        /* n_links: parent link, -1 = world */
    const int *type;          /* n_links: RBD_* */
    const int *q_index;       /* n_links: first q coordinate, -1 if none */
    const int *v_index;       /* n_links: first v coordinate, -1 if none */
    const double *axis;       /* 3 n_links: joint axis in the joint frame */
    const double *R_pj;       /* 9 n_links: parent_frame rotation */
    const double *R_cj;       /* 9 n_links: child_frame rotation */
    const double *q_lock;     /* n_links: position of a locked joint (else 0) */
    const int *p_index;       /* RBD_NPAR n_links: offsets into p */
    const int *p_gravity;     /* 3: offsets of gravity x, y, z in p */
    int n_markers;
    const int *marker_link;   /* n_markers */
    const double *marker_pos; /* 3 n_markers: position in the body frame [m] */
} rbd_model;

/* Doubles of workspace every function below with a work argument needs (the same
 * for all). */
size_t rbd_work_size(const rbd_model *m);

/* 0 if the tables are consistent (parents-first, coordinate slices in range,
 * parameter offsets non-negative), RBD_BAD_INPUT otherwise.  The evaluation
 * functions do not re-check; call this once per model. */
int rbd_check(const rbd_model *m, int np);

/* tau = ID(q, v, a) (nv) [N m or N], gravity and velocity products included. */
int rbd_id(const rbd_model *m, const double *p, const double *q, const double *v,
           const double *a, double *tau, double *work);

/* M(q) = dID/da, nv x nv, column-major with leading dimension ld (>= nv);
 * both triangles written. */
int rbd_mass_matrix(const rbd_model *m, const double *p, const double *q, double *M, int ld,
                    double *work);

/* In one pass: tau (nv, may be NULL), dtau/dq (nv x nq, leading dimension ldq),
 * dtau/dv (nv x nv, ldv) and M = dtau/da (nv x nv, ldm; may be NULL).  Every
 * entry of the three matrices is written (zeros between unrelated branches). */
int rbd_id_derivatives(const rbd_model *m, const double *p, const double *q,
                       const double *v, const double *a, double *tau,
                       double *dtau_dq, int ldq, double *dtau_dv, int ldv,
                       double *M, int ldm, double *work);

/* Kinematic rows res = q' - G(q) v (nq). */
int rbd_kinematics(const rbd_model *m, const double *q, const double *v, const double *qd,
                   double *res);

/* Their Jacobians: d(res)/dq (nq x nq, ldq) and d(res)/dv (nq x nv, ldv), every
 * entry written; d(res)/dq' is the identity. */
int rbd_kinematics_jacobian(const rbd_model *m, const double *q, const double *v,
                            double *dq, int ldq, double *dv, int ldv);

/* World poses: R (9 per link, row-major body -> world) and origin (3 per link). */
int rbd_poses(const rbd_model *m, const double *p, const double *q, double *R, double *pos,
              double *work);

/* World positions of the markers (3 per marker). */
int rbd_markers(const rbd_model *m, const double *p, const double *q, double *xyz,
                double *work);

/* Kinetic and gravitational potential energy of the bodies [J]. */
int rbd_energy(const rbd_model *m, const double *p, const double *q, const double *v,
               double *kinetic, double *potential, double *work);

#ifdef __cplusplus
}
#endif

#endif /* EMDYN_RBD_H */
