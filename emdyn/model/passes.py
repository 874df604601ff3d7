"""The builder of a model: named passes from a Spec to its frozen :class:`SymbolicDAE`.

The seed's total system (Eq. 20) in residual form, with ``x = [q, v, I]``::

    q' - G(q) v                                   = 0   (kinematic rows; G = I but quaternions)
    ID(q, v, v') - sum of applied joint forces    = 0   (Eq. 9/16 via recursive Newton-Euler)
    La I' + Ra I + Ka N q'_k - V_t(V_in, I)       = 0   (Eq. 18, one row per motor)

and closed loops by cut joints with Lagrange multipliers (Eq. 5, 16; see
:mod:`emdyn.mechanics.closure`). ``p`` is the vector of named physical parameters and ``u``
the motors' driver inputs ``V_in`` [V]. Everything is CasADi SX, so the Newton matrix
``dF/dx + cj dF/dx'`` is exact by automatic differentiation.

The passes, in order (:func:`build` runs them):

1. :func:`declare_mechanism` -- the tree, its parameters, symbols and recursive kinematics;
2. :func:`apply_drives` -- motors (circuits, joint forces) and spring-dampers;
3. :func:`declare_cuts`, :func:`close_loops` -- cut-joint rows, the assembled start and
   the independent coordinates;
4. :func:`formulate` -- x, x' and F of the chosen loop formulation;
5. :func:`collect_outputs` -- the named outputs;
6. :func:`choose_backend` -- CasADi C for the mechanism, or the C kernel.

Decisions where the seed is silent:

- :meth:`Model.mass_matrix` and :meth:`Model.inverse_dynamics` are the mechanism's alone;
  reflected rotor inertia ``N^2 J`` and motor friction are motor terms of the residual.
- A motor on a locked joint keeps its circuit (at zero speed); its torque is reacted by
  the lock and reported.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from emdyn.electrical.inputs import input_signal
from emdyn.electrical.motor import declare_motor_parameters, motor_terms
from emdyn.errors import AssemblyError, EmdynError, warn
from emdyn.mechanics import closure
from emdyn.mechanics import dynamics as dyn
from emdyn.mechanics.loops import cut_rows
from emdyn.mechanics.tree import KinematicTree, build_tree
from emdyn.model.dae import Expressions, LoopStructure, SymbolicDAE
from emdyn.model.parameters import ParameterBuilder, ParameterTable
from emdyn.model.states import (
    FREE_Q_NAMES,
    FREE_V_NAMES,
    InputInfo,
    current_states,
    free_units,
    joint_units,
    loop_states,
    mechanism_states,
)
from emdyn.spec.schema import JointFriction, Spec
from emdyn.spec.units import joint_position_text

#: Code-generation backends: CasADi C for everything (``symbolic``), or the C kernel
#: runtime/rbd.c for the mechanism plus CasADi C for the rest (``kernel``). ``auto``
#: picks the kernel for loop-free trees of at least KERNEL_MIN_DOF joint velocities. From
#: 6 DOF on, the symbolic library compiles 3.2x (UR5) to 7.5x (Panda) slower than the
#: kernel's, while the kernel runs at most 1.10x slower (6 DOF) and as fast or faster from 7;
#: up to 5 DOF the symbolic backend compiles within 1.84x of the kernel and runs 14-35 %
#: faster (benchmarks/README.md, "Backend choice").
BACKENDS = ("auto", "symbolic", "kernel")
KERNEL_MIN_DOF = 6
#: A start the loop closure changed by more than this (relative, at least absolute) is
#: warned about: well above the assembly's Newton tolerance, far below any intent.
MOVED_START_TOL = 1e-9


@dataclass(frozen=True)
class Mechanism:
    """Pass 1: the tree and its symbolic recursive kinematics.

    ``links`` are the per-link parameter symbols, ``kinematics`` the forward sweep's
    per-link poses and motions, ``inverse_dynamics`` ``ID(q, v, a)``, ``kinematic_rows``
    ``q' - G(q) v`` and ``G`` its velocity map."""

    tree: KinematicTree
    gravity: object
    links: tuple
    unknowns: closure.Unknowns
    kinematics: tuple
    inverse_dynamics: object
    kinematic_rows: object
    G: object


