"""Regenerate the figures, the animation and the quoted numbers of docs/seed_studies.md.

    python docs/make_figures.py            # all studies: PNGs, GIF, seed_studies.json
    python docs/make_figures.py --no-gif   # skip the animation (the slow part)

Each study is one ``emdyn compare`` run (:func:`emdyn.studies.comparison.compare`); its figures go to
``docs/figures/<study>/``. Every number the document quotes is produced here by
:func:`quoted_numbers` and stored in ``docs/seed_studies.json``; tests/test_compare.py
recomputes them and checks both that file and the document's text, so the document
cannot drift from the code.

The antenna study (seed §5, Fig. 5-7) runs 10 s (five periods of its 15 cos(pi t) V
input) with a 5 ms output spacing (50 samples per period of the panels' 4 Hz mode; the
CSV of ``emdyn compare`` is about 12 MB) and adds :func:`antenna_numbers`, with a
fine-grid run of the first 0.3 ms (:func:`startup`) for the driver's start transient.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
FIGURES = DOCS / "figures"
NUMBERS = DOCS / "seed_studies.json"
DOC = DOCS / "seed_studies.md"
GIF = FIGURES / "robot3.gif"
ANTENNA_GIF = FIGURES / "antenna.gif"
GIF_FRAMES = 40
GIF_DPI = 70
DOC_DPI = 90
#: The bus voltage [V] of the saturation study: low enough that the amplifier of joint 2
#: reaches it while gravity back-drives the motor (it peaks at ~265 V on the 340 V bus).
LOW_BUS = 150.0

#: The antenna study's horizon [s] and output spacing [s] (see the module docstring).
ANTENNA_T_END = 10.0
ANTENNA_DT = 5e-3
#: Period [s] of the antenna's input 15 cos(pi t) V.
ANTENNA_PERIOD = 2.0
#: Fine grid of the antenna's start transient: span [s] and samples.
STARTUP_SPAN = 3e-4
STARTUP_SAMPLES = 601
#: "Settled" for the start transient: the current within this fraction of its value at
#: the end of the fine grid.
SETTLED = 0.01
STARTUP_FIGURE = "startup.png"

#: study key -> (spec, parameter overrides for both runs, other arguments of compare)
STUDIES = {
    "robot3_nogravity": ("specs/robot3_nogravity.yaml", {}, {}),
    "robot3": ("specs/robot3.yaml", {}, {}),
    "robot3_bus150": ("specs/robot3.yaml", {f"motors.m{k}.bus_voltage": LOW_BUS for k in (1, 2, 3)}, {}),
    "antenna": ("specs/antenna.yaml", {}, {"t_end": ANTENNA_T_END, "dt": ANTENNA_DT}),
}


def run_studies(keys=None) -> dict:
    """``{study: Comparison}`` for the studies of :data:`STUDIES`."""
    from emdyn.studies.comparison import compare

    return {k: compare(ROOT / STUDIES[k][0], params=STUDIES[k][1], **STUDIES[k][2]) for k in (keys or STUDIES)}


def _sig(x: float, digits: int = 3) -> str:
    """``x`` to ``digits`` significant digits, plain notation (as the document writes it)."""
    text = f"{x:.{digits}g}"
    return text if "e" not in text else f"{x:.{max(digits - 1, 0)}e}"


def _segment(cmp, motor, k):
    return cmp.summary["motors"][motor]["torque"]["segments"][k]


def analytic_numbers(model) -> dict:
    """Closed forms for one current-feedback motor of ``model`` (the first), SI units.

    - ``static_torque``: stall torque for the first command, ``N Kb A V_in / (Ra + (1+A) R1)``
      (Eq. 23 with R_m = Ra), against the ``N Kb V_in / R1`` of Eq. 24;
    - ``tau_electrical``: the current's time constant ``La / (Ra + (1 + A) R1)``;
    - ``emf_gain``: generated-torque loss per joint rate, ``N^2 Kb Ka / (Ra + (1+A) R1)``;
    - ``zero_torque_rate``: joint rate at which back-EMF cancels the command, ``A V_in / (Ka N)``;
    - ``saturation_rate``: joint rate at which back-EMF alone reaches the bus, ``V_bus / (Ka N)``;
    - ``amplifier_start``: the amplifier output at the step, ``A V_in``;
    - ``r_regulated``, ``r_saturated``: the resistance the back-EMF sees, ``Ra + (1+A) R1``
      while the amplifier regulates and ``Ra + R1`` once it is saturated;
    - ``reflected_inertia``, ``reflected_damping``, ``joint_friction``: the rotor's
      ``N^2 J``, ``N^2 b`` and ``N tau_c`` at the joint;
    - ``emf_constant``: back-EMF per joint rate, ``Ka N``; ``static_gain_deficit``: how far
      the static gain falls below Eq. 24's, ``1 - A R1 / (Ra + (1+A) R1)``.
    """
    m = model.spec.motors[0]
    d = m.driver
    r_total = m.Ra + (1 + d.gain) * d.sense_resistance
    vin = float(model.input_values(0.0)[0])
    return {
        "static_torque": m.gear * m.Kb * d.gain * vin / r_total,
        "tau_electrical": m.La / r_total,
        "emf_gain": m.gear**2 * m.Kb * m.Ka / r_total,
        "zero_torque_rate": d.gain * vin / (m.Ka * m.gear),
        "saturation_rate": m.bus_voltage / (m.Ka * m.gear),
        "amplifier_start": d.gain * vin,
        "r_regulated": r_total,
        "r_saturated": m.Ra + d.sense_resistance,
        "reflected_inertia": m.gear**2 * m.rotor_inertia,
        "reflected_damping": m.gear**2 * m.damping,
        "joint_friction": m.gear * m.static_friction,
        "emf_constant": m.Ka * m.gear,
        "static_gain_deficit": 1.0 - d.gain * d.sense_resistance / r_total,
    }


def startup(cmp, motor: str = "m2"):
    """The motor run's first :data:`STARTUP_SPAN` on a fine grid (the library is cached).

    Returns ``(t, amplifier, current)`` [s, V, A] of ``motor``.
    """
    t = np.linspace(0.0, STARTUP_SPAN, STARTUP_SAMPLES)
    from emdyn.sim import compile

    res = compile(cmp.model).simulate(STARTUP_SPAN, t_eval=t, rtol=1e-8, atol=1e-10, params=cmp.params)
    return res.t, res[f"{motor}.amplifier"], res[f"{motor}.i"]


def startup_closed_form(model, motor: str = "m2") -> dict:
    """The current-feedback driver's start from I = 0 against a command above the bus.

    While ``A V_in > V_bus + A R1 I`` the amplifier sits at the bus and the circuit is
    ``La I' = V_bus - (Ra + R1) I`` (back-EMF still zero), so
    ``I = I_sat (1 - exp(-t / tau_s))`` with ``I_sat = V_bus / (Ra + R1)`` and
    ``tau_s = La / (Ra + R1)``; it leaves saturation at ``I_exit = (A V_in - V_bus) / (A R1)``,
    after ``t_sat = -tau_s ln(1 - I_exit / I_sat)``.
    """
    k = [x.name for x in model.spec.motors].index(motor)
    m = model.spec.motors[k]
    d = m.driver
    vin = float(model.input_values(0.0)[k])
    tau_s = m.La / (m.Ra + d.sense_resistance)
    i_sat = m.bus_voltage / (m.Ra + d.sense_resistance)
    i_exit = (d.gain * vin - m.bus_voltage) / (d.gain * d.sense_resistance)
    return {"amplifier_demand": d.gain * vin, "tau_s": tau_s, "i_sat": i_sat, "i_exit": i_exit,
            "t_sat": -tau_s * np.log(1.0 - i_exit / i_sat)}


def startup_figure(cmp, path, motor: str = "m2") -> Path:
    """The antenna's start on the fine grid: amplifier output against the bus, and the
    generated torque ``N Kb I`` against the commanded ``N Kb V_in / R1``."""
    import matplotlib.pyplot as plt

    t, amp, cur = startup(cmp, motor)
    m = cmp.model.spec.motors[[x.name for x in cmp.model.spec.motors].index(motor)]
    closed = startup_closed_form(cmp.model, motor)
    command = float(cmp.ideal[f"{motor}.torque"][0])
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 5.2), sharex=True)
    a1.plot(t * 1e6, amp, color="C2", label=f"{motor}.amplifier (motor model)")
    a1.axhline(m.bus_voltage, color="0.35", lw=0.9, ls=":", label=f"bus {m.bus_voltage:g} V")
    a1.axvline(closed["t_sat"] * 1e6, color="0.5", lw=0.8, ls="--", label="closed-form end of saturation")
    a1.set_ylabel("[V]")
    a2.plot(t * 1e6, m.gear * m.Kb * cur, color="C0", lw=1.6, label="generated N Kb I (motor model)")
    a2.axhline(command, color="C3", lw=1.4, ls="--", label="requested (ideal torque)")
    a2.set_ylabel("joint torque [N m]")
    a2.set_xlabel("t [us]")
    for ax in (a1, a2):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="small", loc="lower right")
    fig.suptitle(f"{cmp.model.name}: {motor}'s driver at the start (A V_in = {closed['amplifier_demand']:g} V)")
    fig.tight_layout()
    fig.savefig(path, dpi=DOC_DPI)
    plt.close(fig)
    return Path(path)


def _window_peak(t, x, t0, t1):
    """Largest |x| on t0 < t <= t1 (the sample at t0 excluded) and where it is."""
    idx = np.flatnonzero((t > t0) & (t <= t1 + 1e-12))
    k = idx[int(np.argmax(np.abs(x[idx])))]
    return float(abs(x[k])), float(t[k])


def antenna_numbers(cmp) -> dict:
    """The antenna study's measured numbers (SI), seed Fig. 6-7.

    - torque: the command's peak; |generated - commanded| on the first period (t > 0:
      the t = 0 sample, where the current is still zero, is the start transient below)
      against the later periods and the last one;
    - the start transient on a fine grid: when the amplifier leaves the bus (as
      :data:`emdyn.studies.comparison.SATURATION_WIDTHS` defines it) and when the current is within
      :data:`SETTLED` of its value, against :func:`startup_closed_form`;
    - panel 2's absolute angular velocity about the hinge axis (``panel2.w_axis``): peaks
      on the whole run and the last period, RMS ratio and correlation motor/ideal; the
      relative rate ``hinge2.qd`` for comparison; the final hinge angles and tip distance,
      and when |hinge2.q| first reaches pi (panel 2 folded flat onto panel 1);
    - closed forms at hinge 2: back-EMF torque per hinge rate ``N^2 Kb Ka / (Ra + (1+A) R1)``,
      reflected rotor inertia ``N^2 J`` and panel 2's inertia about the hinge (mass matrix
      at q0).
    """
    from emdyn.studies.comparison import SATURATION_WIDTHS

    t, s = cmp.motor.t, cmp.summary
    period = ANTENNA_PERIOD
    t_end = float(t[-1])
    diff = cmp.motor["m2.torque"] - cmp.ideal["m2.torque"]
    out = {"command_peak": s["motors"]["m2"]["torque"]["command_peak"]}
    out["diff_first"], out["diff_first_at"] = _window_peak(t, diff, 0.0, period)
    out["diff_later"], out["diff_later_at"] = _window_peak(t, diff, period, t_end)
    out["diff_last"], _ = _window_peak(t, diff, t_end - period, t_end)
    out["diff_first_percent"] = out["diff_first"] / out["command_peak"]

    ts, amp, cur = startup(cmp)
    p = cmp.model.parameter_vector(cmp.params)
    width = float(p[cmp.model.parameters.index("motors.m2.driver.saturation_width")])
    bus = float(p[cmp.model.parameters.index("motors.m2.bus_voltage")])
    out["start_saturated"] = float(ts[np.argmax(amp < bus - SATURATION_WIDTHS * width)])
    out["start_settled"] = float(ts[np.argmax(np.abs(cur - cur[-1]) < SETTLED * abs(cur[-1]))])
    closed = startup_closed_form(cmp.model)
    out["start_saturated_closed"] = closed["t_sat"]
    out["amplifier_demand"] = closed["amplifier_demand"]
    out["bus_voltage"] = bus

    b = s["bodies"]["panel2.w_axis"]
    w_m, w_i = cmp.signal("motor", "panel2.w_axis"), cmp.signal("ideal", "panel2.w_axis")
    out.update({"w_peak_motor": b["rate_peak_motor"], "w_peak_ideal": b["rate_peak_ideal"],
                "w_rms_ratio": b["rms_ratio"], "w_correlation": b["correlation"]})
    out["w_last_motor"], _ = _window_peak(t, w_m, t_end - period, t_end)
    out["w_last_ideal"], _ = _window_peak(t, w_i, t_end - period, t_end)
    h = s["joints"]["hinge2"]
    out.update({"hinge_peak_motor": h["rate_peak_motor"], "hinge_rms_ratio": h["rms_ratio"],
                "hinge_final_motor": h["q_final_motor"], "hinge_final_ideal": h["q_final_ideal"],
                "tip_final": s["tip"]["difference_final"]})
    out["bus_rate_peak"] = float(np.max(np.abs(cmp.motor["float.wy"])))
    for run in ("motor", "ideal"):  # panel 2 folded flat onto panel 1 (no contact is modelled)
        q = getattr(cmp, run)["hinge2.q"]
        out[f"fold_at_{run}"] = float(t[np.argmax(np.abs(q) >= np.pi)]) if np.any(np.abs(q) >= np.pi) else None

    m = cmp.model.spec.motors[[x.name for x in cmp.model.spec.motors].index("m2")]
    d = m.driver
    out["emf_gain"] = m.gear**2 * m.Kb * m.Ka / (m.Ra + (1 + d.gain) * d.sense_resistance)
    out["reflected_inertia"] = m.gear**2 * m.rotor_inertia
    q0 = cmp.model.default_x0()[:cmp.model.tree.nq]
    k = next(lk.v_index for lk in cmp.model.tree.links if lk.joint.name == "hinge2")
    out["panel2_inertia"] = float(cmp.model.mass_matrix(q0)[k, k])
    return out


def quoted_numbers(cmps: dict) -> dict:
    """Every number docs/seed_studies.md quotes: ``{key: {"value", "text", "unit"}}``."""
    out = {}

    def put(key, value, unit, scale=1.0, digits=3):
        out[key] = {"value": float(value), "text": _sig(value * scale, digits), "unit": unit}

    a = cmps["robot3_nogravity"]
    an = analytic_numbers(a.model)
    put("analytic.static_torque", an["static_torque"], "N*m", digits=4)
    put("analytic.tau_electrical_us", an["tau_electrical"], "us", 1e6)
    put("analytic.emf_gain", an["emf_gain"], "N*m*s/rad")
    put("analytic.zero_torque_rate", an["zero_torque_rate"], "rad/s")
    put("analytic.saturation_rate", an["saturation_rate"], "rad/s")
    put("analytic.amplifier_start", an["amplifier_start"], "V")
    put("analytic.r_regulated", an["r_regulated"], "ohm", digits=4)
    put("analytic.r_saturated", an["r_saturated"], "ohm", digits=4)
    put("analytic.emf_constant", an["emf_constant"], "V*s/rad")
    put("analytic.static_gain_deficit_percent", an["static_gain_deficit"], "%", 100, 2)
    put("analytic.reflected_inertia", an["reflected_inertia"], "kg*m^2")
    put("analytic.reflected_damping", an["reflected_damping"], "N*m*s/rad")
    put("analytic.joint_friction_gravity_spec", analytic_numbers(cmps["robot3"].model)["joint_friction"], "N*m")
    for m in ("m1", "m3"):
        put(f"nogravity.{m}.start", _segment(a, m, 0)["start"], "N*m")
        put(f"nogravity.{m}.end1", _segment(a, m, 0)["end"], "N*m")
        put(f"nogravity.{m}.reversal", _segment(a, m, 1)["peak"], "N*m")
        put(f"nogravity.{m}.end2", _segment(a, m, 1)["end"], "N*m")
    s = a.summary
    put("nogravity.m1.end1_percent", _segment(a, "m1", 0)["end"] / _segment(a, "m1", 0)["command"], "%", 100, 2)
    put("nogravity.m1.reversal_percent", _segment(a, "m1", 1)["peak"] / _segment(a, "m1", 1)["command"], "%", 100)
    put("nogravity.tip.peak_mm", s["tip"]["difference_peak"], "mm", 1e3)
    put("nogravity.tip.travel_motor_mm", s["tip"]["travel_motor"], "mm", 1e3)
    put("nogravity.tip.travel_ideal_mm", s["tip"]["travel_ideal"], "mm", 1e3)
    put("nogravity.j1.rate_motor", s["joints"]["j1"]["rate_peak_motor"], "rad/s", digits=2)
    put("nogravity.j1.rate_ideal", s["joints"]["j1"]["rate_peak_ideal"], "rad/s")
    put("nogravity.j3.rate_motor", s["joints"]["j3"]["rate_peak_motor"], "rad/s", digits=2)
    put("nogravity.j3.rate_ideal", s["joints"]["j3"]["rate_peak_ideal"], "rad/s")
    put("nogravity.m1.current_peak_mA", s["motors"]["m1"]["limits"]["current_peak"], "mA", 1e3)
    put("nogravity.m1.amplifier_peak", s["motors"]["m1"]["limits"]["voltage_peak"], "V")

    g = cmps["robot3"].summary
    gm = cmps["robot3"].model
    zero = [0.0] * gm.tree.nv
    put("gravity.hold_j2", gm.inverse_dynamics(zero, zero, zero)[1], "N*m")
    put("gravity.tip.peak_mm", g["tip"]["difference_peak"], "mm", 1e3, 4)
    put("gravity.tip.peak_at", g["tip"]["difference_peak_at"], "s", digits=2)
    m2 = g["motors"]["m2"]
    put("gravity.m2.torque_peak", m2["torque"]["generated_peak"], "N*m")
    put("gravity.m2.torque_peak_at", m2["torque"]["generated_peak_at"], "s")
    put("gravity.m2.amplifier_peak", m2["limits"]["voltage_peak"], "V")
    put("gravity.m2.current_peak", m2["limits"]["current_peak"], "A")
    put("gravity.j2.rate_motor", g["joints"]["j2"]["rate_peak_motor"], "rad/s")
    put("gravity.j2.rate_ideal", g["joints"]["j2"]["rate_peak_ideal"], "rad/s")
    put("gravity.m2.ideal_voltage", m2["limits"]["ideal_voltage_needed_peak"], "V")
    put("gravity.m3.ideal_voltage", g["motors"]["m3"]["limits"]["ideal_voltage_needed_peak"], "V", digits=4)
    put("gravity.m1.end1", _segment(cmps["robot3"], "m1", 0)["end"], "N*m")
    put("gravity.j1.rate_motor_mrad", g["joints"]["j1"]["rate_peak_motor"], "mrad/s", 1e3, 2)

    b = cmps["robot3_bus150"].summary["motors"]["m2"]
    put("bus150.m2.torque_peak", b["torque"]["generated_peak"], "N*m")
    put("bus150.m2.current_peak", b["limits"]["current_peak"], "A")
    out["bus150.m2.saturated"] = {"value": float(b["limits"]["bus_voltage_reached"]), "text": "saturated", "unit": ""}

    an = antenna_numbers(cmps["antenna"])
    put("antenna.m2.command_peak", an["command_peak"], "N*m")
    put("antenna.m2.diff_first", an["diff_first"], "N*m")
    put("antenna.m2.diff_first_at", an["diff_first_at"], "s", digits=2)
    put("antenna.m2.diff_first_percent", an["diff_first_percent"], "%", 100, 2)
    put("antenna.m2.diff_later", an["diff_later"], "N*m")
    put("antenna.m2.diff_last", an["diff_last"], "N*m")
    put("antenna.m2.amplifier_demand", an["amplifier_demand"], "V", digits=4)
    put("antenna.m2.start_saturated_us", an["start_saturated"], "us", 1e6, 2)
    put("antenna.m2.start_saturated_closed_us", an["start_saturated_closed"], "us", 1e6)
    put("antenna.m2.start_settled_us", an["start_settled"], "us", 1e6, 2)
    put("antenna.panel2.w_peak_motor", an["w_peak_motor"], "rad/s")
    put("antenna.panel2.w_peak_ideal", an["w_peak_ideal"], "rad/s")
    put("antenna.panel2.w_last_motor", an["w_last_motor"], "rad/s")
    put("antenna.panel2.w_last_ideal", an["w_last_ideal"], "rad/s")
    put("antenna.panel2.w_rms_ratio", an["w_rms_ratio"], "")
    put("antenna.panel2.w_correlation", an["w_correlation"], "")
    put("antenna.hinge2.rate_peak_motor", an["hinge_peak_motor"], "rad/s")
    put("antenna.hinge2.rms_ratio", an["hinge_rms_ratio"], "")
    put("antenna.hinge2.q_final_motor", an["hinge_final_motor"], "rad")
    put("antenna.hinge2.q_final_ideal", an["hinge_final_ideal"], "rad")
    put("antenna.hinge2.fold_at_motor", an["fold_at_motor"], "s")
    put("antenna.hinge2.fold_at_ideal", an["fold_at_ideal"], "s")
    put("antenna.tip.final_mm", an["tip_final"], "mm", 1e3, 4)
    put("antenna.bus.rate_peak", an["bus_rate_peak"], "rad/s")
    put("antenna.emf_gain", an["emf_gain"], "N*m*s/rad")
    put("antenna.reflected_inertia", an["reflected_inertia"], "kg*m^2", digits=2)
    put("antenna.panel2_inertia", an["panel2_inertia"], "kg*m^2")
    return out


def write_all(gif: bool = True) -> list[Path]:
    """Run every study, write its figures, the numbers and (optionally) the animation."""
    from emdyn.studies.comparison import write
    from emdyn.viz.compare import write_figures

    cmps = run_studies()
    paths = []
    for key, cmp in cmps.items():
        paths += write(cmp, FIGURES / key, csv=False) + write_figures(cmp, FIGURES / key, dpi=DOC_DPI)
    # the summaries of each run are reproducible output, not documentation: drop them
    for p in [p for p in paths if p.suffix in (".json", ".txt")]:
        p.unlink()
    paths = [p for p in paths if p.exists()]
    if "antenna" in cmps:
        paths.append(startup_figure(cmps["antenna"], FIGURES / "antenna" / STARTUP_FIGURE))
    numbers = {"numbers": quoted_numbers(cmps), "studies": {k: STUDIES[k][0] for k in cmps},
               "overrides": {k: STUDIES[k][1] for k in cmps}, "options": {k: STUDIES[k][2] for k in cmps}}
    NUMBERS.write_text(json.dumps(numbers, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    paths.append(NUMBERS)
    if gif:
        from emdyn.viz.animation import animate

        for key, path in (("robot3", GIF), ("antenna", ANTENNA_GIF)):
            cmp = cmps[key]
            nq = cmp.model.tree.nq
            paths.append(animate(cmp.model, {"motor": (cmp.motor.t, cmp.motor.x[:, :nq]),
                                             "ideal": (cmp.ideal.t, cmp.ideal.x[:, :nq])},
                                 path, frames=GIF_FRAMES, dpi=GIF_DPI, title=f"{key}: motor (solid) vs ideal"))
    return paths


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-gif", action="store_true", help="skip the animation")
    args = parser.parse_args(argv)
    for p in write_all(gif=not args.no_gif):
        print(f"wrote {p.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
