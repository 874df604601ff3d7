"""Static equilibrium of a model: the states at which it stays at rest under constant
inputs, by bounded Gauss-Newton on the residual in minimal coordinates."""

from __future__ import annotations

import numpy as np

from emdyn.analysis.point import minimal_map, normalise_quaternions, quat_left
from emdyn.errors import EmdynError
from emdyn.spec.limits import MAX_MAGNITUDE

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
#: unbounded steps from a far guess jump by huge angles
#: (benchmarks/README.md, "Design measurements: Equilibrium steps").
EQUILIBRIUM_MAX_TURN = 1.0
#: A Gauss-Newton step that would turn a joint by more than this [rad] comes from a
#: linearisation that says nothing there: a turn along gravity's fall is tried first.
EQUILIBRIUM_FLAT_TURN = 10.0
#: That turn is the trust radius, halved up to this many times until it lowers |F|.
EQUILIBRIUM_FALL_HALVINGS = 4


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
    within (-pi, pi] where whole turns do not change the residual: from a flat start
    Newton can wind a joint up by many whole turns, an equivalent pose
    (benchmarks/README.md, "Design measurements: Equilibrium steps").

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
    model.require_states("find an equilibrium of")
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
        the size of its terms |dF_i/dx| |x|, as in Model.initial_state: a heavy arm's large
        torques settle at a rounding floor that an absolute bound 1e-10 (1 + |x|) never
        admits (benchmarks/README.md, "Design measurements: Equilibrium tolerance")."""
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
    for iteration in range(EQUILIBRIUM_MAX_ITERS):
        F = np.array(model.residual(t, x, zero, p, u)).ravel()
        Jx = np.array(model.newton(t, x, zero, p, u, 0.0))
        if not (np.all(np.isfinite(F)) and np.all(np.isfinite(Jx))):  # not for LAPACK to find
            raise EmdynError("no static equilibrium found from the guess: the residual or its Jacobian is not "
                             f"finite at iteration {iteration + 1} (the guess or a step went beyond the model's "
                             "range; try another x_guess)")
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
        T0, _, _, _, _, quats = minimal_map(model, x, everything)
        J = Jx @ T0
        lowers = lambda x_new, size=size: np.linalg.norm(np.array(model.residual(t, x_new, zero, p, u)).ravel()) \
            < size
        x_new = _equilibrium_step(x, F, J, T0, quats, angles, lowers,
                                  lambda x=x, T0=T0: _fall_direction(model, x, rates, T0, params), radius)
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
    the first, and Newton would follow that to the upright equilibrium."""
    nq, nv = model.tree.nq, model.tree.nv
    force = -model.inverse_dynamics(x[:nq], np.zeros(nv), np.zeros(nv), params)
    dx = np.zeros_like(x)
    for i, j in rates:
        dx[i] = force[j - nq]
    return T0.T @ dx  # the scalar joints' columns of T0 are unit vectors


def _equilibrium_step(x, F, J, T0, quats, angles, lowers, fall, radius: float) -> np.ndarray:
    """One step of :func:`equilibrium`: Gauss-Newton's least-norm step, scaled down to
    turn no joint by more than ``radius`` [rad] (EQUILIBRIUM_MAX_TURN, halved by the
    caller after a step that raised |F|: with a fixed bound alone the steps can cycle
    between two poses until the iterations run out).

    Where Gauss-Newton's step is longer than EQUILIBRIUM_FLAT_TURN or zero, its
    linearisation says nothing (a flat start, such as robot3 horizontal, where gravity's
    cos q has zero slope: the step is then huge with motors and exactly zero without), and
    a turn of ``radius`` along the fall of gravity's potential is tried first, kept (or
    halved) if it lowers |F|: it leads to the equilibrium a released system settles in
    rather than to whichever one the rounding of a flat slope points at (robot3's upright
    link 3). Otherwise the step is not required to lower |F|: a line search or
    Levenberg-Marquardt damping that requires it crawls along the residual's valleys and
    runs out of iterations where the bounded step converges; the trust radius stops the
    cycles instead (benchmarks/README.md, "Design measurements: Equilibrium steps").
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
    far = np.flatnonzero(np.abs(v) > MAX_MAGNITUDE)  # (1e300 overflowed the Jacobians into LAPACK)
    if far.size:
        raise ValueError(f"equilibrium: {name} is beyond any mechanism at {', '.join(names[i] for i in far[:6])} "
                         f"(|value| <= {MAX_MAGNITUDE:g})")
    return v
