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

import sys
import types
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from emdyn.errors import EmdynError

#: Newton iterations allowed for the consistent x' (and algebraic x) at the point.
CONSISTENT_MAX_ITERS = 20
#: Residual norm accepted as consistent, relative to 1 + the size of the residual's terms
#: at x' = 0 (the larger of its norm and of |F_x| |x|: a bent flexible panel's are ~1e5 N m,
#: and the residual then stalls at ~1e-8 in round-off), and as on the loop constraints [m, rad].
CONSISTENT_TOL = 1e-10
LOOP_TOL = 1e-8
#: Gauss-Newton iterations and tolerance of :func:`equilibrium`.
EQUILIBRIUM_MAX_ITERS = 50
EQUILIBRIUM_TOL = 1e-10
#: A Gauss-Newton step below this (relative to 1 + max |x|) with the residual not yet zero is
#: a stall: the guess sits where the residual is flat in every direction it can move (robot3
#: in ideal mode, horizontal: the gravity torques ~ cos q have zero slope there).
EQUILIBRIUM_STALL = 1e-12
#: Then every joint coordinate [rad or m] is moved by this, at most EQUILIBRIUM_KICKS times.
EQUILIBRIUM_KICK = 1e-3
EQUILIBRIUM_KICKS = 3
#: Largest rotation [rad] one Gauss-Newton step may make in any joint angle or free
#: joint's attitude: beyond ~1 rad the linearisation says nothing about the residual, and
#: unbounded steps from a far guess jumped by 5e5 rad (fourbar from q = 0, motor mode).
EQUILIBRIUM_MAX_TURN = 1.0
#: A Gauss-Newton step that would turn a joint by more than this [rad] comes from a
#: linearisation that says nothing there: a turn along gravity's fall is tried first.
EQUILIBRIUM_FLAT_TURN = 10.0
#: That turn is the trust radius, halved up to this many times until it lowers |F|.
EQUILIBRIUM_FALL_HALVINGS = 4
ROTATION_NAMES = ("rx", "ry", "rz")


def quat_left(q) -> np.ndarray:
    """Matrix ``Q(q)`` with ``q (x) p = Q(q) p`` for quaternions (w, x, y, z)."""
    w, x, y, z = q
    return np.array([[w, -x, -y, -z],
                     [x, w, -z, y],
                     [y, z, w, -x],
                     [z, -y, x, w]])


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


@dataclass(frozen=True)
class _Jacobians:
    F_x: np.ndarray
    F_xd: np.ndarray
    F_u: np.ndarray
    R_x: np.ndarray       # of the residual proper (its constraint rows), for loops
    y_x: np.ndarray
    y_xd: np.ndarray
    y_u: np.ndarray


def _jacobian_function(model) -> ca.Function:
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


def _evaluate(fn, t, x, xd, p, u):
    vals = [np.array(ca.densify(v)) for v in fn(t, x, xd, p, u)]
    F, Fx, Fxd, Fu, Rx, y, yx, yxd, yu = vals
    return F.ravel(), _Jacobians(Fx, Fxd, Fu.reshape(len(x), len(u)), Rx, yx, yxd, yu.reshape(yx.shape[0], len(u)))


def _free_quaternions(model) -> list:
    """x index of each active free joint's quaternion, with the joint name."""
    return [(lk.q_index + 3, lk.joint.name) for lk in model.tree.links if lk.joint.type == "free" and lk.nq]


def normalise_quaternions(model, x) -> np.ndarray:
    """``x`` with every free joint's quaternion scaled to unit norm."""
    x = np.array(x, dtype=float)
    for xi, name in _free_quaternions(model):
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
    fn = fn or _jacobian_function(model)
    alg = np.array([s.algebraic for s in model.states], dtype=bool)
    x = np.array(x, dtype=float)
    xd = np.zeros_like(x)
    scale = None
    for _ in range(CONSISTENT_MAX_ITERS):
        F, J = _evaluate(fn, t, x, xd, p, u)
        if scale is None:  # at x' = 0: the net static terms, and |F_x| |x|, the size of the terms in x
            scale = 1.0 + max(np.linalg.norm(F), np.linalg.norm(np.abs(J.F_x) @ np.abs(x)))
        if np.linalg.norm(F) <= CONSISTENT_TOL * scale:
            return x, xd
        M = np.where(alg[None, :], J.F_x, J.F_xd)
        step = _solve(M, -F, "the consistent x' at the operating point")
        xd[~alg] += step[~alg]
        x[alg] += step[alg]
    raise EmdynError(f"no consistent x' at the operating point: residual {np.linalg.norm(F):.3g} after "
                     f"{CONSISTENT_MAX_ITERS} Newton iterations")


