"""The operating point of a linearization or an equilibrium: a consistent x' at given
states and inputs, the Jacobians of the model there (CasADi AD, exact), and the map
between the states and minimal coordinates (a free joint's quaternion as a small
rotation in the body frame). See :mod:`emdyn.analysis.linear` for the equations."""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from emdyn.errors import EmdynError

#: Newton iterations allowed for the consistent x' (and algebraic x) at the point.
CONSISTENT_MAX_ITERS = 20
#: Residual norm accepted as consistent, relative to 1 + the size of the residual's terms
#: at x' = 0 (the larger of its norm and of |F_x| |x|): a bent flexible panel's static
#: terms are large, and its residual stalls in round-off far above an absolute 1e-10
#: (benchmarks/README.md, "Design measurements: Consistent-point tolerance").
CONSISTENT_TOL = 1e-10
#: Largest violation of the loop constraints (Phi = 0, J_c v = 0) accepted at a given
#: operating point [m, rad, m/s, rad/s]; beyond it ``linearize`` asks for an assembled point.
LOOP_TOL = 1e-8
ROTATION_NAMES = ("rx", "ry", "rz")


def quat_left(q) -> np.ndarray:
    """Matrix ``Q(q)`` with ``q (x) p = Q(q) p`` for quaternions (w, x, y, z)."""
    w, x, y, z = q
    return np.array([[w, -x, -y, -z],
                     [x, w, -z, y],
                     [y, z, w, -x],
                     [z, -y, x, w]])


@dataclass(frozen=True)
class Jacobians:
    F_x: np.ndarray
    F_xd: np.ndarray
    F_u: np.ndarray
    R_x: np.ndarray       # of the residual proper (its constraint rows), for loops
    y_x: np.ndarray
    y_xd: np.ndarray
    y_u: np.ndarray


def jacobian_function(model) -> ca.Function:
    """``(t, x, xd, p, u) -> F_init, its Jacobians, residual Jacobian, y and its Jacobians``
    by CasADi AD of the model's own Functions called on fresh symbols."""
    n, m = len(model.states), len(model.inputs)
    t, x, xd = ca.SX.sym("t"), ca.SX.sym("x", n), ca.SX.sym("xd", n)
    p, u = ca.SX.sym("p", len(model.parameters)), ca.SX.sym("u", m)
    F = model.init_residual(t, x, xd, p, u)
    R = model.residual(t, x, xd, p, u)
    y = model.outputs(t, x, xd, p, u)
    outs = [F, ca.jacobian(F, x), ca.jacobian(F, xd), ca.jacobian(F, u), ca.jacobian(R, x),
            y, ca.jacobian(y, x), ca.jacobian(y, xd), ca.jacobian(y, u)]
    return ca.Function("linearize_jacobians", [t, x, xd, p, u], outs)


def evaluate(fn, t, x, xd, p, u):
    vals = [np.array(ca.densify(v)) for v in fn(t, x, xd, p, u)]
    F, Fx, Fxd, Fu, Rx, y, yx, yxd, yu = vals
    return F.ravel(), Jacobians(Fx, Fxd, Fu.reshape(len(x), len(u)), Rx, yx, yxd, yu.reshape(yx.shape[0], len(u)))


def free_quaternions(model) -> list:
    """x index of each active free joint's quaternion, with the joint name."""
    return [(lk.q_index + 3, lk.joint.name) for lk in model.tree.links if lk.joint.type == "free" and lk.nq]


def normalise_quaternions(model, x) -> np.ndarray:
    """``x`` with every free joint's quaternion scaled to unit norm."""
    x = np.array(x, dtype=float)
    for xi, name in free_quaternions(model):
        nrm = np.linalg.norm(x[xi:xi + 4])
        if nrm == 0:
            raise EmdynError(f"free joint '{name}': the operating point's quaternion is zero")
        x[xi:xi + 4] /= nrm
    return x


def consistent_point(model, x, u, p, t=0.0, fn=None):
    """x' and the algebraic entries of ``x`` that satisfy the (initialisation)
    residual at fixed differential entries, by Newton on (1)'s matrix.

    Returns
    -------
    x, xd : ndarray
    """
    fn = fn or jacobian_function(model)
    alg = np.array([s.algebraic for s in model.states], dtype=bool)
    x = np.array(x, dtype=float)
    xd = np.zeros_like(x)
    scale = None
    for _ in range(CONSISTENT_MAX_ITERS):
        F, J = evaluate(fn, t, x, xd, p, u)
        if scale is None:  # at x' = 0: the net static terms, and |F_x| |x|, the size of the terms in x
            scale = 1.0 + max(np.linalg.norm(F), np.linalg.norm(np.abs(J.F_x) @ np.abs(x)))
        if np.linalg.norm(F) <= CONSISTENT_TOL * scale:
            return x, xd
        M = np.where(alg[None, :], J.F_x, J.F_xd)
        step = solve_checked(M, -F, "the consistent x' at the operating point")
        xd[~alg] += step[~alg]
        x[alg] += step[alg]
    raise EmdynError(f"no consistent x' at the operating point: residual {np.linalg.norm(F):.3g} after "
                     f"{CONSISTENT_MAX_ITERS} Newton iterations")


def solve_checked(M, rhs, what):
    try:
        cond = np.linalg.cond(M)
        if not np.isfinite(cond) or cond > 1e14:
            raise np.linalg.LinAlgError
        return np.linalg.solve(M, rhs)
    except np.linalg.LinAlgError:
        raise EmdynError(f"singular system for {what}: the DAE is not index 1 at this point (a loop at a "
                         "singular configuration, or an algebraic state that nothing determines)") from None


def minimal_map(model, x_op, diff):
    """``T0``, ``L0`` between differential x entries and minimal coordinates, names,
    units, kinds, and (x index, minimal index) of each quaternion's rotation."""
    quats = dict(free_quaternions(model))
    d_idx = np.flatnonzero(diff)
    cols, names, units, kinds, quat_slots = [], [], [], [], []
    rows_L = []
    n_d = len(d_idx)
    pos = {xi: k for k, xi in enumerate(d_idx)}
    skip = set()
    for k, xi in enumerate(d_idx):
        if xi in skip:
            continue
        st = model.states[xi]
        if xi in quats:
            Q = quat_left(x_op[xi:xi + 4])
            quat_slots.append((int(xi), len(cols)))
            for c in range(3):
                col = np.zeros(n_d)
                col[[pos[xi + r] for r in range(4)]] = 0.5 * Q[:, c + 1]
                row = np.zeros(n_d)
                row[[pos[xi + r] for r in range(4)]] = 2.0 * Q[:, c + 1]
                cols.append(col)
                rows_L.append(row)
                names.append(f"{quats[xi]}.{ROTATION_NAMES[c]}")
                units.append("rad")
                kinds.append("q")
            skip.update(xi + r for r in range(1, 4))
            continue
        col = np.zeros(n_d)
        col[k] = 1.0
        cols.append(col)
        rows_L.append(col.copy())
        names.append(st.name)
        units.append(st.unit)
        kinds.append(st.kind)
    return (np.array(cols).T.reshape(n_d, len(cols)), np.array(rows_L).reshape(len(rows_L), n_d),
            names, units, kinds, quat_slots)


def loop_violation(model, t, x, p, u) -> float:
    """|residual| over the closure rows (Phi = 0, J_c v = 0) at x, x' = 0 [m, rad, m/s, rad/s]."""
    flags = np.array(model.constraint_rows, dtype=bool)
    R = np.array(model.residual(t, x, np.zeros_like(x), p, u)).ravel()
    return float(np.linalg.norm(R[flags]))
