"""matplotlib figures of results.

Importing this module changes nothing of matplotlib's configuration: matplotlib picks its
backend itself (Agg where there is no display), so a notebook keeps its inline figures.
"""

from __future__ import annotations

import matplotlib.pyplot as plt

from emdyn.files import replaced_path

#: Beyond this many joints (a flexible body's hinges), the position panel shows only the
#: motor-driven joints: a legend of 56 hinges hides the plot.
MAX_JOINT_CURVES = 8

PANELS = (
    ("joint positions", ".q", "rad or m"),
    ("motor currents", ".i", "A"),
    ("motor torques (generated, joint side)", ".torque", "N*m"),
    ("motor voltages (terminal)", ".v", "V"),
)


def default_panels(result, driven_joints=()):
    """Joint angles, currents, motor torques and terminal voltages, as present."""
    motors = {n.rsplit(".", 1)[0] for n in result.output_names if n.endswith(".vin")}
    panels = []
    for title, suffix, unit in PANELS:
        names = [n for n in result.output_names if n.endswith(suffix)
                 and (suffix == ".q" or n.rsplit(".", 1)[0] in motors)]
        if suffix == ".q" and len(names) > MAX_JOINT_CURVES and driven_joints:
            names = [n for n in names if n.rsplit(".", 1)[0] in driven_joints]
            title = "motor-driven joint positions"
        if suffix == ".torque":
            names = [n for n in names if n.rsplit(".", 1)[0] in motors]
        if names:
            units = {result.unit(n) for n in names}
            panels.append((title, names, "/".join(sorted(units)) or unit))
    return panels


def _panels_by_unit(result, names) -> list:
    """``(title, names, unit)`` per distinct unit of ``names``, in first-seen order."""
    groups: dict = {}
    for n in names:
        groups.setdefault(result.unit(n), []).append(n)
    return [(", ".join(group), group, unit or "-") for unit, group in groups.items()]


def save_figure(fig, path, dpi: int) -> None:
    """``fig`` written to ``path`` (its format by the suffix) whole or not at all: a
    failed write leaves an earlier file as it was."""
    with replaced_path(path) as temporary:
        fig.savefig(temporary, dpi=dpi)


def plot_result(result, names=None, path=None):
    """Figure of a :class:`~emdyn.sim.result.Result`: one panel per group of signals.

    Default: joint angles, motor currents, torques and terminal voltages (only the
    motor-driven joints' angles when there are too many joints to plot). ``names`` (a
    name or a list) are drawn one panel per unit, in the order they come (an angle and a
    current never share an axis). Returns the matplotlib Figure; saves it to ``path``
    if given.
    """
    if isinstance(names, str):  # one name, not its letters
        names = [names]
    panels = _panels_by_unit(result, names) if names else default_panels(result, result.driven_joints)
    cols = 2 if len(panels) > 1 else 1
    rows = (len(panels) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(6.5 * cols, 3.2 * rows), squeeze=False, sharex=True)
    for ax, (title, sig_names, unit) in zip(axes.flat, panels):
        for n in sig_names:
            ax.plot(result.t, result[n], label=n)
        ax.set_title(title)
        ax.set_ylabel(f"[{unit}]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="small")
    for ax in axes.flat[len(panels):]:
        ax.set_visible(False)
    for col in range(min(cols, len(panels))):  # each column's lowest panel in use (an odd count leaves one empty)
        ax = axes[(len(panels) - 1 - col) // cols, col]
        ax.set_xlabel("t [s]")
        ax.xaxis.set_tick_params(labelbottom=True)
    fig.suptitle(f"{result.model} ({result.mode} mode)")
    fig.tight_layout()
    if path is not None:
        save_figure(fig, path, 110)
        plt.close(fig)
    return fig
