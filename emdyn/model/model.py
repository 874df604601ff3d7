"""The symbolic model of one spec, and what a user asks of it before compiling.

:func:`load` reads a spec and builds its :class:`Model`; the builder passes
(:mod:`emdyn.model.passes`) give the frozen DAE (:class:`~emdyn.model.dae.SymbolicDAE`)
that code generation consumes. The model adds numeric helpers in Python (CasADi's
virtual machine): the consistent start, loop assembly, the mechanism's inverse dynamics,
mass matrix and marker positions.
"""

from __future__ import annotations

import numpy as np

from emdyn.errors import EmdynError
from emdyn.mechanics.assembly import assemble
from emdyn.model.passes import BACKENDS, build, spec_start
from emdyn.spec.loader import load_spec
from emdyn.spec.schema import Spec

#: Newton iterations for the consistent initial x' and algebraic x, and the residual they
#: stop at (relative, row by row, to 1 + the row's static terms and the size of its terms).
#: The residual is affine in x', so one step suffices, but not in an algebraic current
#: (La = 0) behind a driver's smooth saturation.
INIT_MAX_ITERS = 20
INIT_TOL = 1e-12


def load(path, *, mode=None, backend="auto") -> Model:
    """Load a spec file and build its symbolic model.

    Parameters
    ----------
    path : str or Path
        YAML spec (``format: emdyn/1``).
    mode : {"motor", "ideal"}, optional
        Override the spec's mode: ``ideal`` replaces motors by their commanded torque.
    backend : {"auto", "symbolic", "kernel"}
        Code generation: all CasADi C (``symbolic``), or the mechanism evaluated by the C
        rigid-body kernel and the rest by CasADi (``kernel``); ``auto`` takes the kernel
        for loop-free trees of 12 or more DOF.

    Returns
    -------
    Model

    Raises
    ------
    SpecError
        Every problem of the spec, with file, line and field.
    """
    return Model(load_spec(path, mode=mode), backend=backend)


