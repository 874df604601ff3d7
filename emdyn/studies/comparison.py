"""Motor against ideal torque: the seed's comparison (§5, Fig. 3, 4, 6, 7) for any spec.

One spec is simulated twice from the same start:

- **motor**: the motors, gears and drivers of the spec (the seed's Eq. 20 model);
- **ideal**: the same spec through ``model.with_mode("ideal")``, every motor replaced by
  the joint torque its command asks for (the seed's "user-specified torque" model).

:func:`compare` returns both results and a summary of the differences: the peak distance
between the end-effector positions of the two runs, the generated torque against the
commanded one (at the start and end of every interval of constant command, and its
peak), and the motor limits (peak current, bus voltage through the amplifier output or,
for a voltage driver, the terminal voltage) with whether each was reached. In ideal mode
``m.v`` is the quasi-static voltage the commanded torque would need, so the summary also
says when the ideal run asks for more than the bus can give. :func:`write` saves a CSV of
both runs (columns ``motor.<signal>`` and ``ideal.<signal>``) and the summary as text and
JSON; :func:`emdyn.viz.compare.write_figures` draws the figures.

Nothing here knows a particular mechanism: the end-effector is the marker named ``tip``
if there is one, else the last marker of the last body that has one.

Joint rates are relative rates. On a floating base, or below a flexible body, a joint's
rate is not the motion of its body in space (the base recoils, the parent bends), and the
seed plots the latter for its antenna ("the angular velocity of Flexible Body 2", Fig. 7).
For such models the comparison adds, per motor-driven joint, the absolute angular
velocity of the joint's child body about the joint axis, ``<body>.w_axis`` [rad/s]
(:func:`body_rates`): computed from each run's ``q`` and ``v`` by the model's own forward
sweep (seed Eq. 1), not an output of the model.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from emdyn.errors import ComparisonError, EmdynError
from emdyn.files import replace_atomically, write_text
from emdyn.mechanics import dynamics as dyn
from emdyn.model import Model, load
from emdyn.model.parameters import ParameterBuilder
from emdyn.sim import compile

DEFAULT_T_END = 3.0
#: Output spacing [s]: fine enough to resolve the mechanical motion and a step's first
#: millisecond; the current's own rise (La / (Ra + (1 + A) R1): ~15 us for robot3's
#: BE343J drivers) is faster still.
DEFAULT_DT = 1e-3
DEFAULT_RTOL = 1e-6
DEFAULT_ATOL = 1e-8
END_EFFECTOR = "tip"
PREFIXES = ("motor", "ideal")
#: The smooth amplifier limit departs from the linear output by width*log(1 + e^-k) at
#: k widths below the bus; within 2 widths (13 % of a width) we call it saturated.
SATURATION_WIDTHS = 2.0
#: A command counts as constant over an interval when it varies by less than this
#: fraction of its magnitude.
CONSTANT_TOLERANCE = 1e-9
FILES = {"csv": "compare.csv", "text": "summary.txt", "json": "summary.json"}
#: Suffix of the derived absolute body rate signals (see :func:`body_rates`).
BODY_RATE = "w_axis"


@dataclass(frozen=True)
class Comparison:
    """Both runs of one spec and their summary.

    Attributes
    ----------
    model : emdyn.Model
        The spec in motor mode.
    motor, ideal : emdyn.sim.Result
        The two runs, on the same output times.
    summary : dict
        JSON-ready numbers, see :func:`summarize`.
    params : dict
        Parameter overrides both runs used ({name: SI value}).
    body_rates : dict
        ``{"motor": {signal: array}, "ideal": {...}}``: the derived ``<body>.w_axis``
        signals of :func:`body_rates` [rad/s] on the runs' output times; empty for a
        fixed-base rigid model.
    """

    model: object
    motor: object
    ideal: object
    summary: dict
    params: dict
    body_rates: dict = None

    def signal(self, run: str, name: str) -> np.ndarray:
        """Output ``name`` of run ``"motor"`` or ``"ideal"``, derived body rates included."""
        derived = (self.body_rates or {}).get(run, {})
        return derived[name] if name in derived else getattr(self, run)[name]


def end_effector(model) -> str | None:
    """Name of the marker the comparison follows (``tip`` if present), or None."""
    names = [m.name for lk in model.tree.links for m in lk.body.markers]
    if not names:
        return None
    return END_EFFECTOR if END_EFFECTOR in names else names[-1]


def ideal_start(motor_model, ideal_model, x0_motor) -> np.ndarray:
    """The ideal run's x0, state by state by name, from the motor run's x0: joint positions
    and rates, and a closed loop's multipliers (which sit after the motor currents in the
    motor layout; the consistent initialisation solves them again). Ideal mode has no
    current states."""
    index = {name: i for i, name in enumerate(motor_model.state_names)}
    missing = [name for name in ideal_model.state_names if name not in index]
    if missing:
        raise EmdynError(f"the ideal model of '{ideal_model.name}' has states the motor model lacks: {missing}")
    return np.asarray(x0_motor, dtype=float)[[index[name] for name in ideal_model.state_names]]


def declared_joints(model) -> list[str]:
    """One-DOF joints of the spec as written (not those a flexible body expands into)."""
    generated = {j.name for e in model.spec.flexible for j in e.joints}
    return [lk.joint.name for lk in model.tree.links if lk.nq == 1 and lk.joint.name not in generated]


def rate_bodies(model) -> list[tuple[str, str]]:
    """``(joint, child body)`` of every motor-driven, unlocked joint whose rate is not its
    body's rate in space: all of them when the tree has a free joint (floating base) or a
    flexible body, none otherwise."""
    floating = any(lk.joint.type == "free" for lk in model.tree.links) or bool(model.spec.flexible)
    if not floating:
        return []
    driven = {m.joint for m in model.spec.motors}
    return [(lk.joint.name, lk.body.name) for lk in model.tree.links
            if lk.nq == 1 and lk.joint.name in driven and lk.joint.type == "revolute"]


def body_rate_function(model, pairs):
    """CasADi Function ``(q, v, p_links) -> [w_1, ...]`` and the names of ``p_links``.

    ``w_k`` is the absolute angular velocity [rad/s] of the child body of ``pairs[k] =
    (joint, body)``, in that body's coordinates, projected on the joint axis (the forward
    sweep's ``w``, seed Eq. 1: base motion, every parent joint and, for a revolute joint
    about a fixed child axis, ``q'`` of the joint itself).
    """
    tree = model.tree
    params = ParameterBuilder()
    links = dyn.declare_link_parameters(tree, params)
    table, p = params.freeze()
    q, v = ca.SX.sym("q", tree.nq), ca.SX.sym("v", tree.nv)
    zero = ca.SX.zeros(tree.nv)
    states = dyn.forward_sweep(tree, links, q, v, zero, ca.DM.zeros(3, 1))
    index = {lk.joint.name: k for k, lk in enumerate(tree.links)}
    outs = []
    for joint, _ in pairs:
        lk = tree.links[index[joint]]
        axis = ca.DM(np.array(lk.joint.child_frame.rotation)) @ ca.DM(np.array(lk.joint.axis, dtype=float))
        outs.append(ca.dot(states[index[joint]].w, axis))
    return ca.Function("body_rates", [q, v, p], outs), table.names


def body_rates(model, result, params=None) -> dict:
    """``{"<body>.w_axis": array}``: the absolute angular velocity [rad/s] of the child body
    of each joint of :func:`rate_bodies` about the joint axis, from ``result``'s ``q`` and
    ``v`` (a motor or an ideal run; both start x with ``[q, v]``)."""
    pairs = rate_bodies(model)
    if not pairs:
        return {}
    fn, names = body_rate_function(model, pairs)
    full = model.parameter_vector(params)
    p = np.array([full[model.parameters.index(n)] for n in names])
    nq, nv = model.tree.nq, model.tree.nv
    x = np.asarray(result.x)
    mapped = fn.map(x.shape[0])
    res = mapped(x[:, :nq].T, x[:, nq:nq + nv].T, np.tile(p[:, None], (1, x.shape[0])))
    res = res if isinstance(res, (list, tuple)) else [res]
    return {f"{body}.{BODY_RATE}": np.array(r).ravel() for (_, body), r in zip(pairs, res)}


def compare(spec, *, t_end: float = DEFAULT_T_END, dt: float = DEFAULT_DT, params=None,
            rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL, rebuild: str = "auto") -> Comparison:
    """Simulate ``spec`` with motors and with ideal torques from one start.

    Parameters
    ----------
    spec : path or emdyn.Model
        A spec file or a model (its mode is ignored: both modes run).
    t_end, dt : float
        Final time and output spacing [s].
    params : dict, optional
        ``{parameter: SI value}`` applied to both runs.
    rtol, atol : float
        Integrator tolerances, the same for both runs.

    Returns
    -------
    Comparison

    Raises
    ------
    ComparisonError
        When a run fails: names the run, carries its trajectory so far and the run that
        finished (an ideal torque with no back-EMF can spin a mechanism up without bound).
    """
    base = spec if isinstance(spec, Model) else load(spec)
    if not base.spec.motors:
        raise EmdynError(f"model '{base.name}' has no motors: no motor and ideal-torque runs to compare")
    motor_model = base if base.spec.mode == "motor" else base.with_mode("motor")
    ideal_model = motor_model.with_mode("ideal")
    params = dict(params or {})
    runs, x0 = {}, None
    for run, model in (("motor", motor_model), ("ideal", ideal_model)):
        sim = compile(model, rebuild=rebuild)
        try:
            if run == "motor":
                # new lengths move a loop's assembled start: assemble it again with the overrides
                x0 = motor_model.initial_state(params)[0] if params and motor_model.has_loops \
                    else motor_model.default_x0()
                start = x0
            else:
                start = ideal_start(motor_model, ideal_model, x0)
            runs[run] = sim.simulate(t_end, dt, rtol=rtol, atol=atol, x0=start, params=params)
        except EmdynError as exc:  # the run or its start: say which run; keep the one that finished
            raise ComparisonError(run, exc, runs) from exc
    motor, ideal = runs["motor"], runs["ideal"]
    rates = {"motor": body_rates(motor_model, motor, params), "ideal": body_rates(ideal_model, ideal, params)}
    summary = summarize(motor_model, motor, ideal, params, rates)
    return Comparison(motor_model, motor, ideal, summary, params, rates)


def _segments(model, t, t_end):
    """Index arrays of the output samples strictly inside each interval between input
    breakpoints (samples at a jump belong to neither side)."""
    edges = [0.0, *model.breakpoints(t_end), float(t[-1]) + 1.0]
    out = []
    for a, b in zip(edges[:-1], edges[1:]):
        idx = np.flatnonzero((t > a) & (t < b))
        if len(idx):
            out.append((a, min(b, float(t_end)), idx))
    return out


def torque_summary(model, motor, ideal, name) -> dict:
    """Generated (motor run) against commanded (ideal run) joint torque of motor ``name``.

    ``segments`` lists every interval of constant nonzero command: its command, and the
    generated torque at its first and last output sample inside it, and the largest
    generated torque in magnitude (seed Fig. 3: start near the reference, decay).
    """
    gen, cmd = motor[f"{name}.torque"], ideal[f"{name}.torque"]
    segments = []
    for a, b, idx in _segments(model, motor.t, motor.t[-1]):
        c = cmd[idx]
        scale = np.max(np.abs(c))
        if scale == 0 or np.ptp(c) > CONSTANT_TOLERANCE * scale:
            continue
        g = gen[idx]
        k = int(np.argmax(np.abs(g)))
        segments.append({"t0": a, "t1": b, "command": float(c[0]), "start": float(g[0]), "end": float(g[-1]),
                         "peak": float(g[k]), "peak_at": float(motor.t[idx[k]])})
    k = int(np.argmax(np.abs(gen)))
    cmd_peak = float(np.max(np.abs(cmd)))
    return {
        "command_peak": cmd_peak,
        "generated_peak": float(abs(gen[k])),
        "generated_peak_at": float(motor.t[k]),
        "peak_ratio": float(abs(gen[k]) / cmd_peak) if cmd_peak else None,
        "difference_peak": float(np.max(np.abs(gen - cmd))),
        "segments": segments,
    }


def needed_voltage(model, ideal, name, params=None) -> np.ndarray:
    """The voltage [V] motor ``name``'s driver would have to put out for the ideal run's
    torque, to compare with its bus: the terminal voltage ``m.v = Ra I_cmd + Ka N q'``
    for a voltage driver; for a current-feedback driver the amplifier output
    ``m.v + R1 I_cmd`` (it drives the sense resistor R1 in series with the armature)."""
    motor = next(m for m in model.spec.motors if m.name == name)
    if motor.driver.type != "current_feedback":
        return ideal[f"{name}.v"]
    r1 = float(model.parameter_vector(params)[model.parameters.index(f"motors.{name}.driver.sense_resistance")])
    return ideal[f"{name}.v"] + r1 * ideal[f"{name}.i"]


def limit_summary(model, motor, ideal, name, params) -> dict:
    """Peak current and voltage of motor ``name`` against its peak current and bus voltage.

    The voltage that the bus limits is the amplifier output ``m.amplifier`` for a
    current-feedback driver (it saturates smoothly at +-V_bus) and the terminal voltage
    ``m.v`` for a voltage driver. For the ideal run, the same voltage as its commanded
    torque would need it (:func:`needed_voltage`).
    """
    p = model.parameter_vector(params)
    value = lambda field: float(p[model.parameters.index(f"motors.{name}.{field}")])
    i_peak, v_bus = value("peak_current"), value("bus_voltage")
    i_run = float(np.max(np.abs(motor[f"{name}.i"])))
    amp = f"{name}.amplifier"
    if amp in motor:
        width = value("driver.saturation_width")
        v_run = float(np.max(np.abs(motor[amp])))
        v_reached = v_run >= v_bus - SATURATION_WIDTHS * width
        v_signal = amp
    else:
        v_run = float(np.max(np.abs(motor[f"{name}.v"])))
        v_reached = v_run >= v_bus
        v_signal = f"{name}.v"
    i_ideal = float(np.max(np.abs(ideal[f"{name}.i"])))
    v_ideal = float(np.max(np.abs(needed_voltage(model, ideal, name, params))))
    return {
        "peak_current_limit": i_peak, "current_peak": i_run, "current_limit_reached": i_run >= i_peak,
        "bus_voltage": v_bus, "voltage_signal": v_signal, "voltage_peak": v_run, "bus_voltage_reached": bool(v_reached),
        "terminal_voltage_peak": float(np.max(np.abs(motor[f"{name}.v"]))),
        "ideal_current_peak": i_ideal, "ideal_voltage_needed_peak": v_ideal,
        "ideal_current_above_limit": i_ideal >= i_peak, "ideal_voltage_above_bus": v_ideal > v_bus,
    }


def tip_summary(model, motor, ideal) -> dict | None:
    """Distance between the end-effector positions of the two runs [m]."""
    tip = end_effector(model)
    if tip is None:
        return None
    pm = np.column_stack([motor[f"{tip}.{c}"] for c in "xyz"])
    pi = np.column_stack([ideal[f"{tip}.{c}"] for c in "xyz"])
    d = np.linalg.norm(pm - pi, axis=1)
    k = int(np.argmax(d))
    travel = lambda p: float(np.max(np.linalg.norm(p - p[0], axis=1)))
    return {"marker": tip, "difference_peak": float(d[k]), "difference_peak_at": float(motor.t[k]),
            "difference_final": float(d[-1]), "travel_motor": travel(pm), "travel_ideal": travel(pi)}


def rate_summary(motor_rate, ideal_rate) -> dict:
    """Peak and RMS of one rate in both runs, and how alike their shapes are.

    ``correlation`` is the Pearson coefficient of the two time series (1: the same shape
    up to scale and offset, whatever the amplitudes); ``rms_ratio`` is motor over ideal.
    """
    a, b = np.asarray(motor_rate, dtype=float), np.asarray(ideal_rate, dtype=float)
    rms = lambda x: float(np.sqrt(np.mean(x**2)))
    spread = float(np.std(a) * np.std(b))
    return {"rate_peak_motor": float(np.max(np.abs(a))), "rate_peak_ideal": float(np.max(np.abs(b))),
            "rate_rms_motor": rms(a), "rate_rms_ideal": rms(b),
            "rms_ratio": rms(a) / rms(b) if rms(b) else None,
            "correlation": float(np.mean((a - a.mean()) * (b - b.mean())) / spread) if spread else None}


def summarize(model, motor, ideal, params=None, body_rates=None) -> dict:
    """JSON-ready summary of a motor/ideal pair (SI units: m, s, N m (N on a prismatic joint), A, V,
    rad/s).

    Keys: ``spec``, ``t_end``, ``tip`` (see :func:`tip_summary`), ``motors`` (per motor:
    ``torque`` from :func:`torque_summary` and ``limits`` from :func:`limit_summary`),
    ``joints`` (per one-DOF joint of the spec as written, see :func:`declared_joints`:
    :func:`rate_summary` of its rate and the final positions of both runs), ``bodies``
    (:func:`rate_summary` of each derived ``<body>.w_axis`` of ``body_rates``) and
    ``limits_reached`` (readable list, empty when no limit was reached).
    """
    if not np.array_equal(motor.t, ideal.t):
        raise ValueError("the two runs must share their output times")
    motors, reached = {}, []
    for m in model.spec.motors:
        lim = limit_summary(model, motor, ideal, m.name, params)
        motors[m.name] = {"joint": m.joint, "torque": torque_summary(model, motor, ideal, m.name), "limits": lim,
                          "torque_unit": motor.unit(f"{m.name}.torque")}  # N*m, or N on a prismatic joint
        if lim["current_limit_reached"]:
            reached.append(f"{m.name}: current {lim['current_peak']:.4g} A reached the "
                           f"{lim['peak_current_limit']:.4g} A peak")
        if lim["bus_voltage_reached"] and lim["voltage_peak"] > lim["bus_voltage"] and m.driver.type == "voltage":
            # a voltage driver applies its input unlimited: this run is above what the bus gives
            reached.append(f"{m.name}: {lim['voltage_signal']} {lim['voltage_peak']:.4g} V exceeds the "
                           f"{lim['bus_voltage']:.4g} V bus (a voltage driver applies its input unlimited: "
                           f"not a physical run of this bus)")
        elif lim["bus_voltage_reached"]:
            reached.append(f"{m.name}: {lim['voltage_signal']} {lim['voltage_peak']:.4g} V reached the "
                           f"{lim['bus_voltage']:.4g} V bus")
    joints = {}
    for j in declared_joints(model):
        if f"{j}.qd" in motor:
            joints[j] = {**rate_summary(motor[f"{j}.qd"], ideal[f"{j}.qd"]),
                         "q_final_motor": float(motor[f"{j}.q"][-1]), "q_final_ideal": float(ideal[f"{j}.q"][-1])}
    rates = body_rates or {}
    bodies = {n: rate_summary(rates["motor"][n], rates["ideal"][n]) for n in rates.get("motor", {})}
    ideal_beyond = [f"{n}: the ideal torque needs {d['limits']['ideal_voltage_needed_peak']:.4g} V "
                    f"(bus {d['limits']['bus_voltage']:.4g} V)" for n, d in motors.items()
                    if d["limits"]["ideal_voltage_above_bus"]]
    return {"spec": model.name, "t_end": float(motor.t[-1]), "dt": float(motor.t[1] - motor.t[0]),
            "params": {k: float(v) for k, v in (params or {}).items()},
            "tip": tip_summary(model, motor, ideal), "motors": motors, "joints": joints, "bodies": bodies,
            "limits_reached": reached, "ideal_beyond_limits": ideal_beyond}


def summary_text(summary: dict) -> str:
    """A few lines for a terminal or a report."""
    out = [f"{summary['spec']}: motor vs ideal torque, t = 0 .. {summary['t_end']:g} s"
           + (f", with {summary['params']}" if summary["params"] else "")]
    tip = summary["tip"]
    if tip:
        out.append(f"  {tip['marker']}: peak position difference {tip['difference_peak'] * 1e3:.4g} mm at "
                   f"t = {tip['difference_peak_at']:.3g} s ({tip['difference_final'] * 1e3:.4g} mm at the end); "
                   f"largest travel from the start: motor {tip['travel_motor'] * 1e3:.4g} mm, "
                   f"ideal {tip['travel_ideal'] * 1e3:.4g} mm")
    for name, d in summary["motors"].items():
        tq, lim, unit = d["torque"], d["limits"], d["torque_unit"]
        what = "force" if unit == "N" else "torque"
        out.append(f"  {name} ({d['joint']}): generated {what} peak {tq['generated_peak']:.4g} {unit} at "
                   f"t = {tq['generated_peak_at']:.3g} s (command peak {tq['command_peak']:.4g} {unit}); "
                   f"current peak {lim['current_peak']:.4g} A of {lim['peak_current_limit']:.4g} A; "
                   f"{lim['voltage_signal']} peak {lim['voltage_peak']:.4g} V of {lim['bus_voltage']:.4g} V")
        for s in tq["segments"]:
            out.append(f"      {s['t0']:g}..{s['t1']:g} s: command {s['command']:.4g}, generated "
                       f"{s['start']:.4g} -> {s['end']:.4g} {unit} (peak {s['peak']:.4g} at {s['peak_at']:.3g} s)")
    for name, r in summary.get("bodies", {}).items():
        out.append(f"  {name} (absolute, about the joint axis): peak motor {r['rate_peak_motor']:.4g} rad/s, "
                   f"ideal {r['rate_peak_ideal']:.4g} rad/s; RMS ratio motor/ideal {_number(r['rms_ratio'])}, "
                   f"correlation {_number(r['correlation'])}")
    out.append("  limits reached: " + ("; ".join(summary["limits_reached"]) or "none"))
    if summary["ideal_beyond_limits"]:
        out.append("  ideal run beyond the motors: " + "; ".join(summary["ideal_beyond_limits"]))
    return "\n".join(out)


def _number(value, spec: str = ".3g") -> str:
    """``value`` formatted, or ``n/a`` for a summary entry that is undefined (None: an RMS
    ratio over a run at rest, a correlation with a constant signal)."""
    return "n/a" if value is None else format(value, spec)


def both_to_csv(cmp: Comparison, path) -> None:
    """CSV ``t, motor.<outputs...>, ideal.<outputs...>`` of the two runs, each run's
    derived ``<body>.w_axis`` rates after its outputs."""
    header, columns = ["t"], [cmp.motor.t[:, None]]
    for run in PREFIXES:
        res, derived = getattr(cmp, run), (cmp.body_rates or {}).get(run, {})
        header += [f"{run}.{n}" for n in (*res.output_names, *derived)]
        columns += [res.y, *(v[:, None] for v in derived.values())]
    data = np.column_stack(columns)
    with replace_atomically(path) as fh:
        np.savetxt(fh, data, delimiter=",", fmt="%.17g", header=",".join(header), comments="")


def write(cmp: Comparison, out_dir, *, csv: bool = True) -> list[Path]:
    """Write the CSV (unless ``csv`` is False), ``summary.txt`` and ``summary.json`` into
    ``out_dir`` (created); :func:`emdyn.viz.compare.write_figures` adds the figures.
    Returns the paths written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / FILES["text"], out / FILES["json"]]
    if csv:
        paths.insert(0, out / FILES["csv"])
        both_to_csv(cmp, paths[0])
    write_text(paths[-2], summary_text(cmp.summary) + "\n")
    write_text(paths[-1], json.dumps(cmp.summary, indent=1) + "\n")
    return paths
