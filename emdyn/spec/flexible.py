"""Flexible beams as lumped masses joined by massless elastic elements.

A body declared ``flexible`` (a panel or beam of length L along its body x axis, a
rectangular width x thickness cross-section, mass m) expands into ``n`` elements:

- ``n + 1`` lumped masses at the nodes x_k = k L / n (half masses at both ends), each with
  the rotary inertia of the slab of panel it stands for. Node 0 is the body itself (its
  frame at the root, x = 0), so joints and markers that name the body keep working.
- Between node k-1 and node k a rigid massless bar; at node k-1 a three-axis hinge of
  revolute joints -- torsion about x, then bending about y and z -- with rotational
  springs ``GJ/l``, ``EI_y/l``, ``EI_z/l`` (l = L/n) and optional stiffness-proportional
  structural damping. This is Hencky's bar-chain discretisation of the Euler-Bernoulli
  beam. At the clamped root the bending hinge carries only half an element's curvature,
  so its springs are ``2 EI/l``: the first bending frequency then converges as ~1/n^2,
  much faster than with ``EI/l``; torsion is a plain spring chain and keeps ``GJ/l``
  there (benchmarks/README.md, "Design measurements: Flexible beam discretisation").

Why these relative coordinates: with massless elements only the nodes' relative
*rotations* store elastic energy in pure bending and torsion; axial and shear
deformation of a slender panel are orders of magnitude stiffer and are left out, which
keeps three coordinates per element and no artificially stiff ones. The two massless
bodies between the hinge axes of an element carry no inertia; they only order the
three rotations.

Stiffness: either given (``stiffness: {EI_y, EI_z, GJ}`` [N m^2]) or calibrated so the
lumped model's first bending frequency, the panel clamped at its root, equals
``first_frequency``: all three stiffnesses share one Young's modulus E (EI_y = E W D^3/12,
EI_z = E D W^3/12, GJ = E/(2(1 + nu)) * beta W D^3 for a rectangle), and since the
frequencies scale exactly with sqrt(E), one eigen-solve gives E. That solve, and the first
bending frequency the damping is set at, are done in plain Python floats
(:func:`lowest_bending_frequency`), not by LAPACK: both numbers are written into the
generated C, which must come out byte-identical on every machine. Numpy for the rest: the
spec layer knows nothing of CasADi.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from emdyn.spec.schema import Body, Frame, Joint, Shape, SpringDamper

DEFAULT_ELEMENTS = 9
#: Most elements of one beam: the expansion's cost grows as n^3 and the model's states as
#: 6 n, so a count far above this would keep `emdyn check` busy for hours
#: (benchmarks/README.md, "Design measurements: Flexible beam expansion cost").
MAX_ELEMENTS = 100
DEFAULT_POISSON = 0.3
AXES = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
HINGE_NAMES = ("tx", "by", "bz")  # torsion about x, bending about y, bending about z


@dataclass(frozen=True)
class FlexibleBeam:
    """A flexible body as declared, SI.

    Attributes
    ----------
    stiffness : (EI_y, EI_z, GJ) [N m^2] or None when calibrated from ``first_frequency``.
    first_frequency : float or None
        Target first bending frequency [Hz], panel clamped at its root.
    damping_ratio : float
        Structural (stiffness-proportional) damping ratio at the first frequency.
    """

    name: str
    length: float
    width: float
    thickness: float
    mass: float
    elements: int = DEFAULT_ELEMENTS
    stiffness: tuple | None = None
    first_frequency: float | None = None
    damping_ratio: float = 0.0
    poisson: float = DEFAULT_POISSON


@dataclass(frozen=True)
class Expansion:
    """What a flexible body became: bodies, joints and springs, plus its numbers."""

    beam: FlexibleBeam
    bodies: tuple
    joints: tuple
    springs: tuple
    stiffness: tuple          # (EI_y, EI_z, GJ) used [N m^2]
    frequencies: tuple        # lowest clamped frequencies of the lumped model [Hz]
    first_bending: float      # its first bending frequency [Hz]

    @property
    def node_bodies(self) -> tuple:
        return tuple(b.name for b in self.bodies if b.mass > 0)

    def locate(self, position) -> tuple:
        """(body name, position in that body's frame) of a point given in the undeformed
        beam frame: the element whose span holds its x, root at x <= 0."""
        x = float(position[0])
        ell = self.beam.length / self.beam.elements
        k = int(np.clip(np.ceil(x / ell - 1e-12), 0, self.beam.elements))
        if k == 0:
            return self.beam.name, tuple(float(c) for c in position)
        return node_name(self.beam.name, k), (x - (k - 1) * ell, float(position[1]), float(position[2]))


def node_name(beam: str, k: int) -> str:
    return beam if k == 0 else f"{beam}_n{k}"


def torsion_constant(width: float, thickness: float) -> float:
    """Saint-Venant torsion constant J [m^4] of a solid rectangle (series approximation,
    b >= t): J = b t^3 (1/3 - 0.21 (t/b) (1 - (t/b)^4 / 12))."""
    b, t = max(width, thickness), min(width, thickness)
    r = t / b
    return b * (t * t * t) * (1.0 / 3.0 - 0.21 * r * (1.0 - (r * r) * (r * r) / 12.0))


def section_constants(beam: FlexibleBeam) -> tuple:
    """(I_y, I_z, J/(2(1+nu))): stiffness per unit Young's modulus [m^4]."""
    W, D = beam.width, beam.thickness
    return (W * (D * D * D) / 12.0, D * (W * W * W) / 12.0, torsion_constant(W, D) / (2.0 * (1.0 + beam.poisson)))


def lumped_masses(beam: FlexibleBeam) -> list:
    """(mass [kg], inertia about its centre [kg m^2], 3x3) of nodes 0..n."""
    n, L, W, D, m = beam.elements, beam.length, beam.width, beam.thickness, beam.mass
    ell = L / n
    out = []
    for k in range(n + 1):
        share = 0.5 if k in (0, n) else 1.0
        mk, lk = m * share / n, ell * share
        inertia = mk / 12.0 * np.diag([W * W + D * D, lk * lk + D * D, lk * lk + W * W])
        out.append((mk, inertia))
    return out


def clamped_matrices(beam: FlexibleBeam, stiffness) -> tuple:
    """Mass and stiffness matrices of the lumped chain, clamped at the root, about the
    straight configuration (small rotations): coordinates ordered element by element,
    (tx, by, bz) each. Independent of emdyn's multibody code on purpose.

    Every numpy product below has one nonzero term (the axes are unit vectors, the node
    offsets lie on x and the nodes' inertias are diagonal), so its value does not depend
    on the order or fusing of BLAS's sums: M is the same to the bit on every machine,
    which :func:`lowest_bending_frequency` relies on."""
    n = beam.elements
    ell = beam.length / n
    nodes = lumped_masses(beam)
    ncoord = 3 * n
    M = np.zeros((ncoord, ncoord))
    # coordinate (e, a): rotation about axis a at point ((e-1) l, 0, 0), moving nodes >= e
    for b in range(1, n + 1):
        mb, Ib = nodes[b]
        cb = np.array([b * ell, 0.0, 0.0])
        cols = []
        for e in range(1, b + 1):
            pe = np.array([(e - 1) * ell, 0.0, 0.0])
            for a in range(3):
                axis = np.array(AXES[a])
                cols.append((3 * (e - 1) + a, axis, np.cross(axis, cb - pe)))
        for i, wi, vi in cols:
            for j, wj, vj in cols:
                M[i, j] += mb * vi @ vj + wi @ Ib @ wj
    return M, spring_matrix(beam, stiffness)


def spring_matrix(beam: FlexibleBeam, stiffness) -> np.ndarray:
    """The clamped chain's diagonal stiffness matrix [N m/rad], ordered as in
    :func:`clamped_matrices`."""
    ell = beam.length / beam.elements
    return np.diag([hinge_stiffness(stiffness, ell, e)[a] for e in range(1, beam.elements + 1) for a in range(3)])


#: Bending springs of the clamped root hinge are this many times EI/l (see above).
ROOT_BENDING_FACTOR = 2.0


def hinge_stiffness(stiffness, ell: float, element: int) -> tuple:
    """(torsion, bending y, bending z) spring constants [N m/rad] of element ``element``'s
    hinge (1-based; 1 is at the root)."""
    EI_y, EI_z, GJ = stiffness
    f = ROOT_BENDING_FACTOR if element == 1 else 1.0
    return (GJ / ell, f * EI_y / ell, f * EI_z / ell)


def modal_frequencies(M, K) -> tuple:
    """Natural frequencies [Hz] (ascending) and mode shapes of K x = w^2 M x."""
    L = np.linalg.cholesky(M)
    Li = np.linalg.inv(L)
    w2, V = np.linalg.eigh(Li @ K @ Li.T)
    return np.sqrt(np.maximum(w2, 0.0)) / (2 * np.pi), Li.T @ V


#: Power iterations allowed for the lowest bending eigenvalue. Each one gains the factor
#: (f1/f2)^2 of the block's two lowest modes (1/39 for a uniform cantilever), so ~12 reach
#: rounding; the cap is there for a pathological mass distribution.
POWER_MAX_ITERS = 2000
#: The Rayleigh quotient has converged when two iterates differ by this, relative.
POWER_RTOL = 1e-14


def lowest_bending_frequency(M: np.ndarray, K: np.ndarray) -> float:
    """First bending frequency [Hz] of the lumped model clamped at its root, reproducible
    to the bit.

    It calibrates E and sets the damping, and both are written into the generated C, so it
    is computed from IEEE operations alone (``+ * /``, ``sqrt`` and exactly rounded sums by
    ``math.fsum``; the section constants and masses multiply out their powers, as libm's
    ``pow`` is not correctly rounded everywhere) instead of LAPACK, whose ``eigh`` differs
    between numpy builds in the last digits, enough to change the generated C from one
    machine to another
    (benchmarks/README.md, "Design measurements: Reproducible generated C").

    The straight beam's bending about y, bending about z and torsion decouple exactly (a
    rotation about y moves the nodes along z, one about z along y, and the nodes' inertias
    are diagonal, so the mass matrix's cross blocks are exact zeros), and the springs are
    diagonal: the lowest eigenvalue of each bending block ``K_a x = w^2 M_a x`` is the
    dominant one of ``K_a^-1 M_a``, found by power iteration with Rayleigh quotients.

    Parameters
    ----------
    M, K : ndarray
        :func:`clamped_matrices` of the beam [kg m^2], [N m/rad].
    """
    lowest = math.inf
    for axis in (1, 2):
        rows = range(axis, M.shape[0], 3)
        block = [[float(M[i, j]) for j in rows] for i in rows]
        lowest = min(lowest, _lowest_eigenvalue(block, [float(K[i, i]) for i in rows]))
    return math.sqrt(lowest) / (2.0 * math.pi)


def _lowest_eigenvalue(mass: list, springs: list) -> float:
    """Lowest w^2 of ``diag(springs) x = w^2 mass x`` (mass symmetric positive definite)."""
    n = len(springs)
    x = [1.0] * n  # a uniform bend: every first-mode rotation has the same sign
    previous = None
    for _ in range(POWER_MAX_ITERS):
        y = [math.fsum(mass[i][j] * x[j] for j in range(n)) / springs[i] for i in range(n)]
        norm = math.sqrt(math.fsum(v * v for v in y))
        x = [v / norm for v in y]
        mx = [math.fsum(mass[i][j] * x[j] for j in range(n)) for i in range(n)]
        w2 = math.fsum(springs[i] * x[i] * x[i] for i in range(n)) / math.fsum(x[i] * mx[i] for i in range(n))
        if previous is not None and abs(w2 - previous) <= POWER_RTOL * w2:
            return w2
        previous = w2
    raise ValueError(f"flexible body: the lowest bending frequency did not converge in {POWER_MAX_ITERS} "
                     "power iterations (its two lowest bending modes are too close in frequency)")


def expand(beam: FlexibleBeam) -> Expansion:
    """Bodies, joints and spring-dampers of a flexible beam (see the module docstring)."""
    per_E = section_constants(beam)
    M, K = clamped_matrices(beam, per_E)  # M is the expansion's cost (n^3); K is cheap
    if beam.stiffness is not None:
        stiffness = tuple(beam.stiffness)
    else:
        ratio = beam.first_frequency / lowest_bending_frequency(M, K)
        E = ratio * ratio  # f scales with sqrt(E)
        stiffness = tuple(E * c for c in per_E)
    K = spring_matrix(beam, stiffness)
    freqs, _ = modal_frequencies(M, K)  # reported only
    f_bend = lowest_bending_frequency(M, K)
    n, ell = beam.elements, beam.length / beam.elements
    W, D = beam.width, beam.thickness
    nodes = lumped_masses(beam)
    bodies = [Body(beam.name, nodes[0][0], (0.0, 0.0, 0.0), _mat(nodes[0][1]),
                   Shape("box", (ell / 2, W, D), 0, (ell / 4, 0.0, 0.0)))]
    joints, springs = [], []
    # stiffness-proportional damping c = beta k with beta = 2 zeta / w1 (ratio zeta at w1)
    beta = 2.0 * beam.damping_ratio / (2 * np.pi * f_bend) if beam.damping_ratio else 0.0
    for k in range(1, n + 1):
        k_axes = hinge_stiffness(stiffness, ell, k)
        parent = node_name(beam.name, k - 1)
        at = (0.0, 0.0, 0.0) if k == 1 else (ell, 0.0, 0.0)
        chain = [f"{beam.name}_e{k}_a", f"{beam.name}_e{k}_b", node_name(beam.name, k)]
        mk, Ik = nodes[k]
        bodies += [Body(chain[0], 0.0, (0.0, 0.0, 0.0), ((0.0,) * 3,) * 3),
                   Body(chain[1], 0.0, (0.0, 0.0, 0.0), ((0.0,) * 3,) * 3),
                   Body(chain[2], mk, (ell, 0.0, 0.0), _mat(Ik),
                        Shape("box", (ell, W, D), 0, (ell / 2, 0.0, 0.0)))]
        for a, hinge in enumerate(HINGE_NAMES):
            jname = f"{beam.name}_e{k}_{hinge}"
            joints.append(Joint(jname, "revolute", parent if a == 0 else chain[a - 1], chain[a], AXES[a],
                                Frame(at if a == 0 else (0.0, 0.0, 0.0)), Frame(), (0.0,), (0.0,)))
            springs.append(SpringDamper(f"{jname}_k", jname, k_axes[a], beta * k_axes[a], 0.0))
    return Expansion(beam, tuple(bodies), tuple(joints), tuple(springs), stiffness,
                     tuple(float(v) for v in freqs[:6]), f_bend)


def _mat(a) -> tuple:
    return tuple(tuple(float(v) for v in row) for row in np.asarray(a))
