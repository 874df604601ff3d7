"""Test-only: the same mechanism built in Pinocchio, an independent rigid-body library.

Pinocchio attaches each body to its joint's moving frame J'; emdyn attaches the joint to
body frames through ``parent_frame`` (J in P) and ``child_frame`` (J' in C). So a link's
joint placement in Pinocchio is ``inv(child_frame of the parent) * parent_frame`` and
its inertia is the body's, moved by ``inv(child_frame)``.

Coordinates differ only for free joints: Pinocchio's q is (x, y, z, qx, qy, qz, qw) and
v is (linear, angular) in the child frame; emdyn's q is (x, y, z, qw, qx, qy, qz) and v
is (angular, linear). :func:`to_pin` maps emdyn (q, v, a) to Pinocchio's.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin


def _se3(frame):
    return pin.SE3(np.array(frame.rotation), np.array(frame.position))


def build(model):
    """Pinocchio model (and the emdyn link -> Pinocchio joint id map) of an emdyn Model."""
    spec, tree = model.spec, model.tree
    pm = pin.Model()
    pm.gravity = pin.Motion(np.array(spec.gravity), np.zeros(3))
    jid = {}
    for i, lk in enumerate(tree.links):
        j, b = lk.joint, lk.body
        parent_id = 0 if lk.parent < 0 else jid[lk.parent]
        placement = _se3(j.parent_frame)
        if lk.parent >= 0:
            placement = _se3(tree.links[lk.parent].joint.child_frame).inverse() * placement
        if lk.nq == 0:
            # fixed or locked: fold the constant joint motion into the placement of a
            # fixed 'joint' modelled as a zero-range revolute we never move
            motion = pin.SE3.Identity()
            if j.type == "revolute":
                motion = pin.SE3(pin.AngleAxis(j.q0[0], np.array(j.axis)).matrix(), np.zeros(3))
            elif j.type == "prismatic":
                motion = pin.SE3(np.eye(3), np.array(j.axis) * j.q0[0])
            placement = placement * motion
            jm = pin.JointModelRevoluteUnaligned(np.array([0.0, 0.0, 1.0]))
            fixed = True
        elif j.type == "revolute":
            jm, fixed = pin.JointModelRevoluteUnaligned(np.array(j.axis)), False
        elif j.type == "prismatic":
            jm, fixed = pin.JointModelPrismaticUnaligned(np.array(j.axis)), False
        else:
            jm, fixed = pin.JointModelFreeFlyer(), False
        jid[i] = pm.addJoint(parent_id, jm, placement, f"{j.name}{'_fixed' if fixed else ''}")
        inertia = pin.Inertia(b.mass, np.array(b.com), np.array(b.inertia))
        inertia = _se3(j.child_frame).inverse().act(inertia)
        pm.appendBodyToJoint(jid[i], inertia, pin.SE3.Identity())
    return pm


def to_pin(model, pm, q, v, a):
    """emdyn (q, v, a) -> Pinocchio (q, v, a); fixed joints get zero coordinates."""
    qs, vs, as_ = [], [], []
    for lk in model.tree.links:
        if lk.nq == 0:
            qs.append([0.0])
            vs.append([0.0])
            as_.append([0.0])
        elif lk.joint.type == "free":
            qq = q[lk.q_index:lk.q_index + 7]
            quat = np.array(qq[3:7]) / np.linalg.norm(qq[3:7])
            qs.append(list(qq[0:3]) + [quat[1], quat[2], quat[3], quat[0]])
            vv, aa = v[lk.v_index:lk.v_index + 6], a[lk.v_index:lk.v_index + 6]
            vs.append(list(vv[3:6]) + list(vv[0:3]))
            as_.append(list(aa[3:6]) + list(aa[0:3]))
        else:
            qs.append([q[lk.q_index]])
            vs.append([v[lk.v_index]])
            as_.append([a[lk.v_index]])
    return (np.concatenate(qs), np.concatenate(vs), np.concatenate(as_))


def from_pin_tau(model, tau_pin):
    """Pinocchio generalized forces -> emdyn's order (drop fixed joints, swap free halves)."""
    out, k = [], 0
    for lk in model.tree.links:
        if lk.nq == 0:
            k += 1
        elif lk.joint.type == "free":
            t = tau_pin[k:k + 6]
            out += list(t[3:6]) + list(t[0:3])
            k += 6
        else:
            out.append(tau_pin[k])
            k += 1
    return np.array(out)


def velocity_map(model):
    """Matrix P with v_pin = P v_emdyn (fixed joints get zero rows)."""
    rows, cols = [], model.tree.nv
    for lk in model.tree.links:
        if lk.nq == 0:
            rows.append(np.zeros(cols))
        elif lk.joint.type == "free":
            block = np.zeros((6, cols))
            for r, c in enumerate([3, 4, 5, 0, 1, 2]):
                block[r, lk.v_index + c] = 1.0
            rows += list(block)
        else:
            row = np.zeros(cols)
            row[lk.v_index] = 1.0
            rows.append(row)
    return np.array(rows)


class UrdfMap:
    """emdyn (q, v, a) <-> the coordinates of Pinocchio's model of the same URDF, by joint
    name (Pinocchio merges fixed joints too; its continuous joints hold (cos, sin); its
    free-flyer root is the emdyn free joint ``root_joint``; its mimic joints have no
    coordinates of their own)."""

    def __init__(self, model, pm):
        self.model, self.pm = model, pm
        names = model.state_names
        self.pairs = []  # (pin joint, emdyn q index, emdyn v index)
        for jid in range(1, pm.njoints):
            jm, name = pm.joints[jid], pm.names[jid]
            if jm.nv == 0:  # a mimic joint: its leader's coordinate moves it
                continue
            if jm.nv == 6:
                lk = model.tree.link_of_joint(name)
                self.pairs.append((jm, lk.q_index, lk.v_index))
            else:
                self.pairs.append((jm, names.index(f"{name}.q"), names.index(f"{name}.qd") - model.tree.nq))
        self.P = np.zeros((pm.nv, model.tree.nv))
        for jm, _, vi in self.pairs:
            if jm.nv == 6:
                for r, c in enumerate([3, 4, 5, 0, 1, 2]):
                    self.P[jm.idx_v + r, vi + c] = 1.0
            else:
                self.P[jm.idx_v, vi] = 1.0

    def q(self, q):
        qp = np.zeros(self.pm.nq)
        for jm, qi, _ in self.pairs:
            if jm.nv == 6:
                x = q[qi:qi + 7]
                quat = x[3:7] / np.linalg.norm(x[3:7])
                qp[jm.idx_q:jm.idx_q + 7] = list(x[0:3]) + [quat[1], quat[2], quat[3], quat[0]]
            elif jm.nq == 2:
                qp[jm.idx_q:jm.idx_q + 2] = np.cos(q[qi]), np.sin(q[qi])
            else:
                qp[jm.idx_q] = q[qi]
        return qp

    def v(self, v):
        return self.P @ v

    def tau(self, tau_pin):
        return self.P.T @ tau_pin