def _solve(M, rhs, what):
    try:
        cond = np.linalg.cond(M)
        if not np.isfinite(cond) or cond > 1e14:
            raise np.linalg.LinAlgError
        return np.linalg.solve(M, rhs)
    except np.linalg.LinAlgError:
        raise EmdynError(f"singular system for {what}: the DAE is not index 1 at this point (a loop at a "
                         "singular configuration, or an algebraic state that nothing determines)") from None


def _minimal_map(model, x_op, diff):
    """``T0``, ``L0`` between differential x entries and minimal coordinates, names,
    units, kinds, and (x index, minimal index) of each quaternion's rotation."""
    quats = {xi: name for xi, name in _free_quaternions(model)}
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
    Tl[dep, :] = -_solve(Cx[:, dep], Cx[:, ind], "the loops' dependent coordinates")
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
    fn = _jacobian_function(model)
    if model.has_loops:
        viol = _loop_violation(model, t, x, p, u)
        if viol > LOOP_TOL:
            raise EmdynError(f"x_op violates the loop constraints by {viol:.3g}: assemble it first "
                             "(model.assemble(q, v)) so the dependent coordinates follow the independent ones")
    x, xd = consistent_point(model, x, u, p, t, fn)
    _, J = _evaluate(fn, t, x, xd, p, u)

    alg = np.array([s.algebraic for s in model.states], dtype=bool)
    diff = ~alg
    # (1): w = (dx'_d, dx_a) = K_x dx_d + K_u du
    M = np.where(alg[None, :], J.F_x, J.F_xd)
    K = -_solve(M, np.hstack([J.F_x[:, diff], J.F_u]), "the linearized x'")
    n_d = int(diff.sum())
    Kx, Ku = K[:, :n_d], K[:, n_d:]
    Kd_x, Kd_u = Kx[diff], Ku[diff]          # rows of dx'_d
    Ka_x, Ka_u = Kx[alg], Ku[alg]            # rows of dx_a

    T0, L0, names, units, kinds, quats = _minimal_map(model, x, diff)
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


def _loop_violation(model, t, x, p, u) -> float:
    flags = np.array(model.constraint_rows, dtype=bool)
    R = np.array(model.residual(t, x, np.zeros_like(x), p, u)).ravel()
    return float(np.linalg.norm(R[flags]))


