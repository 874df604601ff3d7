"""Figure of mode shapes: joint-coordinate bars and the markers' displacement.

Each column is one mode (rigid-body modes skipped unless nothing else is left): on top
the real part of the shape in the position coordinates (largest = 1); below, when the
spec has markers, the markers at the operating point and at ``q_op (+) +-s * shape``
(:meth:`emdyn.analysis.linear.LinearModel.retract`, loops re-assembled), drawn in the two
world axes the markers spread over most. ``s`` makes the largest marker displacement
``DISPLAY_FRACTION`` of the mechanism's size, so the picture shows a shape, not a
physical amplitude.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from emdyn.analysis.modal import format_zeta
from emdyn.viz.results import save_figure

#: Largest drawn marker displacement as a fraction of the markers' extent.
DISPLAY_FRACTION = 0.15
#: Step [rad or m per unit shape] used to measure the markers' sensitivity to a shape.
PROBE_STEP = 1e-6
DEFAULT_COUNT = 4
#: Markers whose largest sensitivity to a shape is below this fraction of their extent
#: [per rad or m of shape] do not move in it: drawn at the operating point.
STILL_MARKERS = 1e-6
#: Position coordinates named on the bar axis at most (the largest ones beyond that).
MAX_LABELS = 12


def _markers_at(model, lm, dz):
    x = lm.retract(dz)
    nq, nv = model.tree.nq, model.tree.nv
    q = x[:nq]
    if model.has_loops:
        from emdyn.errors import AssemblyError

        try:
            q, _ = model.assemble(q, x[nq:nq + nv])
        except AssemblyError:
            pass  # a drawn amplitude beyond the loop's reach: keep the first-order shape
    fk = model.forward_kinematics(q)
    return np.array([fk[k] for k in sorted(fk)]) if fk else np.zeros((0, 3))


def plot_mode_shapes(modal, model, path=None, n=DEFAULT_COUNT):
    """Draw the first ``n`` non-rigid modes' shapes of ``modal`` (a ModalResult).

    Returns the matplotlib Figure; saves it to ``path`` if given.
    """
    lm = modal.linear_model
    # (numbers by position: two identical modes compare equal, and Mode's == is elementwise)
    numbered = list(enumerate(modal.modes, start=1))
    shown = [(k, m) for k, m in numbered if m.kind != "rigid-body"][:n] or numbered[:n]
    pos = list(lm.position_indices)
    has_markers = bool(model.forward_kinematics(lm.x_op[:model.tree.nq]))
    rows = 2 if has_markers else 1
    fig, axes = plt.subplots(rows, max(len(shown), 1), figsize=(3.6 * max(len(shown), 1), 3.2 * rows),
                             squeeze=False)
    base = _markers_at(model, lm, np.zeros(lm.n_states)) if has_markers else None
    names = sorted(model.forward_kinematics(lm.x_op[:model.tree.nq]))
    if has_markers:
        # the world origin counts as a point of the mechanism (a single marker has no spread)
        cloud = np.vstack([base, np.zeros(3)])
        spread = cloud.max(axis=0) - cloud.min(axis=0)
        extent = max(float(np.max(spread)), 1e-3)
    for c, (number, mode) in enumerate(shown):
        shape = np.real(mode.shape)
        ax = axes[0, c]
        ax.bar(range(len(pos)), shape, color="tab:blue")
        # many coordinates (a flexible body): label only the largest entries
        ticks = range(len(pos)) if len(pos) <= MAX_LABELS else np.sort(np.argsort(-np.abs(shape))[:MAX_LABELS])
        ax.set_xticks(list(ticks))
        ax.set_xticklabels([modal.position_names[k] for k in ticks], rotation=60, fontsize=7, ha="right")
        ax.axhline(0, color="k", lw=0.5)
        kind = "" if mode.oscillatory else "r"  # a real eigenvalue: f is its corner frequency, as in the table
        label = (f"{mode.frequency:.4g} Hz{kind}, zeta {format_zeta(mode.damping_ratio)}"
                 if mode.kind != "rigid-body" else "0 Hz")
        ax.set_title(f"mode {number}: {label}\n{mode.kind}", fontsize=9)
        if not has_markers:
            continue
        dz = np.zeros(lm.n_states)
        dz[pos] = shape
        probe = (_markers_at(model, lm, PROBE_STEP * dz) - base) / PROBE_STEP
        size = float(np.max(np.linalg.norm(probe, axis=1)))
        # a sensitivity of rounding size is no motion: scaled up to the display size it
        # would draw poses far off the mechanism, with the loop unassembled
        # (benchmarks/README.md, "Design measurements: Still markers")
        s = DISPLAY_FRACTION * extent / size if size > STILL_MARKERS * extent else 0.0
        # the two axes the shape moves the markers along most (ties: the spread)
        motion = np.abs(probe).sum(axis=0) / max(size, 1e-300)
        axes_2d = np.sort(np.argsort(-(motion + 1e-3 * spread / extent))[:2])
        ax = axes[1, c]
        i, j = axes_2d
        for sign, colour in ((1, "tab:red"), (-1, "tab:green")):
            moved = _markers_at(model, lm, sign * s * dz)
            for b, mv in zip(base, moved):
                ax.plot([b[i], mv[i]], [b[j], mv[j]], "-", color=colour, lw=1)
            ax.plot(moved[:, i], moved[:, j], "o", color=colour, ms=4, label=f"{'+' if sign > 0 else '-'}shape")
        ax.plot(base[:, i], base[:, j], "o", color="0.4", ms=4, label="operating point")
        for name, b in zip(names, base):
            ax.annotate(name, (b[i], b[j]), fontsize=6, textcoords="offset points", xytext=(3, 3))
        ax.set_xlabel("xyz"[axes_2d[0]] + " [m]")
        ax.set_ylabel("xyz"[axes_2d[1]] + " [m]")
        if s == 0.0:  # nothing to draw moving: say so, around the markers
            ax.text(0.5, 0.9, "no marker moves in this mode", transform=ax.transAxes, ha="center", fontsize=7)
            for set_lim, k in ((ax.set_xlim, i), (ax.set_ylim, j)):
                set_lim(base[:, k].min() - 0.5 * extent, base[:, k].max() + 0.5 * extent)
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(fontsize=6)
    # one column is 3.6 in wide: the title then takes two lines
    sep = "\n" if len(shown) < 2 else " "
    fig.suptitle(f"{model.name}: mode shapes{sep}(markers drawn at +-{DISPLAY_FRACTION:.0%} of their extent)",
                 fontsize=10)
    fig.tight_layout()
    if path is not None:
        save_figure(fig, path, 110)
        plt.close(fig)
    return fig
