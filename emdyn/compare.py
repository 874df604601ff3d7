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
both runs (columns ``motor.<signal>`` and ``ideal.<signal>``), the summary as text and
JSON, and the figures of :mod:`emdyn.compare_plots`.

Nothing here knows a particular mechanism: the end-effector is the marker named ``tip``
if there is one, else the last marker of the last body that has one.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

DEFAULT_T_END = 3.0
#: Output spacing [s]: fine enough to resolve the mechanical motion and a step's first
#: millisecond; the current's own rise (La / (Ra + (1 + A) R1) ~ 15 us) is faster still.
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


@dataclass(frozen=True)
class Comparison:
    """Both runs of one spec and their summary.

    Attributes
    ----------
    model : emdyn.Model
        The spec in motor mode.
    motor, ideal : emdyn.result.Result
        The two runs, on the same output times.
    summary : dict
        JSON-ready numbers, see :func:`summarize`.
    params : dict
        Parameter overrides both runs used ({name: SI value}).
    """

    model: object
    motor: object
    ideal: object
    summary: dict
    params: dict


def end_effector(model) -> str | None:
    """Name of the marker the comparison follows (``tip`` if present), or None."""
    names = [m.name for lk in model.tree.links for m in lk.body.markers]
    if not names:
        return None
    return END_EFFECTOR if END_EFFECTOR in names else names[-1]


