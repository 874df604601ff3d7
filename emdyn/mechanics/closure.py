"""Loop closure in the DAE: which constraint rows, and how they enter (seed Eq. 5, 10-11, 21).

Two formulations of the closed-loop equations of motion, chosen by the spec's
``index_reduction``:

``stabilized`` (default; Gear, Gupta & Leimkuhler 1985), x = [q, v, I, lambda, mu]::

    q' - G(q) v - Phi_q^T mu = 0        mu = 0 on the exact solution
    ID(q, v, v') - Q + J_c^T lambda = 0  J_c = Phi_q G: the seed's Phi_q^T lambda (Eq. 16)
    Phi(q) = 0,  J_c v = 0               position and velocity level: neither drifts

``tangent_space`` (the seed's Eq. 11 and 21), x = [q, v, I, a, lambda]::

    U0^T (q' - G v) = 0,   Phi(q) = 0
    U0^T (v' - a) = 0,     J_c v = 0
    ID(q, v, a) - Q + J_c^T lambda = 0,  J_c a + (J_c v)'|_{q' = G v} = 0

BDF imposes ``x' = cj (x - x_pred) + ...`` on every component, so the projected rows are
exactly Eq. 11's ``U0^T (q_n + beta_0 v_n + beta_1) = 0`` and ``U0^T (v_n + beta_0 a_n +
beta_2) = 0``. ``U0`` selects the independent coordinates (generalized coordinate
partitioning at the assembled start, motor-driven joints preferred), for which
``[U0, Phi_q^T]`` is non-singular, as Eq. 11 requires.

Both are index 2 in the multipliers, which carry no ``x'``. The consistent
initialisation therefore uses ``F_init``: the position rows replaced by ``Phi_q q'`` and
the velocity rows by ``(J_c v)'``, which makes its Jacobian in (x' of differential, x of
algebraic components) non-singular.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from emdyn.errors import AssemblyError, EmdynError
from emdyn.mechanics.assembly import assemble, exact_product
from emdyn.mechanics.loops import independent_columns, independent_rows


@dataclass(frozen=True)
class LoopClosure:
    """The kept closure rows of a model and its assembled start.

    Attributes
    ----------
    rows : tuple of (str, str)
        (cut joint, row name) of each kept row: the order of lambda (and mu).
    dropped : tuple of (str, str)
        Rows redundant at the assembled start (e.g. a planar loop's out-of-plane rows).
    phi_all, phi : SX
        All rows, kept rows.
    Jc : SX
        ``Phi_q G`` of the kept rows (m x nv).
    q0, v0 : ndarray
        Assembled consistent start at the nominal parameters.
    dependent_q, dependent_v : tuple of int
        Coordinates solved from the loop (the rest are independent).
    gram0 : tuple of float
        det(J_l J_l^T) of each loop at the start (normalises the singularity monitor).
    """

    rows: tuple = ()
    dropped: tuple = ()
    phi_all: object = None
    phi: object = None
    Jc: object = None
    q0: np.ndarray = None
    v0: np.ndarray = None
    dependent_q: tuple = ()
    dependent_v: tuple = ()
    gram0: tuple = ()
    owners: tuple = ()
    cut_names: tuple = ()
    functions: dict = None

    def loop_rows(self, cut: str) -> list:
        return [k for k, (owner, _) in enumerate(self.rows) if owner == cut]


def close_loops(cuts, q, v, G, p, *, q_guess, v_guess, p_nominal, prefer_q, prefer_v,
                given_q=(), given_v=()) -> LoopClosure:
    """Assemble the start, select independent rows and coordinates of all cut joints.

    ``prefer_q``/``prefer_v``: coordinates kept independent if the loop allows
    (motor-driven joints); ``given_q``/``given_v`` next (joints the spec gives a start
    velocity, i.e. drives: the assembly holds their q0 and qd0 rather than those of an
    arbitrary joint; the q0 of the others are guesses).
    """
    if not cuts:
        return LoopClosure(q0=np.asarray(q_guess, float), v0=np.asarray(v_guess, float))
    phi_all = ca.vertcat(*[c.phi for c in cuts])
    owners = tuple(c.joint.name for c in cuts for _ in c.names)
    names = tuple((c.joint.name, n) for c in cuts for n in c.names)
    Phi_q_all = ca.jacobian(phi_all, q)
    f_phi = ca.Function("phi", [q, p], [phi_all])
    f_phiq = ca.Function("phi_q", [q, p], [Phi_q_all])
    f_jc = ca.Function("jc", [q, p], [Phi_q_all @ G])
    num = lambda f: (lambda qq: np.array(f(qq, p_nominal)))
    # rows and coordinates are chosen at the guess, then confirmed at the assembled start
    kept = independent_rows(num(f_phiq)(q_guess))
    dep_q, _ = independent_columns(num(f_phiq)(q_guess)[kept], prefer=prefer_q, then_prefer=given_q)
    dep_v, _ = independent_columns(num(f_jc)(q_guess)[kept], prefer=prefer_v, then_prefer=given_v)
    asm = assemble(lambda qq: num(f_phi)(qq).ravel(), num(f_phiq), num(f_jc), q_guess, v_guess, (dep_q, dep_v),
                   owners)
    kept = independent_rows(num(f_phiq)(asm.q))
    redundant_loops = sorted({owners[0] for _ in ()} | {c.joint.name for c in cuts
                                                        if not any(owners[k] == c.joint.name for k in kept)})
    if redundant_loops:
        raise AssemblyError(f"cut joint(s) {redundant_loops} add no independent constraint: the loop they "
                            "close is already rigid or closed by another cut joint (redundant loop)",
                            redundant_loops, 0.0)
    dep_q, _ = independent_columns(num(f_phiq)(asm.q)[kept], prefer=prefer_q, then_prefer=given_q)
    dep_v, _ = independent_columns(num(f_jc)(asm.q)[kept], prefer=prefer_v, then_prefer=given_v)
    phi = phi_all[kept]
    Jc = ca.jacobian(phi, q) @ G
    jc0 = np.array(ca.Function("jc0", [q, p], [Jc])(asm.q, p_nominal))
    rows = tuple(names[k] for k in kept)
    cut_names = tuple(c.joint.name for c in cuts)
    gram0 = []
    for cut in cut_names:
        idx = [k for k, (owner, _) in enumerate(rows) if owner == cut]
        gram0.append(gram_determinant(jc0[idx]))
    return LoopClosure(rows=rows, dropped=tuple(names[k] for k in range(len(names)) if k not in kept),
                       phi_all=phi_all, phi=phi, Jc=Jc, q0=asm.q, v0=asm.v, dependent_q=dep_q, dependent_v=dep_v,
                       gram0=tuple(gram0), owners=owners, cut_names=cut_names,
                       functions={"phi": f_phi, "phi_q": f_phiq, "jc": f_jc})


def gram_determinant(J) -> float:
    """det(J J^T) of a cut joint's constraint rows at the start, in plain Python floats
    (exactly rounded dot products by ``math.fsum``, Gaussian elimination with partial
    pivoting): it scales the loop monitor and is written into the generated C, which must
    come out byte-identical on every machine, and BLAS's products and LAPACK's LU round
    differently between builds."""
    J = np.asarray(J, dtype=float)
    a = [[float(v) for v in exact_product(J, row)] for row in J]
    det = 1.0
    for k in range(len(a)):
        pivot = max(range(k, len(a)), key=lambda i: abs(a[i][k]))
        if a[pivot][k] == 0.0:
            return 0.0
        if pivot != k:
            a[k], a[pivot] = a[pivot], a[k]
            det = -det
        det *= a[k][k]
        for i in range(k + 1, len(a)):
            f = a[i][k] / a[k][k]
            a[i] = [a[i][j] - f * a[k][j] for j in range(len(a))]
    return det


@dataclass(frozen=True)
class Formulation:
    """The DAE of one loop formulation (see the module docstring). ``extra_states``: the
    states it adds after the currents, ``(name, unit, kind)`` each, all algebraic and
    outside the error test."""

    x: object
    xd: object
    F: object
    F_init: object
    acc: object
    extra_states: tuple
    outputs: dict
    monitor: object
    constraint_rows: tuple = ()   # flags per residual row: Phi = 0 or J_c v = 0


def _flags(n_before, n_flagged, n_after):
    return (0,) * n_before + (1,) * n_flagged + (0,) * n_after


def _row_unit(row: str) -> str:
    return "N" if row in ("x", "y", "z", "u", "v") else "N*m"


def _loop_outputs(loops: LoopClosure, lam, q, v, G):
    out = {}
    for k, (cut, row) in enumerate(loops.rows):
        out[f"{cut}.lambda.{row}"] = (lam[k], _row_unit(row))
    phi_dot_all = ca.jacobian(loops.phi_all, q) @ (G @ v)
    for cut in loops.cut_names:
        idx = [k for k, o in enumerate(loops.owners) if o == cut]
        out[f"{cut}.violation.position"] = (_smooth_norm(loops.phi_all[idx]), "m|rad")
        out[f"{cut}.violation.velocity"] = (_smooth_norm(phi_dot_all[idx]), "m/s|rad/s")
    return out


#: |v| is taken as sqrt(v.v + NORM_FLOOR^2) - NORM_FLOOR: the same number wherever v is
#: not ~1e-150, and a zero derivative at v = 0, where the norm's own is 0/0 (which would
#: put NaN rows into the C matrix of a linearization at rest for these outputs).
NORM_FLOOR = 1e-150


def _smooth_norm(v):
    return ca.sqrt(ca.sumsqr(v) + NORM_FLOOR**2) - NORM_FLOOR


def _gram_monitor(loops: LoopClosure):
    """det(J_l J_l^T) / its start value per loop: tends to 0 where the loop's constraint
    Jacobian loses rank (dead points, change points)."""
    vals = []
    for cut, g0 in zip(loops.cut_names, loops.gram0):
        idx = loops.loop_rows(cut)
        J = loops.Jc[idx, :]
        vals.append(ca.det(J @ J.T) / g0)
    return ca.vertcat(*vals)


@dataclass(frozen=True)
class Unknowns:
    """The symbols of a model's DAE before a formulation arranges them into x and x':
    joint coordinates ``q`` and their rates ``qd``, velocities ``v`` and their rates
    ``vd``, the acceleration ``a`` the equations of motion were built with (a formulation
    decides whether it is ``vd`` or a state of its own), currents ``i`` and their rates
    ``id`` (empty in ideal mode)."""

    q: object
    v: object
    a: object
    qd: object
    vd: object
    i: object
    id: object


@dataclass(frozen=True)
class ResidualParts:
    """The residual rows a formulation starts from: the kinematic rows ``q' - G(q) v``,
    the equations of motion ``ID(q, v, a) - Q`` and the motors' circuit rows."""

    kinematic: object
    dynamic: object
    circuits: tuple


def build_formulation(kind, tree, loops, s: Unknowns, parts: ResidualParts) -> Formulation:
    """x, x', F, F_init of a model without loops (``none``) or with one of the two loop
    formulations."""
    q, v, acc, qd, vd, cur, curd = s.q, s.v, s.a, s.qd, s.vd, s.i, s.id
    kin, dyn_rows, circuit_rows = parts.kinematic, parts.dynamic, parts.circuits
    circuits = ca.vertcat(*circuit_rows) if circuit_rows else ca.SX(0, 1)
    G = -ca.jacobian(kin, v)
    if kind == "none":
        x, xd = ca.vertcat(q, v, cur), ca.vertcat(qd, vd, curd)
        F = ca.vertcat(kin, dyn_rows, circuits)
        return Formulation(x, xd, F, F, vd, (), {}, ca.SX(0, 1), (0,) * F.shape[0])
    m = len(loops.rows)
    Phi_q = ca.jacobian(loops.phi, q)
    Jc = loops.Jc
    Jcv = Jc @ v
    lam, lamd = ca.SX.sym("lam", m), ca.SX.sym("lamd", m)
    lam_states = tuple((f"{cut}.lambda.{row}", _row_unit(row), "lambda") for cut, row in loops.rows)
    vel_rows_init = ca.jtimes(Jcv, q, qd) + Jc @ vd
    if kind == "stabilized":
        mu, mud = ca.SX.sym("mu", m), ca.SX.sym("mud", m)
        x, xd = ca.vertcat(q, v, cur, lam, mu), ca.vertcat(qd, vd, curd, lamd, mud)
        kin_rows = kin - Phi_q.T @ mu
        dyn_l = dyn_rows + Jc.T @ lam
        F = ca.vertcat(kin_rows, dyn_l, circuits, loops.phi, Jcv)
        F_init = ca.vertcat(kin_rows, dyn_l, circuits, Phi_q @ qd, vel_rows_init)
        mu_states = tuple((f"{cut}.mu.{row}", "1", "mu") for cut, row in loops.rows)
        flags = _flags(F.shape[0] - 2 * m, 2 * m, 0)
        return Formulation(x, xd, F, F_init, vd, lam_states + mu_states, _loop_outputs(loops, lam, q, v, G),
                           _gram_monitor(loops), flags)
    if kind != "tangent_space":
        raise ValueError(f"unknown index_reduction {kind!r}")
    if any(lk.joint.type == "free" and lk.nq for lk in tree.links):
        raise EmdynError("index_reduction: tangent_space partitions coordinates and does not handle a free "
                         "joint's quaternion; use index_reduction: stabilized")
    a, ad = ca.SX.sym("acc", tree.nv), ca.SX.sym("accd", tree.nv)
    ind_q = [i for i in range(tree.nq) if i not in loops.dependent_q]
    ind_v = [i for i in range(tree.nv) if i not in loops.dependent_v]
    x, xd = ca.vertcat(q, v, cur, a, lam), ca.vertcat(qd, vd, curd, ad, lamd)
    dyn_l = ca.substitute(dyn_rows, acc, a) + Jc.T @ lam
    acc_rows = ca.jtimes(Jcv, q, G @ v) + Jc @ a
    F = ca.vertcat(kin[ind_q], loops.phi, (vd - a)[ind_v], Jcv, dyn_l, acc_rows, circuits)
    F_init = ca.vertcat(kin[ind_q], Phi_q @ qd, (vd - a)[ind_v], vel_rows_init, dyn_l, acc_rows, circuits)
    a_states = tuple((f"der({lk.joint.name}.qd)", "SI", "a") for lk in tree.links for _ in range(lk.nv))
    nqi, nvi = len(ind_q), len(ind_v)
    flags = (0,) * nqi + (1,) * m + (0,) * nvi + (1,) * m + (0,) * (F.shape[0] - nqi - nvi - 2 * m)
    return Formulation(x, xd, F, F_init, a, a_states + lam_states, _loop_outputs(loops, lam, q, v, G),
                       _gram_monitor(loops), flags)
