"""Whole-spec checks run after every field parsed: tree topology and physics.

Kept apart from field parsing so each rule reads on its own. Problems go to the
:class:`~emdyn.spec.reader.Reader`, so they are reported with everything else.
"""

from __future__ import annotations

import numpy as np

from emdyn.spec.schema import WORLD

#: Relative slack of the principal-moment triangle inequality (thin rods and plates sit
#: exactly on it).
TRIANGLE_SLACK = 1e-9
#: Smallest principal moment, relative to the largest, below which an inertia counts as
#: singular (a point mass, a thin rod): accepted, with a warning.
SINGULAR_INERTIA = 1e-12


def check_tree(r, bodies, joints) -> None:
    """Every body is the child of exactly one tree joint and reaches ``world`` without a
    cycle. Closed loops are expressed by ``cut: true`` joints, which are not tree edges.
    """
    parent_of = {}
    for j in joints:
        if j.cut:
            if j.child == j.parent:
                r.error(("joints", j.name, "child"), f"cut joint '{j.name}' connects body '{j.child}' to itself")
            continue
        if j.child == j.parent:
            r.error(("joints", j.name, "child"), f"joint '{j.name}' connects body '{j.child}' to itself")
            continue
        if j.child in parent_of:
            first = parent_of[j.child]
            r.error(("joints", j.name, "child"),
                    f"body '{j.child}' already has parent joint '{first.name}'; a body has one parent: "
                    f"to close the kinematic loop {first.name}/{j.name}, mark one of them 'cut: true'")
            continue
        parent_of[j.child] = j
    for b in bodies:
        if b.name not in parent_of:
            r.error(("bodies", b.name), f"body '{b.name}' is not connected: no joint has child: {b.name} "
                    "(weld it with a joint of type: fixed)")
    for b in bodies:
        seen = [b.name]
        node = b.name
        while node in parent_of and parent_of[node].parent != WORLD:
            node = parent_of[node].parent
            if node in seen:
                cycle = " -> ".join(parent_of[n].name for n in seen[seen.index(node):])
                r.error(("joints", parent_of[b.name].name), f"joints form a cycle that never reaches world: {cycle}")
                return
            seen.append(node)


def check_physics(r, bodies, joints, motors, generated=frozenset(), welded=frozenset(),
                  accept_nonphysical=False, mode="motor") -> None:
    """Mass, inertia (positive semidefinite, triangle inequality) and motor constants.

    ``generated``: bodies a flexible body expanded into (their massless hinge bodies are
    by construction, not worth a warning). ``welded``: bodies that will be merged into
    their parents (a massless one is harmless). ``accept_nonphysical``: an inertia no rigid
    body has is warned about instead of refused (a URDF's ``nonphysical_inertia: warn``)."""
    for b in bodies:
        if b.name in generated:
            continue
        p = ("bodies", b.name)
        inertia = np.array(b.inertia)
        problem = inertia_problem(b.mass, inertia)
        if problem is not None:
            if accept_nonphysical:
                r.warn(p + ("inertia",), problem + " (accepted: nonphysical_inertia: warn)")
            else:
                r.error(p + ("inertia",), problem)
            continue
        if b.name in welded:
            continue
        if b.mass == 0:  # harmless unless a joint moves nothing but such bodies: checked below
            continue
        eig = np.linalg.eigvalsh(0.5 * (inertia + inertia.T))
        thin_rod = b.shape is not None and b.shape.kind == "rod" and "inertia" not in _given(r, p)
        if eig[0] <= SINGULAR_INERTIA * eig[-1] and not thin_rod:
            # a point mass (all zero) or a thin rod (zero about its axis) is a body, but a joint
            # that turns it alone about such an axis meets no inertia: the mass matrix is
            # singular there (the integrator then fails with that reason)
            r.warn(p + ("inertia",), f"singular inertia (principal moments {_fmt(eig)} kg*m^2: a point mass "
                   "or a thin rod): fine unless a joint turns this body alone about an axis of zero moment")
    _check_massless_joints(r, bodies, joints, motors, mode)
    # once per set of motor constants (a catalogue entry on 32 joints is one finding, not 32)
    same: dict = {}
    for m in motors:
        if m.Ka != m.Kb:
            same.setdefault((m.Ka, m.Kb, m.bus_voltage, m.peak_current), []).append(m.name)
    for (Ka, Kb, bus, peak), names in same.items():
        w = bus / Ka  # no-load motor speed at bus voltage [rad/s]
        loss = (Ka - Kb) * w * peak
        also = f" (so do {', '.join(names[1:])})" if len(names) > 1 else ""
        r.warn(("motors", names[0], "Ka"),
               f"Ka = {Ka:g} V*s/rad differs from Kb = {Kb:g} N*m/A: the motor does not conserve "
               f"energy, (Ka - Kb)*w*i = {Ka - Kb:+.4g}*w*i W (e.g. {loss:+.4g} W at the no-load speed "
               f"{w:.4g} rad/s and peak current {peak:g} A){also}")


