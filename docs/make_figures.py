"""Regenerate the figures, the animation and the quoted numbers of docs/seed_studies.md.

    python docs/make_figures.py            # all studies: PNGs, GIF, seed_studies.json
    python docs/make_figures.py --no-gif   # skip the animation (the slow part)

Each study is one ``emdyn compare`` run (:func:`emdyn.compare.compare`); its figures go to
``docs/figures/<study>/``. Every number the document quotes is produced here by
:func:`quoted_numbers` and stored in ``docs/seed_studies.json``; tests/test_compare.py
recomputes them and checks both that file and the document's text, so the document
cannot drift from the code.

The antenna study (issue 5) joins by adding its spec to :data:`STUDIES` and its numbers
to :func:`quoted_numbers`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
FIGURES = DOCS / "figures"
NUMBERS = DOCS / "seed_studies.json"
DOC = DOCS / "seed_studies.md"
GIF = FIGURES / "robot3.gif"
GIF_FRAMES = 40
GIF_DPI = 70
DOC_DPI = 90
#: The bus voltage [V] of the saturation study: low enough that the amplifier of joint 2
#: reaches it while gravity back-drives the motor (it peaks at ~265 V on the 340 V bus).
LOW_BUS = 150.0

#: study key -> (spec, parameter overrides for both runs)
STUDIES = {
    "robot3_nogravity": ("specs/robot3_nogravity.yaml", {}),
    "robot3": ("specs/robot3.yaml", {}),
    "robot3_bus150": ("specs/robot3.yaml", {f"motors.m{k}.bus_voltage": LOW_BUS for k in (1, 2, 3)}),
}


def run_studies(keys=None) -> dict:
    """``{study: Comparison}`` for the studies of :data:`STUDIES`."""
    from emdyn.compare import compare

    return {k: compare(ROOT / STUDIES[k][0], params=STUDIES[k][1]) for k in (keys or STUDIES)}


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
    return out


def write_all(gif: bool = True) -> list[Path]:
    """Run every study, write its figures, the numbers and (optionally) the animation."""
    from emdyn.compare import write

    cmps = run_studies()
    paths = []
    for key, cmp in cmps.items():
        paths += write(cmp, FIGURES / key, figures=True, dpi=DOC_DPI)
    # the CSV and JSON of each run are reproducible output, not documentation: drop them
    for p in [p for p in paths if p.suffix in (".csv", ".json", ".txt")]:
        p.unlink()
    paths = [p for p in paths if p.exists()]
    numbers = {"numbers": quoted_numbers(cmps), "studies": {k: STUDIES[k][0] for k in cmps},
               "overrides": {k: STUDIES[k][1] for k in cmps}}
    NUMBERS.write_text(json.dumps(numbers, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    paths.append(NUMBERS)
    if gif:
        from emdyn.animate import animate

        cmp = cmps["robot3"]
        nq = cmp.model.tree.nq
        paths.append(animate(cmp.model, {"motor": (cmp.motor.t, cmp.motor.x[:, :nq]),
                                         "ideal": (cmp.ideal.t, cmp.ideal.x[:, :nq])},
                             GIF, frames=GIF_FRAMES, dpi=GIF_DPI, title="robot3: motor (solid) vs ideal"))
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
