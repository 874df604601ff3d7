"""Modes of a linearized model: frequencies, damping, kind and shape of each eigenvalue of A.

For each eigenvalue ``lambda`` of ``A`` (:mod:`emdyn.analysis.linear`)::

    natural frequency  f = |lambda| / (2 pi)  [Hz]
    damping ratio      zeta = -Re(lambda) / |lambda|

A complex-conjugate pair is one mode (reported with Im > 0); a real eigenvalue is a
first-order mode (zeta = 1 when stable: its ``f`` is the corner frequency).

Kind:

- ``rigid-body``: one per vector of A's null space (singular values ``<= NULL_TOL *
  ||A||_2``): a free base's 6 translations and rotations, a joint without stiffness. A
  rigid mode is usually a Jordan block of the zero eigenvalue (position and velocity:
  two zero eigenvalues, one eigenvector), whose computed eigenvalues scatter by up to
  ``sqrt(eps) ||A||`` -- in a stiff model (a flexible antenna, whose current loops make
  ||A|| large) that is more than its slowest structural modes, so no threshold on
  |lambda| can tell them apart
  (benchmarks/README.md, "Design measurements: Rigid-mode null space").
  The generalized null space ``ker A^k`` (grown by projections, each step an SVD with
  the same tolerance) gives the algebraic multiplicity ``n0`` of the zero eigenvalue
  instead, and the ``n0`` eigenvalues nearest 0 are the rigid modes' ones.
- ``electrical``: the motor currents' share of the mode's participation is at least
  ``ELECTRICAL_SHARE`` (a current-feedback driver's loop, a locked rotor's La/Ra pole);
- ``electromechanical``: the currents' share is at least ``ELECTROMECHANICAL_SHARE``;
- ``mechanical`` otherwise (structural: joints, springs, flexible elements).

Participation: ``p_k = |w_k* v_k| / sum_j |w_j* v_j|`` with ``v``, ``w`` the right and
left eigenvectors (Perez-Arriaga, Verghese & Schweppe 1982). Unlike eigenvector
magnitudes it does not depend on the units of the states (amperes against radians), and
it needs no mass or inductance matrix: it is the energy-like share of each state in the
mode, which for a mode exchanging kinetic and magnetic energy (rotor inertia against the
back-EMF "spring" ``N^2 Ka Kb / La``) is about half the currents'.

Mode shapes are the right eigenvector's position entries (joint coordinates, a free
joint's small rotations), scaled so that the largest is 1 and real.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

#: Singular values of A below this fraction of ||A||_2 span its null space (the rigid
#: modes); singular values are perturbed by eps ||A|| only, so this can be tight. Each
#: step that grows the generalized null space takes in a slow mode with |lambda| below
#: about sqrt(NULL_TOL ||A||): a looser value counts a stiff model's slow drive mode as
#: one more zero eigenvalue and drops it from the table, and the shipped specs' counts
#: of zero eigenvalues do not depend on the value well around this one
#: (benchmarks/README.md, "Design measurements: Rigid-mode null space").
NULL_TOL = 1e-12
#: Shares of motor-current participation from which a mode is electromechanical, and
#: electrical (the mechanical states then take less than 1 % of it).
ELECTROMECHANICAL_SHARE = 0.1
ELECTRICAL_SHARE = 0.99
#: States listed as a mode's dominant ones: participation at least this fraction of the largest.
DOMINANT_FRACTION = 0.3
#: At most this many dominant states are listed.
MAX_DOMINANT = 4
KINDS = ("rigid-body", "mechanical", "electromechanical", "electrical")

#: Decimals of the damping ratio in :meth:`ModalResult.table`.
ZETA_DIGITS = 4
#: A mode grows when Re(lambda) exceeds this fraction of max(|lambda|, 1 1/s): an undamped
#: mode's computed eigenvalue has a real part of rounding size, of either sign, which an
#: exact test `> 0` would call unstable
#: (benchmarks/README.md, "Design measurements: Mode growth test").
GROWTH_TOL = 1e-9


@dataclass(frozen=True)
class Mode:
    """One mode of A.

    Attributes
    ----------
    eigenvalue : complex
        [1/s] (Im >= 0 for a pair).
    frequency : float
        ``|lambda| / 2 pi`` [Hz] (0 for rigid-body modes).
    damping_ratio : float
        ``-Re(lambda)/|lambda|`` (nan for rigid-body modes).
    kind : {"rigid-body", "mechanical", "electromechanical", "electrical"}
    electrical_share : float
        Participation of the current states (0..1).
    participation : ndarray
        Per state of the linear model (sums to 1).
    shape : ndarray (complex)
        Right eigenvector's entries at the position states, largest = 1.
    vector : ndarray (complex)
        The whole right eigenvector (same scaling).
    dominant : tuple of str
        States with the largest participation.
    oscillatory : bool
        A complex pair.
    """

    eigenvalue: complex
    frequency: float
    damping_ratio: float
    kind: str
    electrical_share: float
    participation: np.ndarray
    shape: np.ndarray
    vector: np.ndarray
    dominant: tuple
    oscillatory: bool

    @property
    def grows(self) -> bool:
        """Re(lambda) > 0 beyond rounding (:data:`GROWTH_TOL`); never for a rigid-body mode."""
        lam = self.eigenvalue
        return self.kind != "rigid-body" and lam.real > GROWTH_TOL * max(abs(lam), 1.0)


def format_zeta(z: float) -> str:
    """A damping ratio to ZETA_DIGITS decimals ("-" for none): a round-off below half the
    last digit prints 0, not "-0.0000" (the table and the mode plots)."""
    if np.isnan(z):
        return "-"
    return f"{0.0 if abs(z) < 0.5 * 10.0**-ZETA_DIGITS else z:.{ZETA_DIGITS}f}"


@dataclass(frozen=True)
class ModalResult:
    """The modes of a :class:`~emdyn.analysis.linear.LinearModel`, rigid-body modes first,
    then by increasing frequency.

    Attributes
    ----------
    modes : tuple of Mode
    linear_model : LinearModel
    eigenvalues : ndarray
        All eigenvalues of A (pairs counted twice).
    position_names : tuple of str
        Names of the entries of each mode's ``shape``.
    n_zero_eigenvalues : int
        Algebraic multiplicity of the zero eigenvalue (dimension of the generalized null
        space of A).
    """

    modes: tuple
    linear_model: object
    eigenvalues: np.ndarray
    position_names: tuple
    n_zero_eigenvalues: int

    @property
    def frequencies(self) -> np.ndarray:
        return np.array([m.frequency for m in self.modes])

    @property
    def damping_ratios(self) -> np.ndarray:
        return np.array([m.damping_ratio for m in self.modes])

    @property
    def kinds(self) -> tuple:
        return tuple(m.kind for m in self.modes)

    def of_kind(self, kind: str) -> tuple:
        return tuple(m for m in self.modes if m.kind == kind)

    def table(self, n=None) -> str:
        """A text table: index, frequency [Hz], damping ratio, kind, dominant states."""
        rows = [f"{'#':>3}  {'f [Hz]':>11}  {'zeta':>8}  {'kind':<17}  dominant states"]
        shown = self.modes[:n] if n else self.modes
        for k, m in enumerate(shown, start=1):
            zeta = format_zeta(m.damping_ratio)
            freq = f"{m.frequency:11.5g}" if m.oscillatory or m.kind == "rigid-body" else f"{m.frequency:10.5g}r"
            rows.append(f"{k:>3}  {freq:>11}  {zeta:>8}  {m.kind:<17}  {', '.join(m.dominant)}")
        if any(not m.oscillatory and m.kind != "rigid-body" for m in shown):
            rows.append("r: a real eigenvalue (first-order mode): f is its corner frequency |lambda|/2pi")
        return "\n".join(rows)


def _normalise(vec, idx):
    """Scale so that the largest entry among ``idx`` (all entries if none) is 1."""
    ref = vec[idx] if len(idx) and np.max(np.abs(vec[idx])) > 0 else vec
    k = int(np.argmax(np.abs(ref)))
    return vec / ref[k]


def _null(M, tol):
    """Orthonormal basis (columns) of the null space of M: singular values <= tol."""
    _, s, Vh = np.linalg.svd(M)
    return Vh[np.sum(s > tol):].conj().T


def _generalized_null_dimension(A, tol) -> int:
    """dim ker A^n, grown as K_{j+1} = {x : A x in K_j} without forming powers of A."""
    Q = _null(A, tol)
    while Q.shape[1] and Q.shape[1] < A.shape[0]:
        Q_next = _null(A - Q @ (Q.conj().T @ A), tol)
        if Q_next.shape[1] <= Q.shape[1]:
            break
        Q = Q_next
    return Q.shape[1]


def _rigid_basis(A, tol):
    """Null space of A (its rigid-body modes: one per zero eigenvalue's eigenvector, the
    geometric multiplicity), as columns with a 1 at one state each and 0 at the
    others' pivots, so that each names the coordinate that moves freely."""
    null = _null(A, tol).real
    if null.shape[1] == 0:
        return null
    _, _, piv = sla.qr(null.T, pivoting=True)
    rows = piv[:null.shape[1]]
    basis = null @ np.linalg.inv(null[rows])
    basis[np.abs(basis) < 1e-12] = 0.0
    return basis[:, np.argsort(rows)]