def _check_massless_joints(r, bodies, joints, motors, mode) -> None:
    """A joint with a coordinate whose every body beyond it is massless and without
    inertia moves nothing: its acceleration is undetermined (a zero row of the mass
    matrix), unless a motor's rotor inertia sits on it. Warned about here, with its state:
    the model still gives M and ID (Pinocchio's do too), but no simulation starts."""
    empty = {b.name for b in bodies if b.mass == 0 and not np.any(np.array(b.inertia))}
    children: dict = {}
    for j in joints:
        if not j.cut:
            children.setdefault(j.parent, []).append(j.child)

    def moves_nothing(body) -> bool:
        return body in empty and all(moves_nothing(c) for c in children.get(body, ()))

    # a leader's coordinate also moves what its mimic joints carry
    followers: dict = {}
    for j in joints:
        if j.mimic is not None:
            followers.setdefault(j.mimic.joint, []).append(j.child)

    rotor = {m.joint for m in motors if mode == "motor" and m.rotor_inertia > 0}
    for j in joints:
        if j.cut or j.locked or j.mimic is not None or j.type in ("fixed",) or j.name in rotor:
            continue
        if moves_nothing(j.child) and all(moves_nothing(c) for c in followers.get(j.name, ())):
            state = f"{j.name}.qd" if j.type != "free" else f"{j.name}.w*, {j.name}.v*"
            r.warn(("joints", j.name), f"joint '{j.name}' moves no mass: every body beyond it ('{j.child}' ...) is "
                   f"massless, so the rate of {state} has no inertia to determine it (a singular mass matrix: no "
                   "simulation starts); give a body beyond it mass or inertia, drive it by a motor with rotor "
                   "inertia, or lock it")


def inertia_problem(mass: float, inertia) -> str | None:
    """What no rigid body of mass ``mass`` [kg] can have in the inertia tensor ``inertia``
    [kg m^2] about its centre of mass, or None: moments of a massless body, a tensor that
    is not positive semidefinite, principal moments against the triangle inequality."""
    inertia = np.asarray(inertia, dtype=float)
    if mass == 0:
        return "a massless body must have zero inertia" if np.any(inertia != 0) else None
    eig = np.linalg.eigvalsh(0.5 * (inertia + inertia.T))
    if eig[0] < -SINGULAR_INERTIA * max(eig[-1], 0.0):
        return f"inertia must be positive semidefinite; principal moments {_fmt(eig)} kg*m^2"
    if eig[0] + eig[1] < eig[2] * (1 - TRIANGLE_SLACK):
        return (f"principal moments {_fmt(eig)} kg*m^2 violate the triangle inequality I1 + I2 >= I3: no rigid "
                f"body has them")
    return None


def _given(r, path) -> dict:
    node = r.doc.data
    for key in path:
        node = node.get(key, {}) if isinstance(node, dict) else {}
    return node if isinstance(node, dict) else {}


def _fmt(values) -> str:
    return "[" + ", ".join(f"{v:.6g}" for v in values) + "]"
