"""Animate a Result: every body drawn as its shape, markers as dots (seed Fig. 1b, 5a).

World poses come from the model's own kinematics: :func:`body_pose_function` runs
:func:`emdyn.mechanics.dynamics.forward_sweep` on CasADi symbols of ``q`` and of the
links' geometric parameters and returns each body's rotation and origin; it is evaluated
numerically per frame. The shapes (``Body.shape``: box, cylinder, sphere, rod with size,
axis and centre in the body frame) become polygons in world coordinates.

Any result with joint positions works: a :class:`~emdyn.sim.result.Result`, the CSV or
``.npz`` of ``emdyn simulate --out``, or the CSV of ``emdyn compare`` (columns
``motor.<name>`` and ``ideal.<name>``; both runs can be drawn together, the ideal one
translucent).

Writers, by the file's suffix: GIF through matplotlib's PillowWriter (needs pillow), MP4
through its FFMpegWriter (needs ffmpeg on the path). Another suffix or a missing writer is
an :class:`~emdyn.errors.EmdynError` saying so, never a file in another format.
"""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import matplotlib.pyplot as plt
import numpy as np

from emdyn.errors import EmdynError
from emdyn.files import replaced_path
from emdyn.viz.options import FORMATS, UP_CHOICES, WORLD_AXES

DEFAULT_FPS = 20
DEFAULT_FRAMES = 60
DEFAULT_DPI = 80
#: Facets of a cylinder's side and of a sphere's latitude/longitude grid.
CYLINDER_FACETS = 16
SPHERE_FACETS = 8
#: Size of the markers' dots as a fraction of the scene's span (scaled to a scatter
#: size of at least 8 points^2 in :func:`animate`).
DOT_FRACTION = 0.02
RUN_STYLES = {"motor": {"face": "C0", "alpha": 0.85, "edge": "k"},
              "ideal": {"face": "C3", "alpha": 0.25, "edge": "C3"},
              "": {"face": "C0", "alpha": 0.85, "edge": "k"}}


def body_pose_function(model):
    """CasADi Function ``(q, p_links) -> [R_0, o_0, R_1, o_1, ...]`` (body -> world
    rotation and body origin [m] per link, in tree order) and the names of ``p_links``
    in ``model.parameters``.

    Built from ``model.tree`` with the recursive forward sweep (seed Eq. 1), with zero
    rates and accelerations: only poses are used.
    """
    from emdyn.mechanics import dynamics as dyn
    from emdyn.model.parameters import ParameterBuilder

    tree = model.tree
    params = ParameterBuilder()
    links = dyn.declare_link_parameters(tree, params)
    table, p = params.freeze()
    q = ca.SX.sym("q", tree.nq)
    zero_v = ca.SX.zeros(tree.nv)
    states = dyn.forward_sweep(tree, links, q, zero_v, zero_v, ca.DM.zeros(3, 1))
    outs = [m for st in states for m in (st.R, st.p)]
    return ca.Function("body_poses", [q, p], outs), table.names


