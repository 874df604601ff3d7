"""Exact linearization of a model's DAE about an operating point: ``dz' = A dz + B du``.

The model is the implicit DAE ``F(t, x, x', p, u) = 0`` (seed Eq. 20) with named outputs
``y(t, x, x', p, u)``. About a consistent point ``(x0, x0', u0)`` its first-order
perturbation is ::

    F_x dx + F_x' dx' + F_u du = 0,        dy = y_x dx + y_x' dx' + y_u du.

Every Jacobian is CasADi's automatic derivative of the symbolic model (no finite
differences), so A, B, C, D are exact to rounding, motor currents included.

State of the linear model
-------------------------
``x`` splits into differential entries ``d`` (q, v, currents) and algebraic entries
``a`` (a current with ``La = 0``; a loop's multipliers lambda, mu or accelerations a).
The unknowns ``w = (dx'_d, dx_a)`` solve the square system ::

    [F_x'[:, d]  F_x[:, a]] w = -(F_x[:, d] dx_d + F_u du)                      (1)

which is non-singular for index-1 models (``E = F_x'`` itself when nothing is
algebraic). For loops the residual used is the model's ``init_residual`` (constraint
rows replaced by their time derivatives: the hidden constraints), for which (1) is
non-singular too; without loops it equals the residual.

Minimal coordinates ``z``: ``x = x0 (+) T z`` with

- joint coordinates, velocities and currents: ``dx = z`` (unchanged, same names);
- a free joint's quaternion (4 coordinates, 3 DOF) replaced by a small rotation
  ``r = (rx, ry, rz)`` [rad] in the *child (body) frame*: ``quat = quat0 (x) (1, r/2)``,
  normalised -- the Gibbs (Cayley) chart, whose inverse is
  ``r = 2 vec(c) / scal(c)`` with ``c = quat0* (x) quat``. To first order ``r`` is the
  rotation vector (``quat0 (x) exp(r/2)``: the two charts differ at third order, so A is
  the same). Its position part stays ``(px, py, pz)`` in the parent joint frame and its
  velocities ``(wx, wy, wz, vx, vy, vz)`` (child frame) are already minimal. Hence A has
  no spurious zero eigenvalue from the quaternion's norm;
- a closed loop's dependent coordinates follow from the linearized constraints,
  ``Phi_q dq = 0`` and ``d(J_c v) = J_c dv + (J_c v)_q dq = 0``: ``z`` holds only the
  independent q and v (the model's own partition: motor-driven joints preferred), the
  multipliers are eliminated by (1).

With ``L`` the linear left inverse of ``T`` (``L T = I``), ``A = L K_x T`` and
``B = L K_u`` where ``w = K_x dx_d + K_u du`` solves (1). The inverse charts' second
derivative would add ``D^2 psi[T dz, x0']`` at a point that is not at rest; it vanishes
here: the loop chart is linear, and the Gibbs chart's is ``-2 (v_a s_b + v_b s_a)``
(``v``, ``s``: vector and scalar parts of ``quat0* (x) .``), zero because both the tangent
directions ``quat0 (x) (0, r/2)`` and the rate ``quat0' = quat0 (x) (0, w/2)`` have
``s = 0``. The ``-[w]x / 2`` block of a spinning body then comes out of ``K_x`` alone.

Outputs: ``C``, ``D`` from ``y`` with ``dx' = A dx + B du`` (and the algebraic
``dx_a``) substituted to first order.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from emdyn.analysis.point import (
    LOOP_TOL,
    consistent_point,
    evaluate,
    jacobian_function,
    loop_violation,
    minimal_map,
    normalise_quaternions,
    quat_left,
    solve_checked,
)
from emdyn.errors import EmdynError


@dataclass(frozen=True)
class LinearModel:
    """``dz' = A dz + B du``, ``dy = C dz + D du`` about an operating point.

    Attributes
    ----------
    A, B, C, D : ndarray
        (n x n), (n x m), (ny x n), (ny x m) in SI units of the named entries.
    state_names, state_units, state_kinds : tuple of str
        Minimal states ``z``; kinds "q" (positions, a free joint's small rotation
        ``<joint>.rx|ry|rz`` [rad] included), "v", "i" (motor currents).
    input_names, output_names : tuple of str
    t : float
        Time [s] the point is taken at.
    x_op, xd_op, u_op, p : ndarray
        The consistent operating point (full model x, x', inputs, parameters). ``xd_op``
        is not zero unless the point is an equilibrium.
    tangent : ndarray
        ``T`` (len(x) x n): ``dx = T dz`` to first order (algebraic rows zero; see
        :meth:`algebraic_response`).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    state_names: tuple
    state_units: tuple
    state_kinds: tuple
    input_names: tuple
    output_names: tuple
    t: float
    x_op: np.ndarray
    xd_op: np.ndarray
    u_op: np.ndarray
    p: np.ndarray
    tangent: np.ndarray
    # chart data for :meth:`retract`: the minimal-coordinate map before loop reduction
    _minimal_tangent: np.ndarray = field(repr=False, default=None)
    _reduction: np.ndarray = field(repr=False, default=None)
    _quaternions: tuple = field(repr=False, default=())
    _algebraic_gain: tuple = field(repr=False, default=())

    @property
    def n_states(self) -> int:
        return self.A.shape[0]

    @property
    def position_indices(self) -> tuple:
        """Indices of the position coordinates (kind "q") in ``z``."""
        return tuple(k for k, kind in enumerate(self.state_kinds) if kind == "q")

    def eigenvalues(self) -> np.ndarray:
        return np.linalg.eigvals(self.A)

    def algebraic_response(self, dz, du=None) -> np.ndarray:
        """First-order change of the algebraic entries of x (multipliers, La = 0
        currents), in x order, for a state change ``dz`` and input change ``du``."""
        Kz, Ku, idx = self._algebraic_gain
        out = np.zeros(len(self.x_op))
        if len(idx):
            du = np.zeros(len(self.u_op)) if du is None else np.asarray(du, float)
            out[list(idx)] = Kz @ np.asarray(dz, float) + Ku @ du
        return out

    def retract(self, dz) -> np.ndarray:
        """Full model state ``x0 (+) dz``: quaternions by the (exact) Gibbs chart, all
        else to first order through ``T`` (a loop's dependent coordinates included; use
        :meth:`emdyn.model.Model.assemble` to put them back on the constraints)."""
        dz = np.asarray(dz, dtype=float)
        dm = self._reduction @ dz
        x = self.x_op + self._minimal_tangent @ dm
        for xi, mi in self._quaternions:
            r = dm[mi:mi + 3]
            c = np.concatenate(([1.0], 0.5 * r))
            quat = quat_left(self.x_op[xi:xi + 4]) @ c
            x[xi:xi + 4] = quat / np.linalg.norm(quat)
        return x

    def simulate_free(self, dz0, t):
        """Unforced linear response ``dz(t) = expm(A t) dz0`` at times ``t`` (rows)."""
        from scipy.linalg import expm

        return np.array([expm(self.A * tk) @ np.asarray(dz0, float) for tk in np.atleast_1d(t)])


def _loop_reduction(model, J, T0, diff):
    """``T_loop`` (n_min x n_red) and the kept minimal indices: dependent coordinates
    from the linearized position and velocity constraints."""
    n_min = T0.shape[1]
    if not model.has_loops:
        return np.eye(n_min), list(range(n_min))
    flags = np.array(model.constraint_rows, dtype=bool)
    Cx = J.R_x[flags][:, np.flatnonzero(diff)] @ T0          # 2m x n_min
    # the model's dependent coordinates, where they are minimal coordinates themselves
    nq = model.tree.nq
    d_idx = list(np.flatnonzero(diff))
    dep_x = list(model.loops.dependent_q) + [nq + k for k in model.loops.dependent_v]
    dep = []
    for xi in dep_x:
        col = np.zeros(len(d_idx))
        col[d_idx.index(xi)] = 1.0
        hits = np.flatnonzero(np.all(np.isclose(T0, col[:, None]), axis=0))
        dep.append(int(hits[0]) if len(hits) else -1)
    if -1 in dep or np.linalg.matrix_rank(Cx[:, dep]) < len(dep):
        # a quaternion entry was chosen (or the partition degenerated here): pivoted QR
        from scipy.linalg import qr

        _, _, piv = qr(Cx, pivoting=True)
        dep = sorted(int(k) for k in piv[:Cx.shape[0]])
    ind = [k for k in range(n_min) if k not in dep]
    Tl = np.zeros((n_min, len(ind)))
    Tl[ind, range(len(ind))] = 1.0
    Tl[dep, :] = -solve_checked(Cx[:, dep], Cx[:, ind], "the loops' dependent coordinates")
    return Tl, ind


def linearize(model, x_op=None, u_op=None, *, t=0.0, params=None) -> LinearModel:
    """Exact linearization of ``model`` about ``(x_op, u_op)``.

    Parameters
    ----------
    model : emdyn.model.Model
    x_op : array, optional
        Full model state (``model.state_names``); default ``model.default_x0()`` (with
        loops and ``params``: the start assembled again with them). Its
        quaternions are normalised and its algebraic entries (multipliers, ``La = 0``
        currents) re-solved; with loops its q, v must satisfy the constraints
        (``model.assemble``).
    u_op : array, optional
        Driver inputs [V]; default the spec's inputs at ``t``.
    t : float
        Time [s] of the point.
    params : dict, optional
        Parameter overrides {name: SI value}.

    Returns
    -------
    LinearModel
        ``A = L K_x T``, ``B = L K_u`` and C, D as in the module docstring.

    Raises
    ------
    EmdynError
        Wrong sizes, a point off the loop constraints, or a singular (not index-1) point.
    """
    model.require_states("linearize")
    n = len(model.states)
    p = model.parameter_vector(params)
    if x_op is not None:
        x = np.asarray(x_op, dtype=float).ravel()
    elif params and model.has_loops:  # new lengths or offsets: the start assembled again, as simulate() does
        x = model.initial_state(params=params)[0]
    else:
        x = model.default_x0()
    if x.shape != (n,):
        raise EmdynError(f"x_op has {x.size} entries; {model.name} has {n} states {model.state_names}")
    u = model.input_values(t) if u_op is None else np.atleast_1d(np.asarray(u_op, dtype=float)).ravel()
    if u.shape != (len(model.inputs),):
        raise EmdynError(f"u_op has {u.size} entries; {model.name} has inputs "
                         f"{tuple(i.name for i in model.inputs)}")
    x = normalise_quaternions(model, x)
    fn = jacobian_function(model)
    if model.has_loops:
        viol = loop_violation(model, t, x, p, u)
        if viol > LOOP_TOL:
            raise EmdynError(f"x_op violates the loop constraints by {viol:.3g}: assemble it first "
                             "(model.assemble(q, v)) so the dependent coordinates follow the independent ones")
    x, xd = consistent_point(model, x, u, p, t, fn)
    _, J = evaluate(fn, t, x, xd, p, u)

    alg = np.array([s.algebraic for s in model.states], dtype=bool)
    diff = ~alg
    # (1): w = (dx'_d, dx_a) = K_x dx_d + K_u du
    M = np.where(alg[None, :], J.F_x, J.F_xd)
    K = -solve_checked(M, np.hstack([J.F_x[:, diff], J.F_u]), "the linearized x'")
    n_d = int(diff.sum())
    Kx, Ku = K[:, :n_d], K[:, n_d:]
    Kd_x, Kd_u = Kx[diff], Ku[diff]          # rows of dx'_d
    Ka_x, Ka_u = Kx[alg], Ku[alg]            # rows of dx_a

    T0, L0, names, units, kinds, quats = minimal_map(model, x, diff)
    Tl, ind = _loop_reduction(model, J, T0, diff)
    T = T0 @ Tl                              # dx_d = T dz
    L = L0[ind]                              # dz = L dx_d   (selection after L0)
    A = L @ Kd_x @ T
    B = L @ Kd_u
    C = J.y_x[:, diff] @ T + J.y_x[:, alg] @ Ka_x @ T + J.y_xd[:, diff] @ Kd_x @ T
    D = J.y_u + J.y_x[:, alg] @ Ka_u + J.y_xd[:, diff] @ Kd_u
    tangent = np.zeros((n, T.shape[1]))
    tangent[diff] = T
    minimal_full = np.zeros((n, T0.shape[1]))
    minimal_full[diff] = T0
    return LinearModel(
        A=A, B=B, C=C, D=D,
        state_names=tuple(names[k] for k in ind), state_units=tuple(units[k] for k in ind),
        state_kinds=tuple(kinds[k] for k in ind),
        input_names=tuple(i.name for i in model.inputs), output_names=tuple(model.output_names),
        t=float(t), x_op=x, xd_op=xd, u_op=u, p=p, tangent=tangent,
        _minimal_tangent=minimal_full, _reduction=Tl, _quaternions=tuple(quats),
        _algebraic_gain=(Ka_x @ T, Ka_u, tuple(int(k) for k in np.flatnonzero(alg))),
    )