@dataclass(frozen=True)
class Drives:
    """Pass 2: what the motors and spring-dampers add.

    ``applied``: the generalized force on each joint velocity; ``circuits``: the motor
    circuit rows (none in ideal mode); ``outputs``: name -> (SX, unit); ``kinetic``,
    ``magnetic``, ``potential``: the rotors', inductors' and springs' energies [J]."""

    inputs: tuple
    u: object
    applied: tuple
    circuits: tuple
    outputs: dict
    kinetic: object
    magnetic: object
    potential: object


class MechanismFunctions:
    """Mechanics-only numeric helpers (no motors): ``inverse_dynamics(q, v, a, p)``,
    ``mass_matrix(q, p)``, ``forward_kinematics(q, p)`` (the markers' world positions).

    Each CasADi Function is built on first use: the mass matrix is the Jacobian of
    ``ID(q, v, a)`` in ``a``, O(n^2) entries, which a model that never asks for it (the
    simulator, ``emdyn check``) should not pay for on a chain of hundreds of links.
    """

    def __init__(self, unknowns, p, inverse_dynamics, markers):
        self._s, self._p, self._id, self._markers = unknowns, p, inverse_dynamics, markers
        self.marker_names = tuple(name for name, _ in markers)

    @functools.cached_property
    def inverse_dynamics(self) -> ca.Function:
        s = self._s
        return ca.Function("inverse_dynamics", [s.q, s.v, s.a, self._p], [self._id])

    @functools.cached_property
    def mass_matrix(self) -> ca.Function:
        s = self._s
        return ca.Function("mass_matrix", [s.q, self._p], [ca.jacobian(self._id, s.a)])

    @functools.cached_property
    def forward_kinematics(self) -> ca.Function:
        positions = [pos for _, pos in self._markers] or [ca.SX(0, 1)]
        return ca.Function("forward_kinematics", [self._s.q, self._p], positions)


@dataclass(frozen=True)
class Built:
    """What :func:`build` returns: the DAE, and what the model's own numeric helpers use."""

    dae: SymbolicDAE
    tree: KinematicTree
    loops: closure.LoopClosure
    mechanism: MechanismFunctions


def declare_mechanism(spec: Spec, params: ParameterBuilder) -> Mechanism:
    """Pass 1: tree, gravity and link parameters, joint symbols, the forward sweep (seed
    Eq. 1-4) and ``ID(q, v, a)``.

    The acceleration ``a`` is its own symbol while the equations are built; each loop
    formulation decides what it is (x' of v, or a state)."""
    tree = build_tree(spec)
    gravity = params.vec3("gravity", spec.gravity, "m/s^2")
    links = dyn.declare_link_parameters(tree, params)
    nq, nv = tree.nq, tree.nv
    n_i = len(spec.motors) if spec.mode == "motor" else 0
    unknowns = closure.Unknowns(q=ca.SX.sym("q", nq), v=ca.SX.sym("v", nv), a=ca.SX.sym("a", nv),
                                qd=ca.SX.sym("qd", nq), vd=ca.SX.sym("vd", nv), i=ca.SX.sym("i", n_i),
                                id=ca.SX.sym("id", n_i))
    q, v, a = unknowns.q, unknowns.v, unknowns.a
    kinematics = tuple(dyn.forward_sweep(tree, links, q, v, a, gravity))
    kin = dyn.kinematic_rows(tree, q, v, unknowns.qd)
    return Mechanism(tree, gravity, tuple(links), unknowns, kinematics,
                     dyn.inverse_dynamics(tree, links, q, v, a, gravity), kin, -ca.jacobian(kin, v))