def equilibrium(model, x_guess=None, u=None, *, t=0.0, params=None) -> np.ndarray:
    """A static equilibrium: ``x`` with ``F(t, x, 0, p, u) = 0`` (q' = v' = I' = 0).

    Gauss-Newton in the minimal coordinates of :func:`linearize` (the quaternions'
    kinematic rows make the system one row per free joint overdetermined, but
    consistent), from ``x_guess`` (default the spec's start, velocities and currents as
    given) with inputs ``u`` (default zero: the unforced equilibrium). Where the
    equilibrium is not isolated (a free-floating body, a joint without stiffness)
    the step is the least-norm one. No step turns a joint by more than a trust radius
    (EQUILIBRIUM_MAX_TURN, halved after a step that raised |F| and doubled back after one
    that lowered it), and where the linearisation is flat the joints first turn the way
    gravity's potential falls (see :func:`_equilibrium_step`). The result is an
    equilibrium Newton reaches from the guess: not necessarily the nearest, and possibly an unstable one (see the
    eigenvalues of :func:`linearize` there; `emdyn modes` says so). Where Newton stalls
    (a zero step while the residual is not zero: the guess is a point where the residual
    is flat, as gravity's cos q at a horizontal arm) the joint coordinates are moved by
    EQUILIBRIUM_KICK and Newton goes on. Angles are returned
    within (-pi, pi] where whole turns do not change the residual (from robot3's
    horizontal start Newton winds joint 3 up by thousands of turns: an equivalent pose).

    Returns
    -------
    ndarray
        The full state.

    Raises
    ------
    ValueError
        ``x_guess`` or ``u`` of the wrong size or not finite.
    EmdynError
        No equilibrium within EQUILIBRIUM_MAX_ITERS iterations.
    """
    model.require_states("linearize")
    n = len(model.states)
    p = model.parameter_vector(params)
    x = model.default_x0() if x_guess is None else _finite_vector(x_guess, n, "x_guess", "states", model)
    u = np.zeros(len(model.inputs)) if u is None else _finite_vector(u, len(model.inputs), "u", "inputs", model)
    x = normalise_quaternions(model, x)
    zero = np.zeros(n)
    everything = np.ones(n, dtype=bool)
    first = np.abs(np.array(model.residual(t, x, zero, p, u)).ravel())

    def at_rest(x, F=None, Jx=None) -> bool:
        """Every row at rest to EQUILIBRIUM_TOL relative to its load at the guess and to
        the size of its terms |dF_i/dx| |x|, as in Model.initial_state (a heavy arm's
        torques, ~1e6 N m, settle at a rounding floor of ~2e-9, which the absolute bound
        1e-10 (1 + |x|) never admitted)."""
        F = np.array(model.residual(t, x, zero, p, u)).ravel() if F is None else F
        Jx = np.array(model.newton(t, x, zero, p, u, 0.0)) if Jx is None else Jx
        return bool(np.all(np.abs(F) <= EQUILIBRIUM_TOL * (1.0 + np.maximum(first, np.abs(Jx) @ np.abs(x)))))

    # the scalar joint coordinates (not quaternions), moved off a point where Newton stalls
    coordinates = [i for i, s in enumerate(model.states) if s.kind == "q" and s.unit in ("rad", "m")]
    angles = [i for i in coordinates if model.states[i].unit == "rad"]
    # each scalar joint's (q, q') state indices: its q turns with its joint force
    names = model.state_names
    rates = [(i, names.index(names[i] + "d")) for i in coordinates if names[i] + "d" in names]
    kicks, radius, previous, falling = 0, EQUILIBRIUM_MAX_TURN, None, False
    for _ in range(EQUILIBRIUM_MAX_ITERS):
        F = np.array(model.residual(t, x, zero, p, u)).ravel()
        Jx = np.array(model.newton(t, x, zero, p, u, 0.0))
        size = np.linalg.norm(F)
        if previous is not None:  # a trust radius: halved after a step that raised |F|
            falling = size < previous
            radius = min(2 * radius, EQUILIBRIUM_MAX_TURN) if falling else radius / 2
        previous = size
        if at_rest(x, F, Jx):
            # an angle Newton wound up by whole turns is the same pose within one turn,
            # unless a spring on it counts the turns
            for i in angles:
                if abs(x[i]) > np.pi:
                    turned = x.copy()
                    turned[i] = np.mod(x[i] + np.pi, 2 * np.pi) - np.pi
                    x = turned if at_rest(turned) else x
            for i in coordinates if kicks else ():  # a coordinate the residual does not see keeps no kick
                unkicked = x.copy()
                unkicked[i] -= kicks * EQUILIBRIUM_KICK
                x = unkicked if at_rest(unkicked) else x
            return x
        T0, _, _, _, _, quats = _minimal_map(model, x, everything)
        J = Jx @ T0
        lowers = lambda x_new: np.linalg.norm(np.array(model.residual(t, x_new, zero, p, u)).ravel()) \
            < size  # noqa: E731
        x_new = _equilibrium_step(x, F, J, T0, quats, angles, lowers,
                                  lambda: _fall_direction(model, x, rates, T0, params), radius)
        # a kick only where Newton is stuck, not where its tiny steps still lower |F|
        if kicks < EQUILIBRIUM_KICKS and not falling and \
                np.max(np.abs(x_new - x)) <= EQUILIBRIUM_STALL * (1.0 + np.max(np.abs(x))):
            kicks += 1
            x_new[coordinates] += EQUILIBRIUM_KICK
        x = x_new
    raise EmdynError(f"no static equilibrium found from the guess: residual {size:.3g} after "
                     f"{EQUILIBRIUM_MAX_ITERS} iterations (is there one with these inputs? Another x_guess may "
                     "reach one)")


def _retract(x, dz, T0, quats) -> np.ndarray:
    """x moved by the minimal-coordinate step ``dz`` (exact Gibbs retraction of each
    quaternion, which keeps |quat| = 1)."""
    x_new = x + T0 @ dz
    for xi, mi in quats:
        quat = quat_left(x[xi:xi + 4]) @ np.concatenate(([1.0], 0.5 * dz[mi:mi + 3]))
        x_new[xi:xi + 4] = quat / np.linalg.norm(quat)
    return x_new


