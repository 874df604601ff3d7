"""Cut-joint closure constraints of kinematic loops (seed Eq. 5, 9-11, 16, 21).

A cut joint between bodies P and C removes a tree edge: instead of coordinates it
contributes constraints ``Phi(q) = 0`` saying that its two frames J (on P) and J' (on C)
move only as the joint allows. Rows, with the relative pose of J' in J as
``(R, p) = (R_wJ^T R_wJ', R_wJ^T (p_wJ' - p_wJ))``:

- revolute about ``a``: ``p = 0`` (rows ``x y z``) and ``e1.R a = e2.R a = 0``
  (``tilt1 tilt2``, with e1, e2 perpendicular to a): the axes stay aligned;
- prismatic along ``a``: ``e1.p = e2.p = 0`` (``x y`` across the axis) and
  ``vee(R - R^T)/2 = 0`` (``rx ry rz``): no relative rotation;
- fixed: ``p = 0`` and ``vee(R - R^T)/2 = 0``.

Planar loops make some rows identically redundant (a four-bar's out-of-plane rows):
:func:`independent_rows` keeps a maximal independent subset at the assembled start and
the model reports the rest. All rows still enter the constraint-violation outputs.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from emdyn.spec.schema import WORLD

#: Relative size below which a row's residual after projection on the kept rows counts
#: as dependent (rank decision of the row selection).
RANK_TOL = 1e-9


@dataclass(frozen=True)
class CutRows:
    """All closure rows of one cut joint.

    Attributes
    ----------
    joint : spec Joint (cut)
    names : tuple of str
        Row names (``x``, ``tilt1``, ``rz``...).
    phi : SX
        The rows, a column of len(names) expressions of q and parameters.
    """

    joint: object
    names: tuple
    phi: object


def perpendicular_pair(axis) -> tuple:
    """Two unit vectors completing ``axis`` to an orthonormal basis."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    helper = np.eye(3)[np.argmin(np.abs(a))]
    e1 = np.cross(a, helper)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(a, e1)


def _vee_skew(R):
    """Half the skew part of R as a vector: zero iff R is a rotation by 0 (or pi)."""
    return 0.5 * ca.vertcat(R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1])


def cut_rows(spec, tree, states, params) -> tuple:
    """Closure rows of every cut joint, from the link poses of a forward sweep.

    Parameters
    ----------
    states : list of LinkState
        :func:`emdyn.mechanics.dynamics.forward_sweep` output (world poses R, p).
    params : ParameterBuilder
        The cut joints' frame offsets become parameters like a tree joint's.
    """
    pose = {lk.body.name: (st.R, st.p) for lk, st in zip(tree.links, states)}
    pose[WORLD] = (ca.DM.eye(3), ca.DM.zeros(3, 1))
    out = []
    for j in spec.cut_joints:
        po = params.vec3(f"joints.{j.name}.parent_frame.position", j.parent_frame.position, "m")
        co = params.vec3(f"joints.{j.name}.child_frame.position", j.child_frame.position, "m")
        Rp, pp = pose[j.parent]
        Rc, pc = pose[j.child]
        RJ = Rp @ ca.DM(np.array(j.parent_frame.rotation))
        RJc = Rc @ ca.DM(np.array(j.child_frame.rotation))
        p_rel = RJ.T @ ((pc + Rc @ co) - (pp + Rp @ po))
        R_rel = RJ.T @ RJc
        if j.type == "revolute":
            e1, e2 = perpendicular_pair(j.axis)
            turned = R_rel @ ca.DM(list(j.axis))
            names = ("x", "y", "z", "tilt1", "tilt2")
            phi = ca.vertcat(p_rel, ca.dot(ca.DM(e1), turned), ca.dot(ca.DM(e2), turned))
        elif j.type == "prismatic":
            e1, e2 = perpendicular_pair(j.axis)
            names = ("u", "v", "rx", "ry", "rz")
            phi = ca.vertcat(ca.dot(ca.DM(e1), p_rel), ca.dot(ca.DM(e2), p_rel), _vee_skew(R_rel))
        elif j.type == "fixed":
            names = ("x", "y", "z", "rx", "ry", "rz")
            phi = ca.vertcat(p_rel, _vee_skew(R_rel))
        else:  # the loader rejects free cut joints
            raise ValueError(f"cut joint {j.name}: type {j.type} cannot close a loop")
        out.append(CutRows(j, names, phi))
    return tuple(out)


def independent_rows(J: np.ndarray, tol: float = RANK_TOL) -> list:
    """Indices of a maximal set of linearly independent rows of ``J``, in order.

    Greedy Gram-Schmidt: a row is kept when its part orthogonal to the rows kept so far
    exceeds ``tol`` times the largest row norm.
    """
    J = np.atleast_2d(np.asarray(J, dtype=float))
    scale = max(np.linalg.norm(J, axis=1).max(initial=0.0), np.finfo(float).tiny)
    basis: list = []
    kept = []
    for i, row in enumerate(J):
        r = row.copy()
        for b in basis:
            r -= (r @ b) * b
        if np.linalg.norm(r) > tol * scale:
            basis.append(r / np.linalg.norm(r))
            kept.append(i)
    return kept


def independent_columns(J: np.ndarray, prefer=(), tol: float = RANK_TOL, then_prefer=()) -> tuple:
    """Split the columns of a full-row-rank ``J`` (m x n) into m dependent and n - m
    independent ones (generalized coordinate partitioning, Wehage & Haug 1982).

    Dependent columns are chosen by pivoted elimination (largest pivot first), trying
    columns in neither ``prefer`` nor ``then_prefer`` first, then those not in ``prefer``,
    so preferred coordinates (motor-driven joints; then joints the spec gives a start)
    stay independent whenever the loop allows it.

    Returns
    -------
    dependent, independent : tuple of int
    """
    A = np.array(J, dtype=float)
    m, n = A.shape
    scale = max(np.abs(A).max(initial=0.0), np.finfo(float).tiny)
    dependent: list = []
    for _ in range(m):
        best = None
        for pool in ([c for c in range(n) if c not in prefer and c not in then_prefer],
                     [c for c in range(n) if c not in prefer], list(range(n))):
            cand = [c for c in pool if c not in dependent]
            if not cand:
                continue
            col = max(cand, key=lambda c: np.abs(A[:, c]).max())
            if np.abs(A[:, col]).max() > tol * scale:
                best = col
                break
        if best is None:
            raise np.linalg.LinAlgError("constraint Jacobian has lower rank than its rows")
        r = int(np.argmax(np.abs(A[:, best])))
        dependent.append(best)
        A = A - np.outer(A[:, best] / A[r, best], A[r, :])
        A[r, :] = 0.0
    independent = tuple(c for c in range(n) if c not in dependent)
    return tuple(sorted(dependent)), independent
