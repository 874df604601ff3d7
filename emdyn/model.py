"""Assemble one system's DAE ``F(t, x, x', p, u) = 0`` and its named outputs.

The seed's total system (Eq. 20) in residual form, with ``x = [q, v, I]``::

    q' - G(q) v                                   = 0   (kinematic rows; G = I but quaternions)
    ID(q, v, v') - sum of applied joint forces    = 0   (Eq. 9/16 via recursive Newton-Euler)
    La I' + Ra I + Ka N q'_k - V_t(V_in, I)       = 0   (Eq. 18, one row per motor)

``p`` is the vector of named physical parameters and ``u`` the motors' driver inputs
``V_in`` [V]. Everything is CasADi SX, so the Newton matrix ``dF/dx + cj dF/dx'`` is
exact by automatic differentiation.

Decisions where the seed is silent:

- The motor current, not the charge, is the electrical state (no charge coordinate
  can then reach the integrator's error test).
- :meth:`Model.mass_matrix` and :meth:`Model.inverse_dynamics` are the mechanism's alone;
  reflected rotor inertia ``N^2 J`` and motor friction are motor terms of the residual.
- A motor on a locked joint keeps its circuit (at zero speed); its torque is reacted by
  the lock and reported.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from emdyn.electrical.inputs import input_signal
from emdyn.electrical.motor import declare_motor_parameters, motor_terms
from emdyn.mechanics import dynamics as dyn
from emdyn.mechanics.assembly import AssemblyError
from emdyn.mechanics.closure import build_formulation, close_loops
from emdyn.mechanics.loops import cut_rows
from emdyn.mechanics.tree import build_tree
from emdyn.errors import EmdynError
from emdyn.parameters import ParameterBuilder
from emdyn.spec.schema import Spec
from emdyn.spec.units import joint_position_text

FREE_Q_NAMES = ("px", "py", "pz", "qw", "qx", "qy", "qz")
FREE_V_NAMES = ("wx", "wy", "wz", "vx", "vy", "vz")
#: Code-generation backends: CasADi C for everything (``symbolic``), or the C kernel
#: runtime/rbd.c for the mechanism plus CasADi C for the rest (``kernel``). ``auto``
#: picks the kernel for loop-free trees of at least KERNEL_MIN_DOF joint velocities, where
#: the expanded symbolic Newton matrix grows too large to compile (the 61-DOF antenna:
#: 28 MB of C that gcc did not finish in 10 minutes).
BACKENDS = ("auto", "symbolic", "kernel")
KERNEL_MIN_DOF = 12
#: Newton iterations for the consistent initial x' and algebraic x, and the residual they
#: stop at (relative to 1 + the residual's size at x' = 0). The residual is affine in x', so
#: one step suffices, but not in an algebraic current (La = 0) behind a driver's smooth
#: saturation: two steps left 0.0755 V on such a circuit row, 11 mA off its root.
INIT_MAX_ITERS = 20
INIT_TOL = 1e-12


#: A start the loop closure changed by more than this (relative, at least absolute) is
#: warned about: well above the assembly's Newton tolerance, far below any intent.
MOVED_START_TOL = 1e-9


def _warn_moved_start(spec, q_given, v_given, loops, held_q, held_v) -> None:
    """Warn when closing the loops moved the start of a joint it should hold: the q0 of a
    motor-driven joint or of a joint given a velocity, or that velocity. (The q0 of the
    other joints are the assembly's guesses.)"""
    from emdyn.warn import warn

    moved = []
    for what, links, given, got, index in (("q0", held_q, q_given, loops.q0, "q_index"),
                                           ("qd0", held_v, v_given, loops.v0, "v_index")):
        for lk in links:
            k = getattr(lk, index)
            a, b = float(given[k]), float(got[k])
            if abs(b - a) > MOVED_START_TOL * max(1.0, abs(a)):
                if what == "q0":
                    show = lambda x: joint_position_text(x, lk.joint.type)  # noqa: E731
                else:  # a rate; round-off zeros shown as 0
                    show = lambda x: f"{0.0 if abs(x) < MOVED_START_TOL * 1e-3 else x:.6g}"  # noqa: E731
                moved.append(f"joint '{lk.joint.name}' {what} {show(a)} -> {show(b)}")
    if moved:
        warn(f"'{spec.name}': closing the loop(s) {list(loops.cut_names)} moved the spec's start: "
             + "; ".join(moved) + " (the loop leaves these joints no freedom here)")


def _declare_spring(f, tree, params):
    """Stiffness, damping and rest parameters of a spring-damper, in its joint's units."""
    rot = tree.link_of_joint(f.joint).joint.type == "revolute"
    pre = f"force_elements.{f.name}"
    return (params.add(f"{pre}.stiffness", f.stiffness, "N*m/rad" if rot else "N/m", "nonnegative"),
            params.add(f"{pre}.damping", f.damping, "N*m*s/rad" if rot else "N*s/m", "nonnegative"),
            params.add(f"{pre}.rest", f.rest, "rad" if rot else "m"))


@dataclass(frozen=True)
class StateInfo:
    """One entry of x.

    Attributes
    ----------
    name : str
        Signal name, e.g. ``j1.q``, ``j1.qd``, ``m1.i``.
    unit : str
    kind : {"q", "v", "i"}
    algebraic : bool
        True when x' of this entry does not appear in F.
    error_test : bool
        Whether the integrator's local error test includes it.
    """

    name: str
    unit: str
    kind: str
    algebraic: bool = False
    error_test: bool = True


@dataclass(frozen=True)
class InputInfo:
    """One driver input: name ``<motor>.vin``, unit and its signal."""

    name: str
    unit: str
    signal: object


class Model:
    """The symbolic electromechanical model of one spec.

    Build with :func:`emdyn.load` or ``Model(spec)``. Read-only after construction.

    Attributes
    ----------
    spec : Spec
    parameters : ParameterTable
    states : tuple of StateInfo
    inputs : tuple of InputInfo
    output_names, output_units : tuple of str
    residual : casadi.Function
        ``(t, x, xd, p, u) -> F``
    newton : casadi.Function
        ``(t, x, xd, p, u, cj) -> dF/dx + cj dF/dxd`` (IDA's convention).
    outputs : casadi.Function
        ``(t, x, xd, p, u) -> y``
    """

    def __init__(self, spec: Spec, backend: str = "auto"):
        self.spec = spec
        self._backend_request = backend
        self.tree = tree = build_tree(spec)
        nq, nv = tree.nq, tree.nv
        params = ParameterBuilder()
        gravity = params.vec3("gravity", spec.gravity, "m/s^2")
        links = dyn.declare_link_parameters(tree, params)
        motor_syms = [declare_motor_parameters(m, params,
                                               linear=tree.link_of_joint(m.joint).joint.type == "prismatic")
                      for m in spec.motors]
        spring_syms = [_declare_spring(f, tree, params) for f in spec.force_elements]

        # Symbols. The acceleration ``acc`` is its own symbol while the equations are
        # built; each loop formulation decides what it is (x' of v, or a state).
        t, u, cj = ca.SX.sym("t"), ca.SX.sym("u", len(spec.motors)), ca.SX.sym("cj")
        q, v, acc = ca.SX.sym("q", nq), ca.SX.sym("v", nv), ca.SX.sym("a", nv)
        qd, vd = ca.SX.sym("qd", nq), ca.SX.sym("vd", nv)
        n_i = len(spec.motors) if spec.mode == "motor" else 0
        cur, curd = ca.SX.sym("i", n_i), ca.SX.sym("id", n_i)
        self.inputs = tuple(InputInfo(f"{m.name}.vin", "V", input_signal(m)) for m in spec.motors)

        states_k = dyn.forward_sweep(tree, links, q, v, acc, gravity)
        cuts = cut_rows(spec, tree, states_k, params)
        applied = [ca.SX(0)] * nv
        outputs: dict = {}
        circuit_rows = []
        kinetic_extra = magnetic = spring_pe = 0
        for k, (m, s) in enumerate(zip(spec.motors, motor_syms)):
            lk = tree.link_of_joint(m.joint)
            locked = lk.nv == 0
            qd_j = 0 if locked else v[lk.v_index]
            qdd_j = 0 if locked else acc[lk.v_index]
            c, cd = (cur[k], curd[k]) if n_i else (0, 0)
            force_unit = "N" if lk.joint.type == "prismatic" else "N*m"
            terms = motor_terms(m, s, spec.mode, qd_j, qdd_j, c, cd, u[k], locked, force_unit=force_unit)
            if not locked:
                applied[lk.v_index] = applied[lk.v_index] + terms.joint_force
            circuit_rows += terms.rows
            outputs.update(terms.outputs)
            kinetic_extra += terms.kinetic
            magnetic += terms.magnetic
        for f, (k, c, rest) in zip(spec.force_elements, spring_syms):
            lk = tree.link_of_joint(f.joint)
            if lk.nv == 0:
                continue
            qj, vj = q[lk.q_index], v[lk.v_index]
            force = -k * (qj - rest) - c * vj
            applied[lk.v_index] = applied[lk.v_index] + force
            spring_pe += 0.5 * k * (qj - rest) ** 2
            outputs[f"{f.name}.force"] = (force, "N*m" if lk.joint.type == "revolute" else "N")
            outputs[f"{f.name}.loss"] = (c * vj**2, "W")
        self.parameters, p = params.freeze()

        tau_id = dyn.inverse_dynamics(tree, links, q, v, acc, gravity)
        dyn_rows = tau_id - ca.vertcat(*applied) if nv else ca.SX(0, 1)
        kin = dyn.kinematic_rows(tree, links, q, v, qd)          # qd - G(q) v
        G = -ca.jacobian(kin, v)                                  # q' = G v
        prefer_q = tuple(tree.link_of_joint(m.joint).q_index for m in spec.motors
                         if tree.link_of_joint(m.joint).nq)
        prefer_v = tuple(tree.link_of_joint(m.joint).v_index for m in spec.motors
                         if tree.link_of_joint(m.joint).nv)
        x_guess = self._spec_x0(tree)
        # a joint given a start velocity is one the user drives: after the motor joints, the
        # loop keeps it independent (its q0 and qd0 held) where it can; the q0 of the other
        # joints are guesses of the assembly
        driven = [lk for lk in tree.links if lk.nv == 1 and any(lk.joint.qd0)]
        given_q = tuple(lk.q_index for lk in driven if lk.nq == 1)
        given_v = tuple(lk.v_index for lk in driven)
        try:
            self.loops = loops = close_loops(cuts, q, v, G, p, q_guess=x_guess[:nq], v_guess=x_guess[nq:nq + nv],
                                             p_nominal=self.parameters.values, prefer_q=prefer_q,
                                             prefer_v=prefer_v, given_q=given_q, given_v=given_v)
        except AssemblyError as exc:  # say which spec: the loop names alone do not
            raise AssemblyError(f"{spec.file}: {exc}", exc.loops, exc.residual) from None
        if loops.rows:
            _warn_moved_start(spec, x_guess[:nq], x_guess[nq:nq + nv], loops,
                              [lk for lk in tree.links if lk.nq == 1 and lk.q_index in prefer_q + given_q],
                              [lk for lk in tree.links if lk.nv == 1 and lk.v_index in given_v])

        form = build_formulation(spec.index_reduction if loops.rows else "none", tree, loops, q, v, acc, qd,
                                 vd, kin, dyn_rows, cur, curd, circuit_rows)
        self.states = tuple(self._state_layout(tree, spec) + list(form.extra_states))
        self.constraint_rows = form.constraint_rows
        x, xd = form.x, form.xd
        assert form.F.shape[0] == x.shape[0] == len(self.states), (form.F.shape, x.shape, len(self.states))
        sub = lambda e: ca.substitute(e, acc, form.acc) if nv else e  # noqa: E731

        joint_out = self._joint_outputs(tree, q, v, applied)
        marker_out = self._marker_outputs(tree, links, states_k)
        ke, pe = dyn.energies(tree, links, states_k, gravity)
        energy = {"energy.kinetic": (ke + kinetic_extra, "J"), "energy.potential": (pe + spring_pe, "J"),
                  "energy.magnetic": (magnetic, "J")}
        if any(lk.joint.type == "free" and lk.nq for lk in tree.links):  # a floating base: momenta
            lin, ang = dyn.momentum(tree, links, states_k)
            for k, c in enumerate("xyz"):
                energy[f"momentum.linear.{c}"] = (lin[k], "kg*m/s")
            for k, c in enumerate("xyz"):
                energy[f"momentum.angular.{c}"] = (ang[k], "kg*m^2/s")
        all_out = {**joint_out, **outputs, **marker_out, **form.outputs, **energy}
        self.output_names = tuple(all_out)
        self.output_units = tuple(unit for _, unit in all_out.values())
        y = sub(ca.vertcat(*[expr for expr, _ in all_out.values()]))
        F, F_init = sub(form.F), sub(form.F_init)
        self.backend = self._choose_backend(backend, tree, loops)
        # the kernel backend (runtime/rbd.c) evaluates ID(q, v, a) and its exact derivatives
        # from tables; CasADi then emits only the rest of F, small and sparse
        # (built from the parts: SX does not simplify (ID - Q) - ID back to -Q, and the
        # jacobian of the unsimplified form is the very expression the kernel avoids)
        F_rest = F
        if self.backend == "kernel":
            F_rest = sub(ca.vertcat(kin, -ca.vertcat(*applied) if nv else ca.SX(0, 1), *circuit_rows))
            assert F_rest.shape == F.shape
        self._symbolic = {"t": t, "x": x, "xd": xd, "p": p, "u": u, "cj": cj, "F": F, "y": y,
                          "F_init": F_init, "monitor": form.monitor, "F_rest": F_rest,
                          "project": self._projection(x, q, v, p)}
        self._functions: dict = {}  # memo of built CasADi Functions (jacobians are costly)
        # mechanics-only helpers (no motors): ID(q, v, a) and its Jacobian in a
        self._id_fn = ca.Function("inverse_dynamics", [q, v, acc, p], [tau_id])
        self._mass_fn = ca.Function("mass_matrix", [q, p], [ca.jacobian(tau_id, acc)])
        fk = [st.p + st.R @ mk for lk, st in zip(tree.links, states_k)
              for mk in (ca.DM(list(m.position)) for m in lk.body.markers)]
        self._fk_fn = ca.Function("forward_kinematics", [q, p], fk if fk else [ca.SX(0, 1)])

    @staticmethod
    def _choose_backend(requested, tree, loops) -> str:
        if requested not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {requested!r}")
        if requested == "kernel" and loops.rows:
            raise EmdynError("backend='kernel' does not handle closed loops yet; use backend='symbolic'")
        if requested == "auto":
            return "kernel" if not loops.rows and tree.nv >= KERNEL_MIN_DOF else "symbolic"
        return requested

    def _newton_expr(self, key: str):
        s = self._symbolic
        return ca.jacobian(s[key], s["x"]) + s["cj"] * ca.jacobian(s[key], s["xd"])

    def functions_named(self, prefix: str, which=None) -> dict:
        """CasADi Functions named ``<prefix><function>``, for ``which`` of: residual,
        newton, outputs, init_residual, init_newton, monitor, project, residual_rest,
        newton_rest (default: the first five).

        Inputs ``(t, x, xd, p, u)`` (+ ``cj`` for the Newton matrices): the generated C's
        signature. ``*_rest`` leave out the mechanism's ID(q, v, a), which the kernel
        backend adds in C.
        """
        s = self._symbolic
        args, names = [s["t"], s["x"], s["xd"], s["p"], s["u"]], ["t", "x", "xd", "p", "u"]
        build = {
            "residual": lambda n: ca.Function(n, args, [s["F"]], names, ["F"]),
            "newton": lambda n: ca.Function(n, args + [s["cj"]], [self._newton_expr("F")], names + ["cj"], ["J"]),
            "outputs": lambda n: ca.Function(n, args, [s["y"]], names, ["y"]),
            "init_residual": lambda n: ca.Function(n, args, [s["F_init"]], names, ["F"]),
            "init_newton": lambda n: ca.Function(n, args + [s["cj"]], [self._newton_expr("F_init")], names + ["cj"],
                                                 ["J"]),
            "monitor": lambda n: ca.Function(n, args, [s["monitor"]], names, ["gram"]),
            "project": lambda n: ca.Function(n, [s["x"], s["p"]], list(s["project"]), ["x", "p"],
                                             ["phi", "phi_dep", "jcv", "jc_dep"]),
            "residual_rest": lambda n: ca.Function(n, args, [s["F_rest"]], names, ["F"]),
            "newton_rest": lambda n: ca.Function(n, args + [s["cj"]], [self._newton_expr("F_rest")],
                                                 names + ["cj"], ["J"]),
        }
        which = which or ("residual", "newton", "outputs", "init_residual", "init_newton")
        return {k: build[k](f"{prefix}{k}") for k in which}

    def _function(self, name: str):
        if name not in self._functions:
            self._functions[name] = self.functions_named("", (name,))[name]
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
        return self._function("init_residual")

    @property
    def init_newton(self):
        return self._function("init_newton")

    def _projection(self, x, q, v, p) -> tuple:
        """Closure rows and their Jacobians in the dependent coordinates (dense), for
        putting interpolated outputs back on the constraints (runtime/simulate.c)."""
        lp = self.loops
        if not self.has_loops:
            return (ca.SX(0, 1), ca.SX(0, 0), ca.SX(0, 1), ca.SX(0, 0))
        A = ca.jacobian(lp.phi, q)[:, list(lp.dependent_q)]
        B = lp.Jc[:, list(lp.dependent_v)]
        return (ca.densify(lp.phi), ca.densify(A), ca.densify(lp.Jc @ v), ca.densify(B))

    @property
    def has_loops(self) -> bool:
        return bool(self.loops.rows)

    # -- layout helpers ------------------------------------------------------
    @staticmethod
    def _state_layout(tree, spec):
        qs, vs = [], []
        for lk in tree.links:
            j = lk.joint
            if lk.nq == 0:
                continue
            if j.type == "free":
                qs += [StateInfo(f"{j.name}.{c}", "m" if c.startswith("p") else "1", "q") for c in FREE_Q_NAMES]
                vs += [StateInfo(f"{j.name}.{c}", "rad/s" if c.startswith("w") else "m/s", "v")
                       for c in FREE_V_NAMES]
            else:
                rot = j.type == "revolute"
                qs.append(StateInfo(f"{j.name}.q", "rad" if rot else "m", "q"))
                vs.append(StateInfo(f"{j.name}.qd", "rad/s" if rot else "m/s", "v"))
        currents = []
        if spec.mode == "motor":
            # With La = 0 the current is algebraic: kept out of the error test (index 1).
            currents = [StateInfo(f"{m.name}.i", "A", "i", algebraic=m.La == 0, error_test=m.La != 0)
                        for m in spec.motors]
        return qs + vs + currents

    def _joint_outputs(self, tree, q, v, applied):
        out = {}
        for lk in tree.links:
            j = lk.joint
            if j.type == "free":
                if lk.nq:
                    for k, c in enumerate(FREE_Q_NAMES):
                        out[f"{j.name}.{c}"] = (q[lk.q_index + k], "m" if c.startswith("p") else "1")
                    for k, c in enumerate(FREE_V_NAMES):
                        out[f"{j.name}.{c}"] = (v[lk.v_index + k], "rad/s" if c.startswith("w") else "m/s")
                continue
            if j.type == "fixed":
                continue
            rot = j.type == "revolute"
            if lk.nq:
                out[f"{j.name}.q"] = (q[lk.q_index], "rad" if rot else "m")
                out[f"{j.name}.qd"] = (v[lk.v_index], "rad/s" if rot else "m/s")
                out[f"{j.name}.torque"] = (applied[lk.v_index] + 0 * q[lk.q_index], "N*m" if rot else "N")
            else:  # locked: constant position, no motion
                out[f"{j.name}.q"] = (ca.SX(j.q0[0]), "rad" if rot else "m")
                out[f"{j.name}.qd"] = (ca.SX(0.0), "rad/s" if rot else "m/s")
        return out

    @staticmethod
    def _marker_outputs(tree, links, states_k):
        out = {}
        for lk, st in zip(tree.links, states_k):
            for m in lk.body.markers:
                pos = st.p + st.R @ ca.DM(list(m.position))
                for k, c in enumerate("xyz"):
                    out[f"{m.name}.{c}"] = (pos[k], "m")
        return out

    # -- user API ------------------------------------------------------------
    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def state_names(self) -> tuple:
        return tuple(s.name for s in self.states)

    def with_mode(self, mode: str) -> "Model":
        """The same spec with motors (``"motor"``) or ideal torques (``"ideal"``)."""
        return Model(self.spec.with_mode(mode), backend=self._backend_request)

    def require_states(self, task: str) -> None:
        """Raise :class:`EmdynError` when the model has no state (every joint fixed or
        locked, no motor current): there is nothing to ``task``."""
        if not self.states:
            raise EmdynError(f"model '{self.name}' has no states (every joint is fixed or locked, and no motor "
                             f"adds a current): nothing to {task}")

    def compile(self, *, rebuild: str = "auto", cache_dir=None, flags=None, compiler=None):
        """Generate C, compile it with the runtime (content-hashed cache) and load it.

        Parameters
        ----------
        rebuild : {"auto", "always", "never"}
            ``auto``: reuse a cached library with the same key; ``never``: fail with
            CompileError rather than compile.
        cache_dir : path, optional
            Default ``$EMDYN_CACHE``, else the platform's user cache folder.

        Returns
        -------
        emdyn.simulate.Simulator
        """
        self.require_states("compile and simulate")
        from emdyn.codegen.build import build_model
        from emdyn.simulate import Simulator

        generated, runtime, build = build_model(self, rebuild=rebuild, cache_dir=cache_dir, flags=flags,
                                                compiler=compiler)
        return Simulator(self, generated, build, runtime)

    def parameter_vector(self, overrides=None) -> np.ndarray:
        """Nominal ``p`` with ``overrides`` ({name: SI value}) applied."""
        return self.parameters.vector(overrides)

    def input_values(self, t: float, side: int = 1) -> np.ndarray:
        """Driver inputs ``u(t)`` [V] (right limit at jumps unless ``side=-1``)."""
        return np.array([float(np.asarray(i.signal.value(np.array([t]), side=side))[0]) for i in self.inputs])

    def breakpoints(self, t_end: float) -> tuple:
        """Sorted input discontinuity times in (0, t_end) the integrator restarts at."""
        times = {float(b) for i in self.inputs for b in i.signal.breakpoints(window=(0.0, t_end))}
        return tuple(sorted(b for b in times if 0 < b < t_end))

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
            x = np.asarray(x0, dtype=float).copy()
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
            # its terms |dF/dx| |x| + |dF/dx'| |x'|, whose rounding is the row's floor: the
            # antenna in ideal mode (M x' ~ 1e7 in its light, stiff beams) stalled at 5e-10
            # against a bound of 1e-12 (1 + |F|); row by row, so that those rows do not
            # loosen the bound of a current's or a loop's
            terms = np.abs(J0) @ np.abs(x) + np.abs(J1 - J0) @ np.abs(xd)
            if np.all(np.abs(F) <= INIT_TOL * (1.0 + np.maximum(first, terms))):
                return x, xd
            mixed = np.where(alg[None, :], J0, J1 - J0)
            step = np.linalg.solve(mixed, -F)
            xd[~alg] += step[~alg]
            x[alg] += step[alg]
        raise EmdynError(f"'{self.name}': no consistent x' at t = 0: initialisation residual "
                         f"{np.linalg.norm(F):.3g} after {INIT_MAX_ITERS} Newton iterations")

    @staticmethod
    def _spec_x0(tree) -> np.ndarray:
        """[q, v] at t = 0 as the spec writes them (not yet assembled)."""
        x = np.zeros(tree.nq + tree.nv)
        for lk in tree.links:
            if lk.nq:
                x[lk.q_index:lk.q_index + lk.nq] = lk.joint.q0
                x[tree.nq + lk.v_index:tree.nq + lk.v_index + lk.nv] = lk.joint.qd0
        return x

    def default_x0(self) -> np.ndarray:
        """x at t = 0: the spec's q0, qd0 (assembled onto the loops' constraints, at the
        nominal parameters), currents and multipliers zero."""
        x = np.zeros(len(self.states))
        nq, nv = self.tree.nq, self.tree.nv
        x[:nq], x[nq:nq + nv] = self.loops.q0, self.loops.v0
        return x

    def assemble(self, q=None, v=None, params=None):
        """Consistent loop positions and velocities near ``q``, ``v`` (default: the spec's).

        The motor-driven (independent) coordinates stay as given; the loop's dependent
        coordinates are solved by Newton on Phi(q) = 0, then the velocities projected on
        J_c v = 0. Raises AssemblyError naming the loop when impossible.
        """
        nq, nv = self.tree.nq, self.tree.nv
        guess = self._spec_x0(self.tree)
        q = guess[:nq] if q is None else np.asarray(q, dtype=float)
        v = guess[nq:] if v is None else np.asarray(v, dtype=float)
        if not self.has_loops:
            return q.copy(), v.copy()
        from emdyn.mechanics.assembly import assemble

        f, pv = self.loops.functions, self.parameter_vector(params)
        num = lambda fn: (lambda qq: np.array(fn(qq, pv)))  # noqa: E731
        asm = assemble(lambda qq: num(f["phi"])(qq).ravel(), num(f["phi_q"]), num(f["jc"]), q, v,
                       (self.loops.dependent_q, self.loops.dependent_v), self.loops.owners)
        return asm.q, asm.v

    def linearize(self, x_op=None, u_op=None, *, t=0.0, params=None):
        """Exact A, B, C, D about (x_op, u_op) in minimal coordinates: :func:`emdyn.linearize.linearize`."""
        from emdyn.linearize import linearize

        return linearize(self, x_op, u_op, t=t, params=params)

    def inverse_dynamics(self, q, v, a, params=None) -> np.ndarray:
        """Mechanism joint forces ``ID(q, v, a)`` [N m or N], gravity included, no motors."""
        return np.array(self._id_fn(q, v, a, self.parameter_vector(params))).ravel()

    def mass_matrix(self, q, params=None) -> np.ndarray:
        """Mechanism mass matrix ``M(q) = dID/da`` (seed Eq. 16's ``B^T M B``)."""
        return np.array(self._mass_fn(q, self.parameter_vector(params)))

    def forward_kinematics(self, q, params=None) -> dict:
        """World positions [m] of every marker at configuration ``q``."""
        names = [m.name for lk in self.tree.links for m in lk.body.markers]
        if not names:
            return {}
        res = self._fk_fn(q, self.parameter_vector(params))
        res = res if isinstance(res, (list, tuple)) else [res]
        return {n: np.array(r).ravel() for n, r in zip(names, res)}