def apply_drives(spec: Spec, mech: Mechanism, params: ParameterBuilder) -> Drives:
    """Pass 2: each motor's circuit row, joint force and outputs (seed Eq. 13-15, 18-19,
    23-24; :mod:`emdyn.electrical.motor`), and each spring-damper's force."""
    tree, s = mech.tree, mech.unknowns
    u = ca.SX.sym("u", len(spec.motors))
    applied = [ca.SX(0)] * tree.nv
    outputs: dict = {}
    circuits = []
    kinetic = magnetic = potential = 0
    for k, m in enumerate(spec.motors):
        lk = tree.link_of_joint(m.joint)
        sym = declare_motor_parameters(m, params, linear=lk.joint.type == "prismatic")
        locked = lk.nv == 0
        qd_j = 0 if locked else s.v[lk.v_index]
        qdd_j = 0 if locked else s.a[lk.v_index]
        c, cd = (s.i[k], s.id[k]) if s.i.shape[0] else (0, 0)
        force_unit = "N" if lk.joint.type == "prismatic" else "N*m"
        terms = motor_terms(m, sym, spec.mode, qd_j, qdd_j, c, cd, u[k], locked, force_unit=force_unit)
        if not locked:
            applied[lk.v_index] = applied[lk.v_index] + terms.joint_force
        circuits += terms.rows
        outputs.update(terms.outputs)
        kinetic += terms.kinetic
        magnetic += terms.magnetic
    for f in spec.force_elements:
        lk = tree.link_of_joint(f.joint)
        rot = lk.joint.type == "revolute"
        pre = f"force_elements.{f.name}"
        if isinstance(f, JointFriction):
            force, loss = _joint_friction(f, params, pre, rot, None if lk.nv == 0 else s.v[lk.v_index])
            if force is not None:
                applied[lk.v_index] = applied[lk.v_index] + force
                outputs[f"{f.name}.force"] = (force, "N*m" if rot else "N")
                outputs[f"{f.name}.loss"] = (loss, "W")
            continue
        stiffness = params.add(f"{pre}.stiffness", f.stiffness, "N*m/rad" if rot else "N/m", "nonnegative")
        damping = params.add(f"{pre}.damping", f.damping, "N*m*s/rad" if rot else "N*s/m", "nonnegative")
        rest = params.add(f"{pre}.rest", f.rest, "rad" if rot else "m")
        if lk.nv == 0:
            continue
        qj, vj = s.q[lk.q_index], s.v[lk.v_index]
        force = -stiffness * (qj - rest) - damping * vj
        applied[lk.v_index] = applied[lk.v_index] + force
        potential += 0.5 * stiffness * (qj - rest) ** 2
        outputs[f"{f.name}.force"] = (force, "N*m" if rot else "N")
        outputs[f"{f.name}.loss"] = (damping * vj**2, "W")
    inputs = tuple(InputInfo(f"{m.name}.vin", "V", input_signal(m)) for m in spec.motors)
    return Drives(inputs, u, tuple(applied), tuple(circuits), outputs, kinetic, magnetic, potential)


def _joint_friction(f, params, pre, rot, vj):
    """Generalized force and dissipated power of a joint_friction element:
    ``-viscous vj - coulomb tanh(vj / smoothing)`` (None on a joint without a rate)."""
    viscous = params.add(f"{pre}.viscous", f.viscous, "N*m*s/rad" if rot else "N*s/m", "nonnegative")
    coulomb = params.add(f"{pre}.coulomb", f.coulomb, "N*m" if rot else "N", "nonnegative")
    if vj is None:
        return None, None
    force = -viscous * vj - coulomb * ca.tanh(vj / f.smoothing)
    return force, -force * vj


def spec_start(tree: KinematicTree) -> np.ndarray:
    """[q, v] at t = 0 as the spec writes them (not yet assembled onto the loops)."""
    x = np.zeros(tree.nq + tree.nv)
    for lk in tree.links:
        if lk.nq:
            x[lk.q_index:lk.q_index + lk.nq] = lk.joint.q0
            x[tree.nq + lk.v_index:tree.nq + lk.v_index + lk.nv] = lk.joint.qd0
    return x


def declare_cuts(spec: Spec, mech: Mechanism, params: ParameterBuilder) -> tuple:
    """Pass 3a: the closure rows ``Phi(q)`` of every cut joint (seed Eq. 5), with their
    frames' parameters (:func:`emdyn.mechanics.loops.cut_rows`)."""
    return tuple(cut_rows(spec, mech.tree, mech.kinematics, params))


