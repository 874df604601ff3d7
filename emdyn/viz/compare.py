"""Figures of a motor/ideal comparison (:mod:`emdyn.studies.comparison`), after the seed's Fig. 3-7.

- ``torque.png``: commanded (ideal run) against generated (motor run) joint torque per
  motor, ``N Kb I`` (seed Fig. 3 and 6);
- ``tip_path.png``: the end-effector path of both runs in 3-D and per axis (Fig. 4);
- ``joint_rates.png``: joint rates of both runs and, on a floating base or below a
  flexible body, the absolute angular velocity of each driven joint's child body about
  the joint axis (``<body>.w_axis``, :func:`emdyn.studies.comparison.body_rates`) (Fig. 7);
- ``limits.png``: motor currents and voltages of both runs against the peak current and
  the bus voltage.

Motor run solid, ideal run dashed, throughout.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from emdyn.studies.comparison import needed_voltage
from emdyn.viz.results import save_figure

FIGURES = {"torque": "torque.png", "tip": "tip_path.png", "rates": "joint_rates.png", "limits": "limits.png"}
DEFAULT_DPI = 110
MOTOR_STYLE = {"color": "C0", "lw": 1.6, "label": "motor model"}
IDEAL_STYLE = {"color": "C3", "lw": 1.4, "ls": "--", "label": "ideal torque"}
LIMIT_STYLE = {"color": "0.35", "lw": 0.9, "ls": ":"}
#: Limits farther than this many times the plotted data are named, not drawn (a 32 A
#: line would flatten a 6 mA current to nothing).
LIMIT_DRAW_FACTOR = 5.0


def _title(cmp) -> str:
    short = {k.removeprefix("motors."): v for k, v in cmp.params.items()}
    extra = (", " + ", ".join(f"{k} = {v:g}" for k, v in short.items())) if short else ""
    return f"{cmp.model.name}: motor model vs ideal torque{extra}"


def _grid(n, width=4.6, height=3.0):
    cols = min(n, 3)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(width * cols, height * rows), squeeze=False, sharex=True)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    return fig, list(axes.flat[:n])


def _finish(fig, axes, title, path, dpi):
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.set_xlabel("t [s]")
    axes[0].legend(fontsize="small")
    fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path, dpi)
    plt.close(fig)
    return Path(path)


def torque_figure(cmp, path, dpi=DEFAULT_DPI):
    """Requested against generated joint torque, one panel per motor (seed Fig. 3, 6)."""
    motors = cmp.model.spec.motors
    fig, axes = _grid(len(motors))
    for ax, m in zip(axes, motors):
        ax.plot(cmp.motor.t, cmp.motor[f"{m.name}.torque"], **{**MOTOR_STYLE,
                                                               "label": "generated N Kb I (motor model)"})
        ax.plot(cmp.ideal.t, cmp.ideal[f"{m.name}.torque"], **{**IDEAL_STYLE, "label": "requested (ideal torque)"})
        ax.set_title(f"{m.name} on {m.joint}")
        unit = cmp.motor.unit(f"{m.name}.torque")
        ax.set_ylabel(f"joint {'force' if unit == 'N' else 'torque'} [{unit.replace('*', ' ')}]")
    return _finish(fig, axes, _title(cmp), path, dpi)


def tip_figure(cmp, path, dpi=DEFAULT_DPI):
    """End-effector path of both runs in 3-D, and x, y, z against time (seed Fig. 4)."""
    from emdyn.studies.comparison import end_effector

    tip = end_effector(cmp.model)
    fig = plt.figure(figsize=(12, 6.2))
    if tip is None:
        fig.text(0.5, 0.5, "no marker in this spec", ha="center")
        save_figure(fig, path, dpi)
        plt.close(fig)
        return Path(path)
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    for res, style in ((cmp.motor, MOTOR_STYLE), (cmp.ideal, IDEAL_STYLE)):
        xyz = [res[f"{tip}.{c}"] for c in "xyz"]
        ax3.plot(*xyz, **style)
        ax3.scatter(*[v[-1:] for v in xyz], color=style["color"], s=18)
    p0 = [cmp.motor[f"{tip}.{c}"][0] for c in "xyz"]
    ax3.scatter(*p0, color="k", s=25, label="start")
    ax3.set_xlabel("x [m]")
    ax3.set_ylabel("y [m]")
    ax3.set_zlabel("z [m]")
    ax3.set_title(f"'{tip}' path (dots: end)")
    ax3.legend(fontsize="small")
    axes = []
    for k, c in enumerate("xyz"):
        ax = fig.add_subplot(3, 2, 2 * k + 2, sharex=axes[0] if axes else None)
        ax.plot(cmp.motor.t, cmp.motor[f"{tip}.{c}"], **MOTOR_STYLE)
        ax.plot(cmp.ideal.t, cmp.ideal[f"{tip}.{c}"], **IDEAL_STYLE)
        ax.set_ylabel(f"{tip}.{c} [m]")
        ax.grid(True, alpha=0.3)
        axes.append(ax)
    axes[0].legend(fontsize="small")
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(_title(cmp))
    fig.tight_layout()
    save_figure(fig, path, dpi)
    plt.close(fig)
    return Path(path)


def rates_figure(cmp, path, dpi=DEFAULT_DPI):
    """Joint rates of both runs, one panel per one-DOF joint of the spec as written, then
    one per derived absolute body rate (seed Fig. 7)."""
    joints = list(cmp.summary["joints"])
    bodies = list(cmp.summary.get("bodies", {}))
    fig, axes = _grid(max(len(joints) + len(bodies), 1))
    for ax, j in zip(axes, joints):
        ax.plot(cmp.motor.t, cmp.motor[f"{j}.qd"], **MOTOR_STYLE)
        ax.plot(cmp.ideal.t, cmp.ideal[f"{j}.qd"], **IDEAL_STYLE)
        ax.set_title(f"{j} (relative)" if bodies else j)
        ax.set_ylabel(f"{j}.qd [{cmp.motor.unit(f'{j}.qd')}]")
    for ax, b in zip(axes[len(joints):], bodies):
        ax.plot(cmp.motor.t, cmp.signal("motor", b), **MOTOR_STYLE)
        ax.plot(cmp.ideal.t, cmp.signal("ideal", b), **IDEAL_STYLE)
        ax.set_title(f"{b.split('.')[0]}: absolute, about the joint axis")
        ax.set_ylabel(f"{b} [rad/s]")
    return _finish(fig, axes, _title(cmp), path, dpi)


def _limit_lines(ax, limit, data, unit):
    """Draw +-limit if it is within reach of the data, else name it in the title."""
    reach = float(np.max(np.abs(np.concatenate(data)))) if data else 0.0
    if reach > 0 and limit > LIMIT_DRAW_FACTOR * reach:
        ax.set_title(ax.get_title() + f"\n(limit {limit:.4g} {unit} = {limit / reach:.3g}x the peak, off scale)",
                     fontsize="small")
        return
    for s in (1, -1):
        ax.axhline(s * limit, **LIMIT_STYLE, label=f"limit +-{limit:.4g} {unit}" if s > 0 else None)


def limits_figure(cmp, path, dpi=DEFAULT_DPI):
    """Currents (top row) and voltages (bottom row) of each motor against its limits."""
    motors = cmp.model.spec.motors
    fig, axes = plt.subplots(2, len(motors), figsize=(4.6 * len(motors), 6.2), squeeze=False, sharex=True)
    for k, m in enumerate(motors):
        lim = cmp.summary["motors"][m.name]["limits"]
        ax = axes[0, k]
        ax.plot(cmp.motor.t, cmp.motor[f"{m.name}.i"], **MOTOR_STYLE)
        ax.plot(cmp.ideal.t, cmp.ideal[f"{m.name}.i"], **{**IDEAL_STYLE, "label": "ideal: commanded current"})
        ax.set_title(f"{m.name} current")
        ax.set_ylabel("[A]")
        _limit_lines(ax, lim["peak_current_limit"], [cmp.motor[f"{m.name}.i"], cmp.ideal[f"{m.name}.i"]], "A")
        ax = axes[1, k]
        vsig = lim["voltage_signal"]
        ax.plot(cmp.motor.t, cmp.motor[f"{m.name}.v"], **{**MOTOR_STYLE, "label": "motor model: terminal"})
        if vsig != f"{m.name}.v":
            ax.plot(cmp.motor.t, cmp.motor[vsig], color="C2", lw=1.2, label="motor model: amplifier output")
        needed = needed_voltage(cmp.model, cmp.ideal, m.name, cmp.params)
        what = "amplifier output" if vsig != f"{m.name}.v" else "terminal voltage"
        ax.plot(cmp.ideal.t, needed, **{**IDEAL_STYLE, "label": f"ideal: {what} needed"})
        ax.set_title(f"{m.name} voltage")
        ax.set_ylabel("[V]")
        data = [cmp.motor[f"{m.name}.v"], cmp.motor[vsig], needed]
        _limit_lines(ax, lim["bus_voltage"], data, "V")
    flat = list(axes.flat)
    for ax in flat:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="x-small")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(_title(cmp))
    fig.tight_layout()
    save_figure(fig, path, dpi)
    plt.close(fig)
    return Path(path)


def write_figures(cmp, out_dir, dpi=None) -> list[Path]:
    """All four figures into ``out_dir``; returns their paths."""
    dpi = dpi or DEFAULT_DPI
    out = Path(out_dir)
    return [torque_figure(cmp, out / FIGURES["torque"], dpi), tip_figure(cmp, out / FIGURES["tip"], dpi),
            rates_figure(cmp, out / FIGURES["rates"], dpi), limits_figure(cmp, out / FIGURES["limits"], dpi)]