class Model:
    """The symbolic electromechanical model of one spec. Read-only after construction.

    Build with :func:`load` or ``Model(spec)``; compile with :func:`emdyn.compile`.

    Attributes
    ----------
    spec : Spec
    dae : SymbolicDAE
        The DAE, outputs and their structure: what code generation consumes.
    tree : KinematicTree
    loops : LoopClosure
        The kept closure rows, the assembled start and the loops' functions.
    mechanism : MechanismFunctions
        CasADi Functions of the mechanism alone (no motors): ``inverse_dynamics(q, v, a, p)``,
        ``mass_matrix(q, p)``, ``forward_kinematics(q, p)``.
    """

    def __init__(self, spec: Spec, backend: str = "auto"):
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
        built = build(spec, backend)
        self.spec = spec
        self.dae = built.dae
        self.tree = built.tree
        self.loops = built.loops
        self._backend_request = backend
        self.mechanism = built.mechanism
        self._functions: dict = {}  # memo of CasADi Functions (jacobians are costly)

    # -- the DAE's description ------------------------------------------------
    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def states(self) -> tuple:
        """:class:`~emdyn.model.states.StateInfo` of each entry of x."""
        return self.dae.states

    @property
    def state_names(self) -> tuple:
        return self.dae.state_names

    @property
    def inputs(self) -> tuple:
        """:class:`~emdyn.model.states.InputInfo` of each driver input."""
        return self.dae.inputs

    @property
    def parameters(self):
        """The :class:`~emdyn.model.parameters.ParameterTable` of ``p``."""
        return self.dae.parameters

    @property
    def output_names(self) -> tuple:
        return self.dae.output_names

    @property
    def output_units(self) -> tuple:
        return self.dae.output_units

    @property
    def backend(self) -> str:
        return self.dae.backend

    @property
    def constraint_rows(self) -> tuple:
        return self.dae.constraint_rows

    @property
    def has_loops(self) -> bool:
        return self.dae.has_loops

    def _function(self, name: str):
        if name not in self._functions:
            self._functions[name] = self.dae.functions("", (name,))[name]
        return self._functions[name]

    @property
    def residual(self):
        """CasADi Function ``(t, x, xd, p, u) -> F``: the DAE residual."""
        return self._function("residual")

    @property
    def newton(self):
        """CasADi Function ``(t, x, xd, p, u, cj) -> dF/dx + cj dF/dxd`` (built on first use)."""
        return self._function("newton")

    @property
    def outputs(self):
        """CasADi Function ``(t, x, xd, p, u) -> y``: the named outputs."""
        return self._function("outputs")

    @property
    def init_residual(self):
        """CasADi Function of the consistent initialisation's residual (a loop's
        constraint rows differentiated once more; the residual without loops)."""
        return self._function("init_residual")

    @property
    def init_newton(self):
        return self._function("init_newton")

    # -- user API ------------------------------------------------------------
    def with_mode(self, mode: str) -> Model:
        """The same spec with motors (``"motor"``) or ideal torques (``"ideal"``)."""
        return Model(self.spec.with_mode(mode), backend=self._backend_request)

    def require_states(self, task: str) -> None:
        """Raise :class:`EmdynError` when the model has no state (every joint fixed or
        locked, no motor current): there is nothing to ``task``."""
        if not self.states:
            raise EmdynError(f"model '{self.name}' has no states (every joint is fixed or locked, and no motor "
                             f"adds a current): nothing to {task}")

    def parameter_vector(self, overrides=None) -> np.ndarray:
        """Nominal ``p`` with ``overrides`` ({name: SI value}) applied."""
        return self.parameters.vector(overrides)

    def input_values(self, t: float, side: int = 1) -> np.ndarray:
        """Driver inputs ``u(t)`` [V] (right limit at jumps unless ``side=-1``)."""
        return np.array([float(np.asarray(i.signal.value(np.array([t]), side=side))[0]) for i in self.inputs])

    def breakpoints(self, t_end: float) -> tuple:
        """Sorted input discontinuity times in (0, t_end) the integrator restarts at."""
        return self.dae.breakpoints(t_end)

    def initial_state(self, params=None, x0=None) -> tuple[np.ndarray, np.ndarray]:
        """Consistent ``(x0, xd0)`` at t = 0 from the spec's q0, qd0 and zero currents.

        ``x0`` may override the start (its positions and velocities must satisfy the loop
        constraints: see :meth:`assemble`); ``xd0`` and the algebraic entries of ``x0``
        (multipliers) then solve the initialisation residual (IDA's YA_YDP form).
        """
        self.require_states("initialise")
        p = self.parameter_vector(params)
        if x0 is None:
            x = self.default_x0()
            if params:
                nq, nv = self.tree.nq, self.tree.nv
                x[:nq], x[nq:nq + nv] = self.assemble(params=params)
        else:
            x = self.vector_of("x0", x0, "states").copy()
        u = self.input_values(0.0)
        xd = np.zeros_like(x)
        alg = np.array([s.algebraic for s in self.states])
        first = None
        for _ in range(INIT_MAX_ITERS):
            F = np.array(self.init_residual(0.0, x, xd, p, u)).ravel()
            J0 = np.array(self.init_newton(0.0, x, xd, p, u, 0.0))
            J1 = np.array(self.init_newton(0.0, x, xd, p, u, 1.0))
            first = np.abs(F) if first is None else first
            # each row relative to its net static terms (F at x' = 0) and to the size of
            # its terms |dF/dx| |x| + |dF/dx'| |x'|, whose rounding is the row's floor: in
            # light, stiff bodies M x' is large, and a bound relative to 1 + |F| alone is
            # below that rounding, so Newton stalls short of it (benchmarks/README.md,
            # "Design measurements: Consistent start tolerance"); row by row, so that those
            # rows do not loosen the bound of a current's or a loop's
            terms = np.abs(J0) @ np.abs(x) + np.abs(J1 - J0) @ np.abs(xd)
            if np.all(np.abs(F) <= INIT_TOL * (1.0 + np.maximum(first, terms))):
                return x, xd
            mixed = np.where(alg[None, :], J0, J1 - J0)
            try:
                step = np.linalg.solve(mixed, -F)
            except np.linalg.LinAlgError:
                raise EmdynError(self._singular_start(mixed)) from None
            xd[~alg] += step[~alg]
            x[alg] += step[alg]
        raise EmdynError(f"'{self.name}': no consistent x' at t = 0: initialisation residual "
                         f"{np.linalg.norm(F):.3g} after {INIT_MAX_ITERS} Newton iterations")

    def _singular_start(self, mixed) -> str:
        """Why the initialisation matrix is singular: the states of its null space."""
        _, sv, vt = np.linalg.svd(mixed)
        null = vt[-1]
        names = [self.state_names[k] for k in np.flatnonzero(np.abs(null) > 1e-3 * np.abs(null).max())]
        return (f"'{self.name}': no consistent x' at t = 0: the equations do not determine the rates of "
                f"{', '.join(names)} (smallest singular value {sv[-1]:.3g} of {sv[0]:.3g}); a joint that moves no "
                "mass or inertia has an undetermined acceleration: give the bodies beyond it mass, drive it by a "
                "motor with rotor inertia, or lock it")

    def default_x0(self) -> np.ndarray:
        """x at t = 0: the spec's q0, qd0 (assembled onto the loops' constraints, at the
        nominal parameters), currents and multipliers zero."""
        return np.array(self.dae.x0)

    def assemble(self, q=None, v=None, params=None):
        """Consistent loop positions and velocities near ``q``, ``v`` (default: the spec's).

        The motor-driven (independent) coordinates stay as given; the loop's dependent
        coordinates are solved by Newton on Phi(q) = 0, then the velocities projected on
        J_c v = 0. Raises AssemblyError naming the loop when impossible.
        """
        nq = self.tree.nq
        guess = spec_start(self.tree)
        q = guess[:nq] if q is None else self.vector_of("q", q, "joint coordinates")
        v = guess[nq:] if v is None else self.vector_of("v", v, "joint velocities")
        if not self.has_loops:
            return q.copy(), v.copy()
        f, pv = self.loops.functions, self.parameter_vector(params)
        num = lambda fn: (lambda qq: np.array(fn(qq, pv)))
        asm = assemble(lambda qq: num(f["phi"])(qq).ravel(), num(f["phi_q"]), num(f["jc"]), q, v,
                       (self.loops.dependent_q, self.loops.dependent_v), self.loops.owners)
        return asm.q, asm.v

    def inverse_dynamics(self, q, v, a, params=None) -> np.ndarray:
        """Mechanism joint forces ``ID(q, v, a)`` [N m or N], gravity included, no motors."""
        q, v = self.vector_of("q", q, "joint coordinates"), self.vector_of("v", v, "joint velocities")
        a = self.vector_of("a", a, "joint velocities")
        return np.array(self.mechanism.inverse_dynamics(q, v, a, self.parameter_vector(params))).ravel()

    def mass_matrix(self, q, params=None) -> np.ndarray:
        """Mechanism mass matrix ``M(q) = dID/da`` (seed Eq. 16's ``B^T M B``)."""
        q = self.vector_of("q", q, "joint coordinates")
        return np.array(self.mechanism.mass_matrix(q, self.parameter_vector(params)))

    def forward_kinematics(self, q, params=None) -> dict:
        """World positions [m] of every marker at configuration ``q``."""
        names = self.mechanism.marker_names
        q = self.vector_of("q", q, "joint coordinates")
        if not names:
            return {}
        res = self.mechanism.forward_kinematics(q, self.parameter_vector(params))
        res = res if isinstance(res, (list, tuple)) else [res]
        return {n: np.array(r).ravel() for n, r in zip(names, res)}

    def vector_of(self, name: str, value, what: str) -> np.ndarray:
        """``value`` as a float vector of the model's ``what`` ("states", "joint
        coordinates", "joint velocities"), or the ValueError naming the argument, the size
        and the first names (a wrong length reached CasADi as a shape error, an empty one
        was taken for zeros)."""
        names = {"states": self.state_names,
                 "joint coordinates": tuple(s.name for s in self.states if s.kind == "q"),
                 "joint velocities": tuple(s.name for s in self.states if s.kind == "v")}[what]
        try:
            v = np.array(value, dtype=float).ravel()
        except (TypeError, ValueError):
            raise TypeError(f"`{name}` must be a vector of {len(names)} numbers ({what} of '{self.name}'), got "
                            f"{type(value).__name__}") from None
        if v.size != len(names):
            listed = ", ".join(names[:6]) + (", ..." if len(names) > 6 else "")
            raise ValueError(f"`{name}` has {v.size} entries; '{self.name}' has {len(names)} {what} ({listed})")
        bad = np.flatnonzero(~np.isfinite(v))
        if bad.size:
            raise ValueError(f"`{name}` is not finite at {names[bad[0]]} ({v[bad[0]]})")
        return v
