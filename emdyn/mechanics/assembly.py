"""Assembly of closed loops: the nearest consistent configuration and velocity.

Given approximate joint positions (the spec's q0), Newton's method on the closure rows
``Phi(q) = 0`` moves only the *dependent* coordinates, holding the independent ones (by
preference the motor-driven joints) at their given values; velocities are then projected
onto ``J_c v = 0`` the same way. This is generalized coordinate partitioning (Wehage &
Haug 1982) applied once, at the start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from emdyn.errors import AssemblyError

#: Converged when max |Phi| falls below this [m or rad].
ASSEMBLY_TOL = 1e-13
ASSEMBLY_MAX_ITER = 50
#: Newton steps taken past convergence (on q, then on v), until the iterate repeats: the
#: result is then the floating-point fixed point, or the smallest point of the cycle the
#: rounding keeps it in (a coordinate can flip between two neighbouring doubles), not the
#: last iterate of a path whose rounding (LAPACK's, which differs between builds) it would
#: carry. q0 and v0 are written into the generated C, which must come out the same on every
#: machine, and a perturbation of the steps far below the tolerance moves the plain last
#: iterate (benchmarks/README.md, "Design measurements: Reproducible generated C").
ASSEMBLY_POLISH = 20
#: Newton steps longer than this [rad or m] are scaled down (stay on the nearest branch).
MAX_STEP = 0.5


@dataclass(frozen=True)
class Assembled:
    q: np.ndarray
    v: np.ndarray
    iterations: int
    residual: float


def assemble(phi, phi_q, jc, q_guess, v_guess, dependent, row_owner, *, tol=ASSEMBLY_TOL,
             max_iter=ASSEMBLY_MAX_ITER) -> Assembled:
    """Consistent (q, v) near (q_guess, v_guess), moving only ``dependent`` coordinates.

    Parameters
    ----------
    phi, phi_q : callable q -> ndarray
        Closure rows [m or rad] and their Jacobian in q (all rows, redundant ones included).
    jc : callable q -> ndarray
        Velocity-constraint matrix ``J_c(q)`` (``J_c v = 0``).
    q_guess, v_guess : array_like
        Approximate positions [rad or m] and velocities [rad/s or m/s]; the independent
        entries are kept as given.
    dependent : (tuple of int, tuple of int)
        Dependent q coordinates (columns of ``phi_q``) and dependent v coordinates
        (columns of ``jc``): the only ones moved.
    row_owner : sequence of str
        Cut joint of each row, for messages.
    tol, max_iter : float, int
        Convergence threshold on max |Phi| [m or rad] and most Newton iterations.

    Raises
    ------
    AssemblyError
        When the loops cannot be closed from ``q_guess``.
    """
    dep_q, dep_v = (list(d) for d in dependent)
    q = np.array(q_guess, dtype=float)
    res = np.abs(phi(q)).max(initial=0.0)
    it = 0
    while res > tol and it < max_iter:
        J = phi_q(q)[:, dep_q]
        step, *_ = np.linalg.lstsq(J, -phi(q), rcond=None)
        longest = np.abs(step).max(initial=0.0)
        if longest > MAX_STEP:
            step *= MAX_STEP / longest
        q[dep_q] += step
        res = np.abs(phi(q)).max(initial=0.0)
        it += 1
    if res <= tol:
        q = fixed_point(q, lambda q: _moved(q, dep_q, np.linalg.lstsq(phi_q(q)[:, dep_q], -phi(q), rcond=None)[0]))
        res = np.abs(phi(q)).max(initial=0.0)
    if not res <= tol:
        rows = np.abs(phi(q))
        loops = sorted({row_owner[i] for i in np.flatnonzero(~(rows <= tol))})  # NaN rows included
        raise AssemblyError(f"cannot assemble the loop(s) closed by {loops}: closure residual "
                            f"{res:.3g} (m or rad) after {it} Newton iterations on the dependent coordinates "
                            f"{dep_q}; check the link lengths and the approximate q0 of the loop's joints",
                            loops, res)
    v = np.array(v_guess, dtype=float)
    J = jc(q)
    if J.size and dep_v:
        v = fixed_point(v, lambda v: _moved(v, dep_v, np.linalg.lstsq(J[:, dep_v], -exact_product(J, v),
                                                                      rcond=None)[0]))
    return Assembled(q, v, it, float(res))


def _moved(x, index, step) -> np.ndarray:
    out = x.copy()
    out[index] += step
    return out


def exact_product(A, x) -> np.ndarray:
    """A x with exactly rounded sums (math.fsum): the same on every BLAS."""
    return np.array([math.fsum(a * b for a, b in zip(row, x)) for row in np.asarray(A, dtype=float)])


def fixed_point(x, update, limit: int = ASSEMBLY_POLISH) -> np.ndarray:
    """Iterate ``x <- update(x)`` until an iterate repeats; return the smallest (in
    lexicographic order) point of the cycle reached, a fixed point being a cycle of one.
    Two paths that differ only in rounding end in the same cycle, so they return the
    same point; after ``limit`` updates without a repeat, the last iterate."""
    seen = [np.array(x, dtype=float)]
    for _ in range(limit):
        nxt = update(seen[-1])
        for k, old in enumerate(seen):
            if np.array_equal(nxt, old):
                return min(seen[k:], key=tuple)
        seen.append(nxt)
    return seen[-1]
