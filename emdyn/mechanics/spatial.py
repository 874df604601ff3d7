"""Spatial-vector algebra on 3-vector pairs, for CasADi SX/MX or numpy alike.

Motion vectors are pairs ``(w, v)``: angular velocity and the linear velocity of the
frame origin, in the frame's coordinates; force vectors are ``(n, f)``: moment about the
origin and force. This is Featherstone's Plücker algebra ("Rigid Body Dynamics
Algorithms", 2008, ch. 2) written on pairs so that generated code holds no 6x6 zeros.

A transform from parent frame P to child frame C is ``(E, r)``: ``E`` rotates P
coordinates into C coordinates (``E = R_PC^T``) and ``r`` is C's origin in P coordinates.
"""

from __future__ import annotations

import casadi as ca


def cross(a, b):
    """a x b for 3-vectors (casadi column vectors)."""
    return ca.vertcat(a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def skew(a):
    """The matrix ``[a]x`` with ``[a]x b = a x b``."""
    return ca.vertcat(
        ca.horzcat(0, -a[2], a[1]),
        ca.horzcat(a[2], 0, -a[0]),
        ca.horzcat(-a[1], a[0], 0),
    )


def axis_angle(axis, angle):
    """Rotation matrix about a constant unit ``axis`` (3 floats) by ``angle`` [rad] (Rodrigues)."""
    k = ca.DM(axis)
    kx = skew(k)
    return ca.DM.eye(3) + ca.sin(angle) * kx + (1 - ca.cos(angle)) * (kx @ kx)


def quat_matrix(qw, qx, qy, qz):
    """Rotation of the quaternion (w, x, y, z), normalised inside so that drift of its norm
    does not scale the body."""
    n2 = qw * qw + qx * qx + qy * qy + qz * qz
    s = 2 / n2
    return ca.vertcat(
        ca.horzcat(1 - s * (qy * qy + qz * qz), s * (qx * qy - qw * qz), s * (qx * qz + qw * qy)),
        ca.horzcat(s * (qx * qy + qw * qz), 1 - s * (qx * qx + qz * qz), s * (qy * qz - qw * qx)),
        ca.horzcat(s * (qx * qz - qw * qy), s * (qy * qz + qw * qx), 1 - s * (qx * qx + qy * qy)),
    )


def quat_rate(quat, w):
    """d/dt of a unit quaternion (w, x, y, z) for body-frame angular velocity ``w``:
    ``0.5 * quat (x) (0, w)``."""
    qw, qx, qy, qz = quat[0], quat[1], quat[2], quat[3]
    return 0.5 * ca.vertcat(
        -qx * w[0] - qy * w[1] - qz * w[2],
        qw * w[0] + qy * w[2] - qz * w[1],
        qw * w[1] + qz * w[0] - qx * w[2],
        qw * w[2] + qx * w[1] - qy * w[0],
    )


def motion_to_child(E, r, w, v):
    """Transform a motion vector from parent to child coordinates: ``X (w, v)``."""
    return E @ w, E @ (v + cross(w, r))


def force_to_parent(E, r, n, f):
    """Transform a force vector from child to parent coordinates: ``X^T (n, f)``."""
    fp = E.T @ f
    return E.T @ n + cross(r, fp), fp


def cross_motion(w, v, w2, v2):
    """Spatial motion cross product ``(w, v) x_m (w2, v2)``."""
    return cross(w, w2), cross(w, v2) + cross(v, w2)


def cross_force(w, v, n, f):
    """Spatial force cross product ``(w, v) x_f (n, f)``."""
    return cross(w, n) + cross(v, f), cross(w, f)


def inertia_times(mass, com, inertia_c, w, v):
    """Spatial momentum ``I (w, v)`` of a body with mass [kg], centre of mass ``com`` [m]
    and inertia about it ``inertia_c`` [kg m^2], all in the body frame."""
    f = mass * (v + cross(w, com))
    return inertia_c @ w + cross(com, f), f