class PoseEvaluator:
    """World poses of every body of ``model`` at numeric ``q`` (nominal geometry, or
    the parameter overrides ``params``)."""

    def __init__(self, model, params=None):
        self.model = model
        self._fn, names = body_pose_function(model)
        full = model.parameter_vector(params)
        self._p = np.array([full[model.parameters.index(n)] for n in names])

    def __call__(self, q) -> list[tuple[np.ndarray, np.ndarray]]:
        res = self._fn(np.asarray(q, dtype=float), self._p)
        res = res if isinstance(res, (list, tuple)) else [res]
        return [(np.array(res[2 * k]), np.array(res[2 * k + 1]).ravel()) for k in range(len(res) // 2)]


def shape_faces(shape) -> list[np.ndarray]:
    """Polygons (arrays of points, body frame [m]) outlining a Shape; a rod is one
    degenerate polygon (its two ends)."""
    c = np.asarray(shape.center, dtype=float)
    if shape.kind == "box":
        h = np.asarray(shape.size, dtype=float) / 2
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
        quads = ((0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5))
        return [corners[list(f)] + c for f in quads]
    if shape.kind in ("cylinder", "rod"):
        radius, length = (shape.size if shape.kind == "cylinder" else (0.0, shape.size[0]))
        a = shape.axis
        u, v = [k for k in range(3) if k != a]
        ang = np.linspace(0, 2 * np.pi, CYLINDER_FACETS + 1)
        ring = np.zeros((len(ang), 3))
        ring[:, u], ring[:, v] = radius * np.cos(ang), radius * np.sin(ang)
        lo, hi = ring.copy(), ring.copy()
        lo[:, a], hi[:, a] = -length / 2, length / 2
        if shape.kind == "rod":
            return [np.array([lo[0], hi[0]]) + c]
        sides = [np.array([lo[k], lo[k + 1], hi[k + 1], hi[k]]) + c for k in range(CYLINDER_FACETS)]
        return sides + [lo[:-1] + c, hi[:-1] + c]
    if shape.kind == "sphere":
        (r,) = shape.size
        th = np.linspace(0, np.pi, SPHERE_FACETS + 1)
        ph = np.linspace(0, 2 * np.pi, 2 * SPHERE_FACETS + 1)
        pt = lambda i, j: c + r * np.array([np.sin(th[i]) * np.cos(ph[j]), np.sin(th[i]) * np.sin(ph[j]),
                                             np.cos(th[i])])
        return [np.array([pt(i, j), pt(i + 1, j), pt(i + 1, j + 1), pt(i, j + 1)])
                for i in range(SPHERE_FACETS) for j in range(2 * SPHERE_FACETS)]
    raise ValueError(f"cannot draw a shape of kind '{shape.kind}'")


def joint_positions_from_result(model, result, run: str = "") -> tuple[np.ndarray, np.ndarray]:
    """``(t, q)`` from a Result, or from a mapping of columns (a CSV or ``.npz`` read by
    :func:`read_result`); ``run`` selects the prefixed columns of a comparison CSV."""
    names = model.state_names[:model.tree.nq]
    pre = f"{run}." if run else ""
    if hasattr(result, "state_names") and not run:
        return np.asarray(result.t), np.column_stack([result[n] for n in names]) if names \
            else np.zeros((len(result.t), 0))
    missing = [pre + n for n in names if pre + n not in result]
    if missing:
        raise EmdynError(f"the result has no column {missing[0]}" + (
            " (a comparison CSV? choose --run motor or ideal)" if not run and f"motor.{names[0]}" in result else ""))
    t = np.asarray(result["t"])
    return t, np.column_stack([np.asarray(result[pre + n]) for n in names]) if names else np.zeros((len(t), 0))


def read_result(path) -> dict:
    """A result file as {column: array}: an ``.npz`` of ``Result.to_npz`` (``emdyn simulate
    --out r.npz``), else a CSV (:func:`read_csv`)."""
    path = Path(path)
    if path.suffix.lower() != ".npz":
        return read_csv(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            t, y, names = data["t"], data["y"], [str(n) for n in data["output_names"]]
    except (OSError, ValueError, KeyError) as exc:  # not an npz, or not Result.to_npz's
        raise EmdynError(f"{path}: not an emdyn result .npz (Result.to_npz): {exc}") from None
    if y.shape != (len(t), len(names)):
        raise EmdynError(f"{path}: outputs of shape {y.shape} for {len(t)} times and {len(names)} names")
    return {"t": t, **{n: y[:, k] for k, n in enumerate(names)}}


def read_csv(path) -> dict:
    """A result CSV (``emdyn simulate --out``, ``Result.to_csv``, ``emdyn compare``) as
    {column: array}."""
    path = Path(path)
    with open(path, encoding="utf-8") as fh:
        header = fh.readline().strip().split(",")
    if header[0] != "t":
        raise EmdynError(f"{path}: not an emdyn result CSV (first column is '{header[0]}', expected 't')")
    with open(path, encoding="utf-8") as fh:
        if not any(line.strip() for line in fh.readlines()[1:]):
            raise EmdynError(f"{path}: the CSV has a header but no rows: nothing to animate")
    try:
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except ValueError as exc:  # a cell that is no number, a short row
        raise EmdynError(f"{path}: not a table of numbers under its header: {exc}") from None
    if data.shape[1] != len(header):
        raise EmdynError(f"{path}: {data.shape[1]} values per row under a header of {len(header)} columns")
    return {n: data[:, k] for k, n in enumerate(header)}


def _display(points, up: str) -> np.ndarray:
    """World -> display coordinates: a rotation that puts world direction ``up`` (``"y"``,
    or ``"-y"`` for gravity along +y) on the display's vertical axis: a cyclic permutation
    of the axes, then for a negative direction a half turn about the display's second axis
    (both keep handedness)."""
    k = WORLD_AXES.index(up.lstrip("-"))
    out = np.asarray(points)[..., [(k + 1) % 3, (k + 2) % 3, k]]
    if up.startswith("-"):
        out = out * np.array([-1.0, 1.0, -1.0])
    return out


def _display_box(mid, span: float, up: str) -> tuple:
    """``(lower, upper)`` display corners of the world cube of side ``span`` around ``mid``
    (a negative ``up`` flips two display axes, so the corners are sorted)."""
    a, b = _display(np.asarray(mid) - span / 2, up), _display(np.asarray(mid) + span / 2, up)
    return np.minimum(a, b), np.maximum(a, b)


def _display_labels(up: str) -> list:
    """The world direction along each display axis, as :func:`_display` maps them."""
    k = WORLD_AXES.index(up.lstrip("-"))
    names = [WORLD_AXES[(k + 1) % 3], WORLD_AXES[(k + 2) % 3], WORLD_AXES[k]]
    if up.startswith("-"):
        names[0], names[2] = "-" + names[0], "-" + names[2]
    return names


def default_up(model) -> str:
    """The world direction opposite to gravity (its largest component), else ``z``."""
    g = np.asarray(model.spec.gravity, dtype=float)
    if not np.any(g):
        return "z"
    k = int(np.argmax(np.abs(g)))
    return WORLD_AXES[k] if g[k] < 0 else "-" + WORLD_AXES[k]


def pick_writer(out: Path, fps: int):
    """``(writer, path)``: PillowWriter for ``.gif``, FFMpegWriter for ``.mp4``; an
    unknown suffix or a missing writer is an error (never another file than asked for)."""
    from matplotlib import animation

    suffix = out.suffix.lower()
    if suffix not in FORMATS:
        raise EmdynError(f"cannot write an animation as '{out}': the file name must end in "
                         f"{' or '.join(FORMATS)}")
    if suffix == ".mp4":
        if not animation.FFMpegWriter.isAvailable():
            raise EmdynError(f"cannot write '{out}': MP4 needs ffmpeg on the path; install it, or write a .gif")
        return animation.FFMpegWriter(fps=fps), out
    try:
        import PIL  # noqa: F401
    except ImportError:
        raise EmdynError(f"cannot write '{out}': GIF needs pillow (`pip install pillow`)") from None
    return animation.PillowWriter(fps=fps), out


def animate(model, runs: dict, out, *, fps: int = DEFAULT_FPS, frames: int = DEFAULT_FRAMES,
            up: str | None = None, dpi: int = DEFAULT_DPI, params=None, title: str | None = None) -> Path:
    """Write an animation of one or more runs of ``model``.

    Parameters
    ----------
    model : emdyn.Model
    runs : dict
        ``{label: (t, q)}`` with ``q`` of shape (len(t), nq); label ``"motor"``,
        ``"ideal"`` or ``""`` chooses the style (the ideal run is translucent).
    out : path
        ``.gif`` (pillow) or ``.mp4`` (ffmpeg).
    frames : int
        Frames, evenly spaced in time over the shortest run.
    up : {"x", "y", "z", "-x", "-y", "-z"}, optional
        World direction drawn vertical; default against gravity.

    Returns
    -------
    Path written.
    """
    from matplotlib import animation
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    up = up or default_up(model)
    if up not in UP_CHOICES:
        raise ValueError(f"up must be one of {', '.join(UP_CHOICES)}, got {up!r}")
    poses = PoseEvaluator(model, params)
    t_end = min(float(t[-1]) for t, _ in runs.values())
    t_frames = np.linspace(0.0, t_end, max(int(frames), 2))
    bodies = [lk.body for lk in model.tree.links]
    faces = [shape_faces(b.shape) if b.shape is not None else [] for b in bodies]
    markers = [[np.asarray(m.position, dtype=float) for m in b.markers] for b in bodies]

    def q_at(t, q, tf):
        return np.array([np.interp(tf, t, q[:, k]) for k in range(q.shape[1])])

    scenes = []  # per frame, per run: (polygons, marker points, skeleton points)
    for tf in t_frames:
        frame = {}
        for label, (t, q) in runs.items():
            ps = poses(q_at(t, q, tf))
            polys = [[R @ f.T + o[:, None] for f in fs] for (R, o), fs in zip(ps, faces)]
            polys = [p.T for group in polys for p in group]
            marks = [R @ m + o for (R, o), ms in zip(ps, markers) for m in ms]
            skeleton = [np.zeros(3)] + [o for _, o in ps]
            frame[label] = (polys, marks, skeleton)
        scenes.append(frame)
    everything = np.vstack([np.vstack(polys + marks + skel) for fr in scenes for polys, marks, skel in fr.values()])
    lo, hi = everything.min(axis=0), everything.max(axis=0)
    span = max(float(np.max(hi - lo)), 1e-3)
    mid = (lo + hi) / 2
    dlo, dhi = _display_box(mid, span, up)
    dot = DOT_FRACTION * span

    fig = plt.figure(figsize=(6, 6))
    ax = fig.add_subplot(projection="3d")
    labels = [_display_labels(up)]

    def draw(k):
        ax.cla()
        ax.set_xlim(dlo[0], dhi[0])
        ax.set_ylim(dlo[1], dhi[1])
        ax.set_zlim(dlo[2], dhi[2])
        ax.set_box_aspect((1, 1, 1))
        ax.set_xlabel(f"{labels[0][0]} [m]")
        ax.set_ylabel(f"{labels[0][1]} [m]")
        ax.set_zlabel(f"{labels[0][2]} [m]")
        for label, (polys, marks, skel) in scenes[k].items():
            style = RUN_STYLES.get(label, RUN_STYLES[""])
            solid = [p for p in polys if len(p) > 2]
            if solid:
                ax.add_collection3d(Poly3DCollection([_display(p, up) for p in solid], facecolors=style["face"],
                                                     edgecolors=style["edge"], linewidths=0.3, alpha=style["alpha"]))
            for p in polys:
                if len(p) == 2:
                    d = _display(p, up)
                    ax.plot(d[:, 0], d[:, 1], d[:, 2], color=style["face"], lw=3, alpha=style["alpha"])
            sk = _display(np.array(skel), up)
            ax.plot(sk[:, 0], sk[:, 1], sk[:, 2], color=style["edge"], lw=0.8, alpha=style["alpha"],
                    label=label or None)
            if marks:
                mk = _display(np.array(marks), up)
                ax.scatter(mk[:, 0], mk[:, 1], mk[:, 2], color="k", s=max(dot * 400, 8))
        if any(runs):
            ax.legend(loc="upper left", fontsize="small")
        ax.set_title(f"{title or model.name}   t = {t_frames[k]:.2f} s")

    writer, path = pick_writer(Path(out), fps)
    anim = animation.FuncAnimation(fig, draw, frames=len(t_frames))
    path.parent.mkdir(parents=True, exist_ok=True)
    with replaced_path(path) as temporary:  # a failed or interrupted write keeps an earlier file
        anim.save(str(temporary), writer=writer, dpi=dpi)
    plt.close(fig)
    return path
