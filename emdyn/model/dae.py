"""The frozen description of one model's DAE: what code generation consumes.

``F(t, x, x', p, u) = 0`` (seed Eq. 20) with its named outputs ``y(t, x, x', p, u)``, as
CasADi SX expressions over the symbols ``t, x, xd, p, u`` (and ``cj`` of the Newton
matrix ``dF/dx + cj dF/dx'``, IDA's convention), with everything the runtime needs to
know about the states, inputs, parameters and closed loops. Built by
:func:`emdyn.model.passes.build` and read-only after: nothing downstream reaches back
into the spec or the builder.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from emdyn.model.parameters import ParameterTable

#: The functions of a DAE that code generation can emit, by name (see :meth:`SymbolicDAE.functions`).
FUNCTION_NAMES = ("residual", "newton", "outputs", "init_residual", "init_newton", "monitor", "project",
                  "residual_rest", "newton_rest")
#: Their inputs: the generated C's signature (Newton matrices add ``cj``).
ARGUMENTS = ("t", "x", "xd", "p", "u")


@dataclass(frozen=True)
class LoopStructure:
    """What the runtime needs of a model's closed loops (all empty without loops).

    Attributes
    ----------
    cut_names : tuple of str
        The cut joints, one singularity monitor each.
    dependent_q, dependent_v : tuple of int
        Indices into q and v of the coordinates the loops determine (solved from the
        constraints when outputs are projected back onto them).
    """

    cut_names: tuple = ()
    dependent_q: tuple = ()
    dependent_v: tuple = ()


@dataclass(frozen=True)
class Expressions:
    """The SX expressions of a DAE over its symbols.

    Attributes
    ----------
    F, F_init : SX
        Residual, and the residual of the consistent initialisation (a loop's constraint
        rows differentiated once more; ``F`` itself without loops).
    F_rest : SX
        ``F`` without the mechanism's ``ID(q, v, a)`` (the kernel backend adds it in C).
    y : SX
        The named outputs.
    monitor : SX
        One loop-singularity ratio per cut joint (empty without loops).
    project : tuple of SX
        ``Phi``, ``dPhi/dq_dep``, ``J_c v``, ``J_c[:, dep_v]``: the output projection.
    """

    F: object
    F_init: object
    F_rest: object
    y: object
    monitor: object
    project: tuple


@dataclass(frozen=True)
class SymbolicDAE:
    """One model's DAE and outputs, with their names, units and structure.

    Attributes
    ----------
    name : str
        The spec's name.
    mode : {"motor", "ideal"}
    backend : {"symbolic", "kernel"}
        Whether the mechanism's ``ID(q, v, a)`` is CasADi C or the C kernel runtime/rbd.c.
    states : tuple of emdyn.model.states.StateInfo
    inputs : tuple of emdyn.model.states.InputInfo
    parameters : ParameterTable
    output_names, output_units : tuple of str
    x0 : tuple of float
        The start: the spec's q0, qd0 (assembled onto the loops at the nominal
        parameters), currents and multipliers zero.
    constraint_rows : tuple of int
        Per residual row, 1 for a hard constraint (``Phi = 0``, ``J_c v = 0``).
    loops : LoopStructure
    nq : int
        Joint coordinates: rows ``0..nq-1`` of F are the kinematic rows ``q' - G(q) v``.
    joint_blocks : tuple of (int, int, int, int)
        Per moving joint, its q start, q size, v start, v size (indices into x), for the
        runtime's block elimination of the kinematic rows; empty with loops (``Phi_q^T mu``
        couples them).
    tree : emdyn.mechanics.tree.KinematicTree
        The mechanism, for the kernel backend's tables.
    output_groups : tuple of (int, int)
        Consecutive ranges of the outputs, each emitted as a C function of its own so that
        reading one signal evaluates its group only (joints; motors and force elements;
        markers and energies); empty: one function for all (closed loops, whose outputs the
        runtime evaluates at re-solved multipliers).
    symbols : dict of str -> SX
        ``t, x, xd, p, u, cj``.
    expressions : Expressions
    """

    name: str
    mode: str
    backend: str
    states: tuple
    inputs: tuple
    parameters: ParameterTable
    output_names: tuple
    output_units: tuple
    x0: tuple
    constraint_rows: tuple
    loops: LoopStructure
    nq: int
    joint_blocks: tuple
    tree: object
    symbols: dict
    expressions: Expressions
    output_groups: tuple = ()

    @property
    def has_loops(self) -> bool:
        return bool(self.loops.cut_names)

    @property
    def state_names(self) -> tuple:
        return tuple(s.name for s in self.states)

    def breakpoints(self, t_end: float) -> tuple:
        """Sorted input jump times in (0, t_end) [s] the integrator restarts at."""
        times = {float(b) for i in self.inputs for b in i.signal.jumps(window=(0.0, t_end))}
        return tuple(sorted(b for b in times if 0 < b < t_end))

    def functions(self, prefix: str, which) -> dict:
        """CasADi Functions named ``<prefix><function>`` for each name in ``which`` (of
        :data:`FUNCTION_NAMES`).

        Inputs ``(t, x, xd, p, u)`` (+ ``cj`` for the Newton matrices), except ``project``:
        ``(x, p)``. ``*_rest`` leave out the mechanism's ID(q, v, a), which the kernel
        backend adds in C.
        """
        s, e = self.symbols, self.expressions
        args, names = [s[a] for a in ARGUMENTS], list(ARGUMENTS)

        def newton(expr):
            return ca.jacobian(expr, s["x"]) + s["cj"] * ca.jacobian(expr, s["xd"])

        build = {
            "residual": lambda n: ca.Function(n, args, [e.F], names, ["F"]),
            "newton": lambda n: ca.Function(n, args + [s["cj"]], [newton(e.F)], names + ["cj"], ["J"]),
            "outputs": lambda n: ca.Function(n, args, [e.y], names, ["y"]),
            "init_residual": lambda n: ca.Function(n, args, [e.F_init], names, ["F"]),
            "init_newton": lambda n: ca.Function(n, args + [s["cj"]], [newton(e.F_init)], names + ["cj"], ["J"]),
            "monitor": lambda n: ca.Function(n, args, [e.monitor], names, ["gram"]),
            "project": lambda n: ca.Function(n, [s["x"], s["p"]], list(e.project), ["x", "p"],
                                             ["phi", "phi_dep", "jcv", "jc_dep"]),
            "residual_rest": lambda n: ca.Function(n, args, [e.F_rest], names, ["F"]),
            "newton_rest": lambda n: ca.Function(n, args + [s["cj"]], [newton(e.F_rest)], names + ["cj"], ["J"]),
        }
        groups = {f"outputs_{k}": (lambda n, a=a, b=b: ca.Function(n, args, [e.y[a:b]], names, ["y"]))
                  for k, (a, b) in enumerate(self.output_groups)}
        build.update(groups)
        unknown = [w for w in which if w not in build]
        if unknown:
            raise ValueError(f"unknown DAE functions {unknown}; valid: {list(FUNCTION_NAMES)}")
        return {k: build[k](f"{prefix}{k}") for k in which}