def close_loops(spec: Spec, mech: Mechanism, cuts: tuple, p, table: ParameterTable) -> closure.LoopClosure:
    """Pass 3b: keep the independent closure rows of the cut joints, assemble the spec's
    start onto them (motor-driven joints, then joints given a start velocity, held where
    the loop allows) and warn when that moved a start the spec gave."""
    tree, s = mech.tree, mech.unknowns
    nq, nv = tree.nq, tree.nv
    motor_links = [tree.link_of_joint(m.joint) for m in spec.motors]
    prefer_q = tuple(lk.q_index for lk in motor_links if lk.nq)
    prefer_v = tuple(lk.v_index for lk in motor_links if lk.nv)
    x_guess = spec_start(tree)
    # a joint given a start velocity is one the user drives: after the motor joints, the
    # loop keeps it independent (its q0 and qd0 held) where it can; the q0 of the other
    # joints are guesses of the assembly
    driven = [lk for lk in tree.links if lk.nv == 1 and any(lk.joint.qd0)]
    given_q = tuple(lk.q_index for lk in driven if lk.nq == 1)
    given_v = tuple(lk.v_index for lk in driven)
    try:
        loops = closure.close_loops(cuts, s.q, s.v, mech.G, p, q_guess=x_guess[:nq],
                                    v_guess=x_guess[nq:nq + nv], p_nominal=table.values, prefer_q=prefer_q,
                                    prefer_v=prefer_v, given_q=given_q, given_v=given_v)
    except AssemblyError as exc:  # say which spec: the loop names alone do not
        raise AssemblyError(f"{spec.file}: {exc}", exc.loops, exc.residual) from None
    if loops.rows:
        _warn_moved_start(spec, x_guess[:nq], x_guess[nq:nq + nv], loops,
                          [lk for lk in tree.links if lk.nq == 1 and lk.q_index in prefer_q + given_q],
                          [lk for lk in tree.links if lk.nv == 1 and lk.v_index in given_v])
    return loops


def _warn_moved_start(spec, q_given, v_given, loops, held_q, held_v) -> None:
    """Warn when closing the loops moved the start of a joint it should hold: the q0 of a
    motor-driven joint or of a joint given a velocity, or that velocity. (The q0 of the
    other joints are the assembly's guesses.)"""
    moved = []
    for what, links, given, got, index in (("q0", held_q, q_given, loops.q0, "q_index"),
                                           ("qd0", held_v, v_given, loops.v0, "v_index")):
        for lk in links:
            k = getattr(lk, index)
            a, b = float(given[k]), float(got[k])
            if abs(b - a) > MOVED_START_TOL * max(1.0, abs(a)):
                if what == "q0":
                    show = lambda x, jtype=lk.joint.type: joint_position_text(x, jtype)
                else:  # a rate; round-off zeros shown as 0
                    show = lambda x: f"{0.0 if abs(x) < MOVED_START_TOL * 1e-3 else x:.6g}"
                moved.append(f"joint '{lk.joint.name}' {what} {show(a)} -> {show(b)}")
    if moved:
        warn(f"'{spec.name}': closing the loop(s) {list(loops.cut_names)} moved the spec's start: "
             + "; ".join(moved) + " (the loop leaves these joints no freedom here)")


def formulate(spec: Spec, mech: Mechanism, drives: Drives, loops: closure.LoopClosure) -> closure.Formulation:
    """Pass 4: x, x', F and F_init (see :mod:`emdyn.mechanics.closure`)."""
    nv = mech.tree.nv
    dynamic = mech.inverse_dynamics - ca.vertcat(*drives.applied) if nv else ca.SX(0, 1)
    parts = closure.ResidualParts(mech.kinematic_rows, dynamic, drives.circuits)
    kind = spec.index_reduction if loops.rows else "none"
    return closure.build_formulation(kind, mech.tree, loops, mech.unknowns, parts)