def ideal_start(motor_model, ideal_model, x0_motor) -> np.ndarray:
    """The ideal run's x0: the motor run's joint positions and rates (ideal mode has no
    current states; x = [q, v] in both layouts)."""
    n = len(ideal_model.states)
    assert motor_model.state_names[:n] == ideal_model.state_names, "q, v layouts differ"
    return np.asarray(x0_motor, dtype=float)[:n].copy()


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
    """
    import emdyn

    base = spec if isinstance(spec, emdyn.Model) else emdyn.load(spec)
    motor_model = base if base.spec.mode == "motor" else base.with_mode("motor")
    ideal_model = motor_model.with_mode("ideal")
    params = dict(params or {})
    x0 = motor_model.default_x0()
    motor = motor_model.compile(rebuild=rebuild).simulate(t_end, dt, rtol=rtol, atol=atol, x0=x0, params=params)
    ideal = ideal_model.compile(rebuild=rebuild).simulate(
        t_end, dt, rtol=rtol, atol=atol, x0=ideal_start(motor_model, ideal_model, x0), params=params)
    summary = summarize(motor_model, motor, ideal, params)
    return Comparison(motor_model, motor, ideal, summary, params)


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


def limit_summary(model, motor, ideal, name, params) -> dict:
    """Peak current and voltage of motor ``name`` against its peak current and bus voltage.

    The voltage that the bus limits is the amplifier output ``m.amplifier`` for a
    current-feedback driver (it saturates smoothly at +-V_bus) and the terminal voltage
    ``m.v`` for a voltage driver. For the ideal run, ``m.v`` is the voltage the commanded
    torque would need (``Ra I_cmd + Ka N q'``).
    """
    p = model.parameter_vector(params)
    value = lambda field: float(p[model.parameters.index(f"motors.{name}.{field}")])  # noqa: E731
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
    v_ideal = float(np.max(np.abs(ideal[f"{name}.v"])))
    i_ideal = float(np.max(np.abs(ideal[f"{name}.i"])))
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
    travel = lambda p: float(np.max(np.linalg.norm(p - p[0], axis=1)))  # noqa: E731
    return {"marker": tip, "difference_peak": float(d[k]), "difference_peak_at": float(motor.t[k]),
            "difference_final": float(d[-1]), "travel_motor": travel(pm), "travel_ideal": travel(pi)}


def summarize(model, motor, ideal, params=None) -> dict:
    """JSON-ready summary of a motor/ideal pair (SI units: m, s, N m, A, V, rad/s).

    Keys: ``spec``, ``t_end``, ``tip`` (see :func:`tip_summary`), ``motors`` (per motor:
    ``torque`` from :func:`torque_summary` and ``limits`` from :func:`limit_summary`),
    ``joints`` (peak rates and final positions of both runs) and ``limits_reached``
    (readable list, empty when no limit was reached).
    """
    if not np.array_equal(motor.t, ideal.t):
        raise ValueError("the two runs must share their output times")
    motors, reached = {}, []
    for m in model.spec.motors:
        lim = limit_summary(model, motor, ideal, m.name, params)
        motors[m.name] = {"joint": m.joint, "torque": torque_summary(model, motor, ideal, m.name), "limits": lim}
        if lim["current_limit_reached"]:
            reached.append(f"{m.name}: current {lim['current_peak']:.4g} A reached the {lim['peak_current_limit']:.4g} A peak")
        if lim["bus_voltage_reached"]:
            reached.append(f"{m.name}: {lim['voltage_signal']} {lim['voltage_peak']:.4g} V reached the "
                           f"{lim['bus_voltage']:.4g} V bus")
    joints = {}
    for lk in model.tree.links:
        j = lk.joint.name
        if lk.nq == 1 and f"{j}.qd" in motor:
            joints[j] = {"rate_peak_motor": float(np.max(np.abs(motor[f"{j}.qd"]))),
                         "rate_peak_ideal": float(np.max(np.abs(ideal[f"{j}.qd"]))),
                         "q_final_motor": float(motor[f"{j}.q"][-1]), "q_final_ideal": float(ideal[f"{j}.q"][-1])}
    ideal_beyond = [f"{n}: the ideal torque needs {d['limits']['ideal_voltage_needed_peak']:.4g} V "
                    f"(bus {d['limits']['bus_voltage']:.4g} V)" for n, d in motors.items()
                    if d["limits"]["ideal_voltage_above_bus"]]
    return {"spec": model.name, "t_end": float(motor.t[-1]), "dt": float(motor.t[1] - motor.t[0]),
            "params": {k: float(v) for k, v in (params or {}).items()},
            "tip": tip_summary(model, motor, ideal), "motors": motors, "joints": joints,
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
        tq, lim = d["torque"], d["limits"]
        out.append(f"  {name} ({d['joint']}): generated torque peak {tq['generated_peak']:.4g} N*m at "
                   f"t = {tq['generated_peak_at']:.3g} s (command peak {tq['command_peak']:.4g} N*m); "
                   f"current peak {lim['current_peak']:.4g} A of {lim['peak_current_limit']:.4g} A; "
                   f"{lim['voltage_signal']} peak {lim['voltage_peak']:.4g} V of {lim['bus_voltage']:.4g} V")
        for s in tq["segments"]:
            out.append(f"      {s['t0']:g}..{s['t1']:g} s: command {s['command']:.4g}, generated "
                       f"{s['start']:.4g} -> {s['end']:.4g} N*m (peak {s['peak']:.4g} at {s['peak_at']:.3g} s)")
    out.append("  limits reached: " + ("; ".join(summary["limits_reached"]) or "none"))
    if summary["ideal_beyond_limits"]:
        out.append("  ideal run beyond the motors: " + "; ".join(summary["ideal_beyond_limits"]))
    return "\n".join(out)


def both_to_csv(cmp: Comparison, path) -> None:
    """CSV ``t, motor.<outputs...>, ideal.<outputs...>`` of the two runs."""
    header = ["t", *(f"motor.{n}" for n in cmp.motor.output_names), *(f"ideal.{n}" for n in cmp.ideal.output_names)]
    data = np.column_stack([cmp.motor.t, cmp.motor.y, cmp.ideal.y])
    np.savetxt(path, data, delimiter=",", fmt="%.17g", header=",".join(header), comments="")


def write(cmp: Comparison, out_dir, *, figures: bool = True, dpi: int | None = None) -> list[Path]:
    """Write the CSV, ``summary.txt``, ``summary.json`` and (optionally) the figures into
    ``out_dir`` (created). Returns the paths written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / FILES["csv"], out / FILES["text"], out / FILES["json"]]
    both_to_csv(cmp, paths[0])
    paths[1].write_text(summary_text(cmp.summary) + "\n", encoding="utf-8")
    paths[2].write_text(json.dumps(cmp.summary, indent=1) + "\n", encoding="utf-8")
    if figures:
        from emdyn.compare_plots import write_figures

        paths += write_figures(cmp, out, dpi=dpi)
    return paths
