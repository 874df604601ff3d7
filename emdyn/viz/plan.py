"""Figure of an optimal-input plan: voltages, currents, torques and motion against bounds.

Optimizer values at the collocation points are markers; the C re-simulation of the same
inputs (when a verification is given) is drawn as lines; limits are dashed.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from emdyn.viz.results import save_figure

#: A limit more than this many times the signals' largest value is named, not drawn.
OFF_SCALE = 4.0
#: (title, signal suffix, unit, bound kind) of each panel.
PANELS = (
    ("driver input V_in", ".vin", "V", "vin"),
    ("terminal voltage", ".v", "V", "terminal_voltage"),
    ("motor current", ".i", "A", "current"),
    ("generated torque (joint side)", ".torque", "N*m", None),
    ("joint position", ".q", "rad", "joints"),
    ("joint rate", ".qd", "rad/s", None),
)


def plot_plan(plan, verification=None, path=None):
    """Six panels over time; returns the matplotlib Figure (saved to ``path`` if given)."""
    task, model = plan.task, plan.model
    motors = [m.name for m in model.spec.motors]
    joints = [lk.joint.name for lk in model.tree.links if lk.nq == 1]
    fig, axes = plt.subplots(3, 2, figsize=(12, 9), sharex=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    sim = verification.fine if verification is not None else None
    for ax, (title, suffix, unit, bound) in zip(axes.flat, PANELS):
        owners = joints if suffix in (".q", ".qd") else motors
        for k, owner in enumerate(owners):
            name = owner + suffix
            if name not in model.output_names:
                continue
            c = colors[k % len(colors)]
            if suffix == ".vin" and owner in plan.inputs:
                ax.plot(plan.input_times, plan.inputs[owner], "o", ms=2.5, color=c, label=f"{name} (optimizer)")
            else:
                ax.plot(*plan.series(name), "o", ms=2.5, color=c, label=f"{name} (optimizer)")
            if sim is not None:
                ax.plot(sim.t, sim[name], "-", lw=1.0, color=c, label=f"{name} (C simulation)")
            _draw_bound(ax, task, bound, owner, c, plan.T)
        if suffix == ".q":
            for k, j in enumerate(joints):
                if j in task.final_q:
                    ax.plot([plan.T], [task.final_q[j]], "x", ms=9, color=colors[k % len(colors)])
        ax.set_title(title)
        ax.set_ylabel(f"[{unit}]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="x-small", ncol=2)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    head = f"{task.name}: {plan.report.status}, objective {plan.report.objective:.4g}, T = {plan.T:.4g} s"
    if verification is not None:
        head += f"; re-simulation error {verification.position_error:.2g} rad"
    fig.suptitle(head + "  (dashed: limits)")
    fig.tight_layout()
    if path is not None:
        save_figure(fig, path, 110)
        plt.close(fig)
    return fig


def _draw_bound(ax, task, bound, owner, color, T):
    if bound is None:
        return
    b = task.bounds
    if bound == "joints":
        lo_hi = b.joints.get(owner)
        if lo_hi is None:
            return
        lines = lo_hi
    else:
        lim = getattr(b, bound).get(owner)
        if lim is None or (bound == "vin" and owner not in task.free_inputs):
            return
        lines = (-lim, lim)
    lo, hi = ax.dataLim.y0, ax.dataLim.y1
    span = max(abs(lo), abs(hi)) if np.isfinite(lo) and np.isfinite(hi) else 0.0
    if span and max(abs(v) for v in lines) > OFF_SCALE * span:
        # a limit far outside the signals would flatten them: name it instead of drawing it
        text = f"{owner} limit [{lines[0]:.4g}, {lines[1]:.4g}]"
        ax.text(0.99, 0.97 - 0.07 * len(ax.texts), text, transform=ax.transAxes, ha="right", va="top",
                fontsize="x-small", color=color)
        return
    for v in lines:
        ax.plot([0, T], [v, v], "--", lw=0.8, color=color, alpha=0.7)
