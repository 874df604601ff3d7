"""Residual vibration energy of a flexible mechanism, for judging a plan on any model of it.

The optimizer's ``residual_vibration`` term (:func:`~emdyn.optimization.transcription.vibration_energy`)
is a per-element measure of the model it solves on. Comparing inputs on another model --
the full 3-D antenna when the task used its in-plane reduction -- needs a measure that
separates vibration from rigid motion whatever the coordinates::

    E_vib(q, v) = 1/2 v' M v  -  1/2 p_r' (N' M N)^-1 p_r  +  sum_e 1/2 k_e (q_e - rest_e)^2

with ``M`` the residual's mass matrix ``dF_v/dv'`` (reflected rotor inertia included),
``N`` the columns of the *rigid* velocity coordinates (joints without a spring element:
a floating base, a motor hinge) and ``p_r = N' M v`` their generalized momenta. The
middle term is the kinetic energy of the rigid motion nearest to ``v`` in the kinetic-
energy metric (``min over v_r in span N of 1/2 (v - v_r)' M (v - v_r)`` is the first two
terms together), so ``E_vib`` is the elastic energy plus the kinetic energy of the
deformation rates alone: zero exactly when every spring is relaxed and the mechanism
moves rigidly -- a hinge that still drifts after a slew is not vibration. For a lightly
damped linear structure it is the energy of its elastic modes.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from emdyn.spec.schema import SpringDamper


def rigid_velocity_columns(model) -> list:
    """Velocity coordinates of joints that carry no spring element (sorted)."""
    tree = model.tree
    sprung = {f.joint for f in model.spec.force_elements if isinstance(f, SpringDamper)}
    return sorted(lk.v_index + k for lk in tree.links if lk.nv and lk.joint.name not in sprung for k in range(lk.nv))


def vibration_energy_function(model) -> ca.Function:
    """CasADi Function ``(x, p) -> E_vib`` [J] of the module docstring, for ``model``."""
    tree = model.tree
    nq, nv, nx = tree.nq, tree.nv, len(model.states)
    x, xd = ca.SX.sym("x", nx), ca.SX.sym("xd", nx)
    p = ca.SX.sym("p", len(model.parameters.names))
    F = model.residual(0.0, x, xd, p, ca.DM.zeros(len(model.spec.motors)))
    M = ca.jacobian(F[nq:nq + nv], xd[nq:nq + nv])  # F_v is affine in v': exactly M(q)
    v = x[nq:nq + nv]
    Mv = ca.mtimes(M, v)
    E = 0.5 * ca.dot(v, Mv)
    rigid = rigid_velocity_columns(model)
    if rigid:
        p_r = Mv[rigid]
        E -= 0.5 * ca.dot(p_r, ca.solve(M[rigid, rigid], p_r))
    names = model.parameters.names
    for f in model.spec.force_elements:
        lk = tree.link_of_joint(f.joint)
        if lk.nv == 0 or not isinstance(f, SpringDamper):
            continue
        k = p[names.index(f"force_elements.{f.name}.stiffness")]
        rest = p[names.index(f"force_elements.{f.name}.rest")]
        E += 0.5 * k * (x[lk.q_index] - rest) ** 2
    return ca.Function("vibration_energy", [x, p], [E], ["x", "p"], ["E"])


def residual_vibration(model, result, *, params=None, t_from=0.0):
    """``(t, E_vib)`` [s, J] of a simulation ``result`` of ``model`` from ``t_from`` on."""
    fn = vibration_energy_function(model)
    p = model.parameter_vector(params)
    keep = result.t >= t_from
    E = fn.map(int(keep.sum()))(result.x[keep].T, p)
    return result.t[keep], np.array(E).ravel()