def collect_outputs(mech: Mechanism, drives: Drives, form: closure.Formulation) -> tuple:
    """Pass 5: every named output, name -> (SX, unit), in the order of the results: joints,
    motors and springs, markers, loops, energies (and a floating base's momenta); and the
    (start, stop) ranges of its groups."""
    tree, s = mech.tree, mech.unknowns
    ke, pe = dyn.energies(tree, mech.links, mech.kinematics, mech.gravity)
    energy = {"energy.kinetic": (ke + drives.kinetic, "J"), "energy.potential": (pe + drives.potential, "J"),
              "energy.magnetic": (drives.magnetic, "J")}
    if any(lk.joint.type == "free" and lk.nq for lk in tree.links):  # a floating base: momenta
        lin, ang = dyn.momentum(tree, mech.links, mech.kinematics)
        for k, c in enumerate("xyz"):
            energy[f"momentum.linear.{c}"] = (lin[k], "kg*m/s")
        for k, c in enumerate("xyz"):
            energy[f"momentum.angular.{c}"] = (ang[k], "kg*m^2/s")
    # three groups, each a C function of its own (SymbolicDAE.output_groups): the joints', the
    # drives', and the kinematic ones, which share the link poses
    groups = ((_joint_outputs(tree, s.q, s.v, drives.applied),), (drives.outputs,),
              (_marker_outputs(mech), form.outputs, energy))
    out: dict = {}
    ranges = []
    for parts in groups:
        start = len(out)
        for part in parts:
            for name, value in part.items():
                if name in out:  # e.g. a URDF link 'momentum.linear' kept as a marker: say so, lose nothing
                    raise EmdynError(f"two outputs are both named '{name}': rename the element whose name makes "
                                     "it")
                out[name] = value
        if len(out) > start:
            ranges.append((start, len(out)))
    return out, tuple(ranges)


def _joint_outputs(tree, q, v, applied) -> dict:
    out = {}
    for lk in tree.links:
        j = lk.joint
        if j.type == "free":
            if lk.nq:
                for k, c in enumerate(FREE_Q_NAMES):
                    out[f"{j.name}.{c}"] = (q[lk.q_index + k], free_units(c))
                for k, c in enumerate(FREE_V_NAMES):
                    out[f"{j.name}.{c}"] = (v[lk.v_index + k], free_units(c))
            continue
        if j.type == "fixed":
            continue
        q_unit, v_unit = joint_units(j.type)
        if lk.nq:
            out[f"{j.name}.q"] = (q[lk.q_index], q_unit)
            out[f"{j.name}.qd"] = (v[lk.v_index], v_unit)
            out[f"{j.name}.torque"] = (applied[lk.v_index] + 0 * q[lk.q_index], "N*m" if j.type == "revolute" else "N")
        elif lk.mimic is not None:  # follows its leader's coordinate
            q_lead, v_lead, mult, offset = lk.mimic
            out[f"{j.name}.q"] = (mult * q[q_lead] + offset, q_unit)
            out[f"{j.name}.qd"] = (mult * v[v_lead], v_unit)
        else:  # locked: constant position, no motion
            out[f"{j.name}.q"] = (ca.SX(j.q0[0]), q_unit)
            out[f"{j.name}.qd"] = (ca.SX(0.0), v_unit)
    return out


def _marker_positions(mech: Mechanism) -> list:
    """(marker name, world position SX) of every marker, in tree order."""
    return [(m.name, st.p + st.R @ ca.DM(list(m.position)))
            for lk, st in zip(mech.tree.links, mech.kinematics) for m in lk.body.markers]


def _marker_outputs(mech: Mechanism) -> dict:
    return {f"{name}.{c}": (pos[k], "m") for name, pos in _marker_positions(mech) for k, c in enumerate("xyz")}


def choose_backend(requested: str, tree: KinematicTree, loops: closure.LoopClosure) -> str:
    """Pass 6: ``symbolic`` or ``kernel`` (see :data:`BACKENDS`)."""
    if requested not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {requested!r}")
    if requested == "kernel" and loops.rows:
        raise EmdynError("backend='kernel' does not handle closed loops yet; use backend='symbolic'")
    if requested == "auto":
        return "kernel" if not loops.rows and tree.nv >= KERNEL_MIN_DOF else "symbolic"
    return requested


