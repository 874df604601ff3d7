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
from emdyn.mechanics.tree import build_tree
from emdyn.parameters import ParameterBuilder
from emdyn.spec.schema import Spec

FREE_Q_NAMES = ("px", "py", "pz", "qw", "qx", "qy", "qz")
FREE_V_NAMES = ("wx", "wy", "wz", "vx", "vy", "vz")
#: Newton iterations for the consistent initial x' (the residual is affine in x', so one
#: suffices; the second confirms it).
INIT_NEWTON_ITERS = 2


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

    def __init__(self, spec: Spec):
        self.spec = spec
        self.tree = tree = build_tree(spec)
        params = ParameterBuilder()
        gravity = params.vec3("gravity", spec.gravity, "m/s^2")
        links = dyn.declare_link_parameters(tree, params)
        motor_syms = [declare_motor_parameters(m, params) for m in spec.motors]
        spring_syms = [(params.add(f"force_elements.{f.name}.stiffness", f.stiffness, "SI"),
                        params.add(f"force_elements.{f.name}.damping", f.damping, "SI"),
                        params.add(f"force_elements.{f.name}.rest", f.rest, "SI")) for f in spec.force_elements]
        self.parameters, p = params.freeze()

        states = self._state_layout(tree, spec)
        self.states = tuple(states)
        nx, nq, nv = len(states), tree.nq, tree.nv
        t = ca.SX.sym("t")
        x = ca.SX.sym("x", nx)
        xd = ca.SX.sym("xd", nx)
        u = ca.SX.sym("u", len(spec.motors))
        cj = ca.SX.sym("cj")
        q, v, a = x[0:nq], x[nq:nq + nv], xd[nq:nq + nv]
        self.inputs = tuple(InputInfo(f"{m.name}.vin", "V", input_signal(m)) for m in spec.motors)

        states_k = dyn.forward_sweep(tree, links, q, v, a, gravity)
        applied = [0] * nv
        outputs: dict = {}
        circuit_rows = []
        kinetic_extra = magnetic = spring_pe = 0
        i_index = nq + nv
        for m, s in zip(spec.motors, motor_syms):
            lk = tree.link_of_joint(m.joint)
            locked = lk.nv == 0
            qd_j = 0 if locked else v[lk.v_index]
            qdd_j = 0 if locked else a[lk.v_index]
            if spec.mode == "motor":
                cur, cur_rate = x[i_index], xd[i_index]
                i_index += 1
            else:
                cur = cur_rate = 0
            terms = motor_terms(m, s, spec.mode, qd_j, qdd_j, cur, cur_rate, u[spec.motors.index(m)], locked)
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

        tau_id = dyn.inverse_dynamics(tree, links, q, v, a, gravity)
        F = ca.vertcat(dyn.kinematic_rows(tree, links, q, v, xd[0:nq]),
                       tau_id - ca.vertcat(*applied) if nv else ca.SX(0, 1),
                       *circuit_rows)
        assert F.shape[0] == nx, (F.shape, nx)

        joint_out = self._joint_outputs(tree, q, v, applied)
        marker_out = self._marker_outputs(tree, links, states_k)
        ke, pe = dyn.energies(tree, links, states_k, gravity)
        energy = {"energy.kinetic": (ke + kinetic_extra, "J"), "energy.potential": (pe + spring_pe, "J"),
                  "energy.magnetic": (magnetic, "J")}
        all_out = {**joint_out, **outputs, **marker_out, **energy}
        self.output_names = tuple(all_out)
        self.output_units = tuple(unit for _, unit in all_out.values())
        y = ca.vertcat(*[expr for expr, _ in all_out.values()])

        J = ca.jacobian(F, x) + cj * ca.jacobian(F, xd)
        self._symbolic = {"t": t, "x": x, "xd": xd, "p": p, "u": u, "cj": cj, "F": F, "J": J, "y": y}
        fns = self.functions_named("")
        self.residual, self.newton, self.outputs = fns["residual"], fns["newton"], fns["outputs"]
        # mechanics-only helpers (no motors): ID(q, v, a) and its Jacobian in a
        self._id_fn = ca.Function("inverse_dynamics", [q, v, a, p], [tau_id])
        self._mass_fn = ca.Function("mass_matrix", [q, p], [ca.jacobian(tau_id, a)])
        fk = [st.p + st.R @ mk for lk, st in zip(tree.links, states_k)
              for mk in (ca.DM(list(m.position)) for m in lk.body.markers)]
        self._fk_fn = ca.Function("forward_kinematics", [q, p], fk if fk else [ca.SX(0, 1)])

    def functions_named(self, prefix: str) -> dict:
        """The residual, Newton-matrix and output Functions named ``<prefix><function>``.

        Inputs ``(t, x, xd, p, u)`` (+ ``cj`` for newton): the generated C's signature.
        """
        s = self._symbolic
        args, names = [s["t"], s["x"], s["xd"], s["p"], s["u"]], ["t", "x", "xd", "p", "u"]
        return {
            "residual": ca.Function(f"{prefix}residual", args, [s["F"]], names, ["F"]),
            "newton": ca.Function(f"{prefix}newton", args + [s["cj"]], [s["J"]], names + ["cj"], ["J"]),
            "outputs": ca.Function(f"{prefix}outputs", args, [s["y"]], names, ["y"]),
        }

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
        return Model(self.spec.with_mode(mode))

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

        ``x0`` may override the start; ``xd0`` then solves ``F(0, x0, xd0) = 0``.
        """
        p = self.parameter_vector(params)
        x = self.default_x0() if x0 is None else np.asarray(x0, dtype=float).copy()
        u = self.input_values(0.0)
        xd = np.zeros_like(x)
        for _ in range(INIT_NEWTON_ITERS):
            F = np.array(self.residual(0.0, x, xd, p, u)).ravel()
            Jxd = np.array(self.newton(0.0, x, xd, p, u, 1.0)) - np.array(self.newton(0.0, x, xd, p, u, 0.0))
            xd = xd - np.linalg.solve(Jxd, F)
        return x, xd

    def default_x0(self) -> np.ndarray:
        """x at t = 0 from the spec: joint q0 and qd0, currents zero."""
        x = np.zeros(len(self.states))
        nq = self.tree.nq
        for lk in self.tree.links:
            if lk.nq:
                x[lk.q_index:lk.q_index + lk.nq] = lk.joint.q0
                x[nq + lk.v_index:nq + lk.v_index + lk.nv] = lk.joint.qd0
        return x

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