def _turn(dz, T0, quats, angles) -> float:
    """The largest rotation [rad] the step ``dz`` makes in a joint angle or an attitude."""
    return max([np.max(np.abs((T0 @ dz)[angles]), initial=0.0)] + [np.linalg.norm(dz[mi:mi + 3]) for _, mi in quats])


def _fall_direction(model, x, rates, T0, params) -> np.ndarray:
    """Minimal-coordinate direction in which gravity pulls the scalar joints at x: the
    static joint forces ``-ID(q, 0, 0)`` of the mechanism (gravity's potential falls
    steepest along them; springs, motors and a loop's constraint forces are left out,
    the Newton steps that follow restore them). Not the accelerations of the released
    system: a double pendulum released horizontal swings its distal link up relative to
    the first, and Newton followed that to the upright equilibrium."""
    nq, nv = model.tree.nq, model.tree.nv
    force = -model.inverse_dynamics(x[:nq], np.zeros(nv), np.zeros(nv), params)
    dx = np.zeros_like(x)
    for i, j in rates:
        dx[i] = force[j - nq]
    return T0.T @ dx  # the scalar joints' columns of T0 are unit vectors


def _equilibrium_step(x, F, J, T0, quats, angles, lowers, fall, radius: float) -> np.ndarray:
    """One step of :func:`equilibrium`: Gauss-Newton's least-norm step, scaled down to
    turn no joint by more than ``radius`` [rad] (EQUILIBRIUM_MAX_TURN, halved by the
    caller after a step that raised |F|: bounded steps alone cycled between two poses of
    the four-bar from q = 0, |F| 0.21 and 0.24, for all 50 iterations).

    Where Gauss-Newton's step is longer than EQUILIBRIUM_FLAT_TURN or zero, its
    linearisation says nothing (a flat start: robot3 horizontal, where gravity's cos q has
    zero slope, gave 31963 rad with its motors and exactly zero without), and a turn of
    ``radius`` along the fall of gravity's potential is tried first, kept (or halved) if
    it lowers |F|: it leads to the equilibrium a released system settles in rather than to
    whichever one the rounding of a flat slope points at (robot3's upright link 3).
    Otherwise the step is not required to lower |F|: a line search or Levenberg-Marquardt
    damping that did crawled along the residual's valleys (robot3_parallelogram, the
    slider-crank from its dead point) and ran out of iterations where the bounded step
    converges; the trust radius stops the cycles instead.
    """
    def limited(dz):
        turn = _turn(dz, T0, quats, angles)
        return dz * (radius / turn) if turn > radius else dz

    newton = np.linalg.lstsq(J, -F, rcond=None)[0]
    stalled = np.max(np.abs(T0 @ newton), initial=0.0) <= EQUILIBRIUM_STALL * (1.0 + np.max(np.abs(x)))
    if stalled or _turn(newton, T0, quats, angles) > EQUILIBRIUM_FLAT_TURN:
        direction = fall()
        turn = _turn(direction, T0, quats, angles)
        if turn > 0:  # a force [N m], not a step: only its direction is used
            for halving in range(EQUILIBRIUM_FALL_HALVINGS + 1):
                x_new = _retract(x, direction * (radius * 0.5**halving / turn), T0, quats)
                if lowers(x_new):
                    return x_new
    return _retract(x, limited(newton), T0, quats)


def _finite_vector(value, size: int, name: str, what: str, model) -> np.ndarray:
    """``value`` as a float vector of ``size`` finite entries, or a ValueError that says
    which argument, what it should be and what it was."""
    try:
        v = np.array(value, dtype=float).ravel()
    except (TypeError, ValueError):
        raise ValueError(f"equilibrium: {name} must be a vector of {size} numbers (the model's {what}); "
                         f"got {value!r}") from None
    names = model.state_names if what == "states" else [i.name for i in model.inputs]
    if v.size != size:
        listed = ", ".join(names[:6]) + (", ..." if len(names) > 6 else "")
        raise ValueError(f"equilibrium: {name} has {v.size} entries; '{model.name}' has {size} {what} ({listed})")
    bad = np.flatnonzero(~np.isfinite(v))
    if bad.size:
        raise ValueError(f"equilibrium: {name} is not finite at {', '.join(names[i] for i in bad[:6])}")
    return v


class _CallableModule(types.ModuleType):
    """This module, callable as :func:`linearize`: importing it sets ``emdyn.linearize``
    to the module (the import system does), which must stay the function users call."""

    def __call__(self, model, *args, **kwargs):
        return linearize(model, *args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