def _mode(lk, v, part, names, pos, cur, *, rigid):
    share = float(part[cur].sum())
    vec = _normalise(v.astype(complex), pos)
    if rigid:
        kind, freq, zeta = "rigid-body", 0.0, float("nan")
    else:
        kind = ("electrical" if share >= ELECTRICAL_SHARE else
                "electromechanical" if share >= ELECTROMECHANICAL_SHARE else "mechanical")
        freq, zeta = abs(lk) / (2 * np.pi), -lk.real / abs(lk)
    dominant = tuple(names[j] for j in np.argsort(-part)[:MAX_DOMINANT]
                     if part[j] >= DOMINANT_FRACTION * part.max())
    return Mode(complex(lk), float(freq), float(zeta), kind, share, part, vec[pos], vec, dominant,
                bool(not rigid and lk.imag != 0))


def modes(linear_model) -> ModalResult:
    """Eigen-decomposition of ``linear_model.A`` into classified modes.

    Parameters
    ----------
    linear_model : LinearModel

    Returns
    -------
    ModalResult
    """
    lm = linear_model
    A = lm.A
    names = lm.state_names
    pos = list(lm.position_indices)
    cur = np.array([k == "i" for k in lm.state_kinds], dtype=bool)
    tol = NULL_TOL * max(np.linalg.norm(A, 2), 1.0)
    lam, W, V = sla.eig(A, left=True, right=True)
    n_zero = _generalized_null_dimension(A, tol) if A.size else 0
    zero = set(np.argsort(np.abs(lam), kind="stable")[:n_zero].tolist())
    out = [_mode(0.0, v, np.abs(v) / np.abs(v).sum(), names, pos, cur, rigid=True)
           for v in _rigid_basis(A, tol).T]
    for k, lk in enumerate(lam):
        if k in zero or lk.imag < 0:
            continue  # rigid (above), or the conjugate of a pair: reported once
        v, w = V[:, k], W[:, k]
        part = np.abs(np.conj(w) * v)
        out.append(_mode(complex(lk), v, part / part.sum(), names, pos, cur, rigid=False))
    out.sort(key=lambda m: (m.kind != "rigid-body", m.frequency, -m.eigenvalue.real))
    return ModalResult(tuple(out), lm, lam, tuple(names[j] for j in pos), n_zero)