def _projection(loops: closure.LoopClosure, q, v) -> tuple:
    """Closure rows and their Jacobians in the dependent coordinates (dense), for putting
    interpolated outputs back on the constraints (the runtime's output projection)."""
    if not loops.rows:
        return (ca.SX(0, 1), ca.SX(0, 0), ca.SX(0, 1), ca.SX(0, 0))
    A = ca.jacobian(loops.phi, q)[:, list(loops.dependent_q)]
    B = loops.Jc[:, list(loops.dependent_v)]
    return (ca.densify(loops.phi), ca.densify(A), ca.densify(loops.Jc @ v), ca.densify(B))


def build(spec: Spec, backend: str = "auto") -> Built:
    """Run the passes on ``spec``: its frozen DAE, and the tree, loops and mechanics-only
    functions the model's numeric helpers use."""
    params = ParameterBuilder()
    mech = declare_mechanism(spec, params)
    drives = apply_drives(spec, mech, params)
    cuts = declare_cuts(spec, mech, params)
    table, p = params.freeze()
    loops = close_loops(spec, mech, cuts, p, table)
    form = formulate(spec, mech, drives, loops)
    outputs, output_groups = collect_outputs(mech, drives, form)
    chosen = choose_backend(backend, mech.tree, loops)

    tree, s = mech.tree, mech.unknowns
    states = tuple(mechanism_states(tree) + current_states(spec) + loop_states(form.extra_states))
    if not form.F.shape[0] == form.x.shape[0] == len(states):
        raise RuntimeError(f"internal: {form.F.shape[0]} residual rows, {form.x.shape[0]} unknowns, "
                           f"{len(states)} states")
    sub = (lambda e: ca.substitute(e, s.a, form.acc)) if tree.nv else (lambda e: e)
    y = sub(ca.vertcat(*[expr for expr, _ in outputs.values()]))
    F = sub(form.F)
    # the kernel backend (runtime/rbd.c) evaluates ID(q, v, a) and its exact derivatives
    # from tables; CasADi then emits only the rest of F, built from the parts: SX does not
    # simplify (ID - Q) - ID back to -Q, and the jacobian of the unsimplified form is the
    # very expression the kernel avoids
    F_rest = F
    if chosen == "kernel":
        applied = -ca.vertcat(*drives.applied) if tree.nv else ca.SX(0, 1)
        F_rest = sub(ca.vertcat(mech.kinematic_rows, applied, *drives.circuits))
    x0 = np.zeros(len(states))
    x0[:tree.nq], x0[tree.nq:tree.nq + tree.nv] = loops.q0, loops.v0
    joint_blocks = () if loops.rows else tuple(
        (lk.q_index, lk.nq, tree.nq + lk.v_index, lk.nv) for lk in tree.links if lk.nq)
    dae = SymbolicDAE(
        name=spec.name, mode=spec.mode, backend=chosen, states=states, inputs=drives.inputs, parameters=table,
        output_names=tuple(outputs), output_units=tuple(unit for _, unit in outputs.values()),
        output_groups=() if loops.rows else output_groups,
        x0=tuple(float(v) for v in x0), constraint_rows=tuple(form.constraint_rows),
        loops=LoopStructure(tuple(loops.cut_names), tuple(loops.dependent_q), tuple(loops.dependent_v)),
        nq=tree.nq, joint_blocks=joint_blocks, tree=tree,
        symbols={"t": ca.SX.sym("t"), "x": form.x, "xd": form.xd, "p": p, "u": drives.u, "cj": ca.SX.sym("cj")},
        expressions=Expressions(F=F, F_init=sub(form.F_init), F_rest=F_rest, y=y, monitor=form.monitor,
                                project=_projection(loops, s.q, s.v)))
    mechanism = MechanismFunctions(s, p, mech.inverse_dynamics, _marker_positions(mech))
    return Built(dae, tree, loops, mechanism)
