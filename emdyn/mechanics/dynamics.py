"""Recursive relative-coordinate kinematics and Newton-Euler inverse dynamics (symbolic).

The seed's equations of motion ``F = B^T (M Y' - Q)`` (Eq. 9, 16) are evaluated without
forming ``B`` or the mass matrix: a forward sweep propagates body velocities and
accelerations from parent to child (``Y = B q'``, Eq. 1), a backward sweep accumulates
body forces and projects them on the joint axes (``B^T``). The result ``ID(q, v, a)`` is
O(n); its Jacobian with respect to ``a`` is the mass matrix, which the Newton matrix
gets by automatic differentiation, so no mass-matrix inverse is ever formed.

Gravity enters as a fictitious base acceleration ``-g`` (Featherstone 2008, §5.3), so
``ID`` includes the gravity generalized forces.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from emdyn.mechanics import spatial as sp
from emdyn.mechanics.tree import KinematicTree, TreeLink


@dataclass(frozen=True)
class LinkSymbols:
    """Parameter symbols of one link (body inertia and joint frame offsets)."""

    mass: object
    com: object
    inertia: object
    parent_offset: object   # parent_frame.position, in the parent body frame [m]
    child_offset: object    # child_frame.position, in the child body frame [m]


def declare_link_parameters(tree: KinematicTree, params) -> tuple:
    """Declare each link's inertial and geometric parameters in ``params``."""
    out = []
    for lk in tree.links:
        b, j = lk.body, lk.joint
        pre = f"bodies.{b.name}"
        mass = params.add(f"{pre}.mass", b.mass, "kg", "nonnegative")
        com = params.vec3(f"{pre}.com", b.com, "m")
        inertia = np.array(b.inertia)
        per_mass = f"{pre}.mass" if b.inertia_from_shape else ""  # a shape's inertia scales with its mass
        ent = {k: params.add(f"{pre}.inertia.{k}", inertia[i, k2], "kg*m^2", per_mass=per_mass)
               for k, (i, k2) in {"xx": (0, 0), "yy": (1, 1), "zz": (2, 2),
                                  "xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}.items()}
        inertia = ca.vertcat(
            ca.horzcat(ent["xx"], ent["xy"], ent["xz"]),
            ca.horzcat(ent["xy"], ent["yy"], ent["yz"]),
            ca.horzcat(ent["xz"], ent["yz"], ent["zz"]),
        )
        po = params.vec3(f"joints.{j.name}.parent_frame.position", j.parent_frame.position, "m")
        co = params.vec3(f"joints.{j.name}.child_frame.position", j.child_frame.position, "m")
        out.append(LinkSymbols(mass, com, inertia, po, co))
    return tuple(out)


@dataclass(frozen=True)
class JointKinematics:
    """One joint at (q, v, a), in child coordinates.

    Attributes
    ----------
    E, r : transform parent -> child (see :mod:`emdyn.mechanics.spatial`)
    S : tuple of (s_w, s_v)
        Motion-subspace columns, one per joint velocity coordinate (constant in the child
        frame for every joint type used here, so no ``S'`` term arises).
    columns : tuple of (int, float)
        For each column of ``S``: the entry of v it multiplies and the factor (1, or a
        mimic joint's multiplier on the coordinate of the joint it mimics).
    wj, vj, aw, av : the joint's velocity ``S v_j`` and acceleration ``S a_j``
    R_motion : the joint's own rotation J -> J'
    """

    E: object
    r: object
    S: tuple
    columns: tuple
    wj: object
    vj: object
    aw: object
    av: object
    R_motion: object


def joint_kinematics(lk: TreeLink, ls: LinkSymbols, q, v, a) -> JointKinematics:
    """Pose and motion subspace of one joint at (q, v, a) (full vectors)."""
    j = lk.joint
    Rpj = ca.DM(np.array(j.parent_frame.rotation))
    Rcj = ca.DM(np.array(j.child_frame.rotation))
    axis = np.array(j.axis, dtype=float)
    zero = ca.DM.zeros(3, 1)
    S: tuple = ()
    columns: tuple = ()
    if lk.nq == 0 and lk.mimic is None:  # fixed, or locked at q0
        qj = j.q0[0] if j.q0 else 0.0
        if j.type == "revolute":
            Rm, pm = sp.axis_angle(axis, qj), zero
        elif j.type == "prismatic":
            Rm, pm = ca.DM.eye(3), ca.DM(axis * qj)
        else:
            Rm, pm = ca.DM.eye(3), zero
    elif j.type in ("revolute", "prismatic"):
        if lk.mimic is not None:  # q = multiplier * q_leader + offset: the leader's coordinate moves it
            q_lead, v_lead, mult, offset = lk.mimic
            qj = mult * q[q_lead] + offset
            columns = ((v_lead, mult),)
        else:
            qj = q[lk.q_index]
        a_c = Rcj @ ca.DM(axis)  # axis in child coordinates
        if j.type == "revolute":
            Rm, pm = sp.axis_angle(axis, qj), zero
            # child origin moves on a circle about the joint point child_offset
            S = ((a_c, sp.cross(ls.child_offset, a_c)),)
        else:
            Rm, pm = ca.DM.eye(3), ca.DM(axis) * qj
            S = ((zero, a_c),)
    else:  # free: q = (position in J, quaternion J->C), v = (w, v) of C in C coordinates
        qs = q[lk.q_index:lk.q_index + 7]
        Rm, pm = sp.quat_matrix(qs[3], qs[4], qs[5], qs[6]), qs[0:3]
        e = [ca.DM([1.0 if i == k else 0.0 for i in range(3)]) for k in range(3)]
        S = tuple((e[k], zero) for k in range(3)) + tuple((zero, e[k]) for k in range(3))
    if not columns:
        columns = tuple((lk.v_index + k, 1.0) for k in range(len(S)))
    wj = vj = aw = av = zero
    for (s_w, s_v), (index, scale) in zip(S, columns):
        vk, ak = v[index], a[index]
        if scale != 1.0:
            vk, ak = scale * vk, scale * ak
        wj, vj, aw, av = wj + s_w * vk, vj + s_v * vk, aw + s_w * ak, av + s_v * ak
    R_pc = Rpj @ Rm @ Rcj.T
    r = ls.parent_offset + Rpj @ (pm - Rm @ (Rcj.T @ ls.child_offset))
    return JointKinematics(R_pc.T, r, S, columns, wj, vj, aw, av, Rm)


@dataclass(frozen=True)
class LinkState:
    """World pose and body-frame velocity/acceleration of one link."""

    R: object   # body -> world rotation
    p: object   # body origin in world [m]
    w: object
    v: object
    aw: object
    av: object
    joint: JointKinematics


def forward_sweep(tree: KinematicTree, links, q, v, a, gravity) -> list:
    """Parent-to-child sweep (seed Eq. 1: Y = B q'): poses, velocities, accelerations.

    The base acceleration is ``-gravity`` so that accelerations carry gravity.
    """
    out: list[LinkState] = []
    zero = ca.DM.zeros(3, 1)
    for lk, ls in zip(tree.links, links):
        jk = joint_kinematics(lk, ls, q, v, a)
        if lk.parent < 0:
            Rp, pp, wp, vp, awp, avp = ca.DM.eye(3), zero, zero, zero, zero, -gravity
        else:
            s = out[lk.parent]
            Rp, pp, wp, vp, awp, avp = s.R, s.p, s.w, s.v, s.aw, s.av
        w_in, v_in = sp.motion_to_child(jk.E, jk.r, wp, vp)
        w, vel = w_in + jk.wj, v_in + jk.vj
        aw_in, av_in = sp.motion_to_child(jk.E, jk.r, awp, avp)
        cw, cv = sp.cross_motion(w, vel, jk.wj, jk.vj)  # velocity-product term v x S q'
        out.append(LinkState(Rp @ jk.E.T, pp + Rp @ jk.r, w, vel, aw_in + jk.aw + cw, av_in + jk.av + cv, jk))
    return out


def inverse_dynamics(tree: KinematicTree, links, q, v, a, gravity):
    """Generalized forces ``ID(q, v, a)`` [N m or N] that produce accelerations ``a``
    against gravity and velocity products (recursive Newton-Euler)."""
    states = forward_sweep(tree, links, q, v, a, gravity)
    n_f = [None] * len(tree.links)
    for i, (ls, st) in enumerate(zip(links, states)):
        hn, hf = sp.inertia_times(ls.mass, ls.com, ls.inertia, st.w, st.v)
        in_, if_ = sp.inertia_times(ls.mass, ls.com, ls.inertia, st.aw, st.av)
        cn, cf = sp.cross_force(st.w, st.v, hn, hf)
        n_f[i] = (in_ + cn, if_ + cf)
    tau = [None] * tree.nv
    for i in reversed(range(len(tree.links))):
        lk, st = tree.links[i], states[i]
        n, f = n_f[i]
        for (s_w, s_v), (index, scale) in zip(st.joint.S, st.joint.columns):  # B^T: project on the axes
            term = ca.dot(s_w, n) + ca.dot(s_v, f)
            if scale != 1.0:  # a mimic joint's share of its leader's generalized force
                term = scale * term
            tau[index] = term if tau[index] is None else tau[index] + term
        if lk.parent >= 0:
            pn, pf = sp.force_to_parent(st.joint.E, st.joint.r, n, f)
            on, of = n_f[lk.parent]
            n_f[lk.parent] = (on + pn, of + pf)
    return ca.vertcat(*tau) if tau else ca.SX(0, 1)


def kinematic_rows(tree: KinematicTree, q, v, qd):
    """Residual rows ``q' - G(q) v`` (``G = I`` but for free joints' quaternions)."""
    rows = []
    for lk in tree.links:
        if lk.nq == 0:
            continue
        if lk.joint.type == "free":
            qs = q[lk.q_index:lk.q_index + 7]
            qds = qd[lk.q_index:lk.q_index + 7]
            vs = v[lk.v_index:lk.v_index + 6]
            Rm = sp.quat_matrix(qs[3], qs[4], qs[5], qs[6])
            rows += [qds[0:3] - Rm @ vs[3:6], qds[3:7] - sp.quat_rate(qs[3:7], vs[0:3])]
        else:
            rows.append(qd[lk.q_index] - v[lk.v_index])
    return ca.vertcat(*rows) if rows else ca.SX(0, 1)


def energies(tree: KinematicTree, links, states, gravity):
    """Kinetic and gravitational potential energy [J] of the bodies."""
    ke = 0
    pe = 0
    for ls, st in zip(links, states):
        hn, hf = sp.inertia_times(ls.mass, ls.com, ls.inertia, st.w, st.v)
        ke += 0.5 * (ca.dot(st.w, hn) + ca.dot(st.v, hf))
        pe -= ls.mass * ca.dot(gravity, st.p + st.R @ ls.com)
    return ke, pe


def momentum(tree: KinematicTree, links, states):
    """Total linear momentum [kg m/s] and angular momentum about the world origin
    [kg m^2/s] of the bodies, in world coordinates.

    Rotor inertia enters the model through the joint coordinate's relative rate only, so
    it carries no momentum conjugate to a global translation or rotation: with internal
    forces only, these two vectors are exactly conserved (Noether), the test of a
    floating base.
    """
    lin = ca.DM.zeros(3, 1)
    ang = ca.DM.zeros(3, 1)
    for ls, st in zip(links, states):
        hn, hf = sp.inertia_times(ls.mass, ls.com, ls.inertia, st.w, st.v)
        f_w = st.R @ hf
        lin = lin + f_w
        ang = ang + st.R @ hn + sp.cross(st.p, f_w)
    return lin, ang
