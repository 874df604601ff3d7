"""Fixed-joint merging: bodies welded by ``fixed`` joints lumped into their parents.

A body welded to its parent moves with it, so the pair is one rigid body: its mass,
centre of mass and inertia combine exactly (parallel-axis theorem), its markers move to
the parent, and its frame's origin stays a marker of its own name. The tree then has one
link fewer to sweep per evaluation (a URDF robot carries dozens of such frames: sensors,
flanges, tool points). Bodies welded to ``world`` stay (they move with nothing), and
flexible beams' elements are never merged.

Frames: a fixed joint places the child at ``T_PC = parent_frame * child_frame^-1``; a
joint attached to a merged body is re-expressed in the body it merged into.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from emdyn.spec.schema import WORLD, Body, Frame, Marker


def welded(bodies, joints, keep=frozenset()) -> dict:
    """Bodies a spec's fixed joints weld to a parent other than ``world``.

    Returns
    -------
    dict
        child body -> (parent body, fixed joint), in joint order.
    """
    names = {b.name for b in bodies}
    return {j.child: (j.parent, j.name) for j in joints
            if j.type == "fixed" and not j.cut and j.parent != WORLD and j.child in names
            and j.child not in keep and j.parent not in keep}


def _pose(frame: Frame):
    return np.array(frame.rotation, dtype=float), np.array(frame.position, dtype=float)


def _frame(R, p) -> Frame:
    return Frame(tuple(float(v) for v in p), tuple(tuple(float(v) for v in row) for row in R))


def _compose(a, b):
    """Pose ``a * b`` of (rotation, position) pairs."""
    return a[0] @ b[0], a[0] @ b[1] + a[1]


def merge_fixed(bodies, joints, weld: dict):
    """Lump every body of ``weld`` (from :func:`welded`) into the body it is welded to.

    Returns
    -------
    (bodies, joints) : tuple, tuple
        The merged bodies (spec order, merged ones left out) and the joints with the
        welding joints left out and every other joint re-expressed on the remaining bodies.
    """
    by_body = {b.name: b for b in bodies}
    by_joint = {j.name: j for j in joints}
    pose_cache: dict = {}

    def in_host(name):
        """(host body, pose of ``name``'s frame in the host's frame)."""
        if name not in weld:
            return name, (np.eye(3), np.zeros(3))
        if name not in pose_cache:
            parent, jname = weld[name]
            j = by_joint[jname]
            Rp, pp = _pose(j.parent_frame)
            Rc, pc = _pose(j.child_frame)
            R = Rp @ Rc.T
            local = (R, pp - R @ pc)  # T_PC = parent_frame * child_frame^-1
            host, T = in_host(parent)
            pose_cache[name] = (host, _compose(T, local))
        return pose_cache[name]

    members: dict = {}
    for name in weld:
        host, T = in_host(name)
        members.setdefault(host, []).append((name, T))
    out_bodies = []
    for b in bodies:
        if b.name in weld:
            continue
        out_bodies.append(_lump(b, [(by_body[n], T) for n, T in members.get(b.name, ())]))
    out_joints = []
    for j in joints:
        if j.type == "fixed" and j.child in weld and weld[j.child][1] == j.name:
            continue
        if j.parent in weld:
            host, T = in_host(j.parent)
            j = replace(j, parent=host, parent_frame=_frame(*_compose(T, _pose(j.parent_frame))))
        if j.child in weld:  # a cut joint's child side
            host, T = in_host(j.child)
            j = replace(j, child=host, child_frame=_frame(*_compose(T, _pose(j.child_frame))))
        out_joints.append(j)
    return tuple(out_bodies), tuple(out_joints)


def _lump(host: Body, parts) -> Body:
    """``host`` with the bodies ``parts`` [(body, pose in host)] rigidly attached."""
    if not parts:
        return host
    items = [(host.mass, np.array(host.com, float), np.array(host.inertia, float))]
    markers = list(host.markers)
    for body, (R, p) in parts:
        items.append((body.mass, R @ np.array(body.com, float) + p, R @ np.array(body.inertia, float) @ R.T))
        markers += [Marker(m.name, host.name, tuple(float(v) for v in R @ np.array(m.position, float) + p))
                    for m in body.markers]
        markers.append(Marker(body.name, host.name, tuple(float(v) for v in p)))
    mass = sum(m for m, _, _ in items)
    com = sum(m * c for m, c, _ in items) / mass if mass > 0 else np.array(host.com, float)
    inertia = np.zeros((3, 3))
    for m, c, inertia_c in items:
        d = c - com
        inertia += inertia_c + m * (d @ d * np.eye(3) - np.outer(d, d))
    only_host = all(body.mass == 0 for body, _ in parts)
    return Body(host.name, float(mass), tuple(float(v) for v in com),
                tuple(tuple(float(v) for v in row) for row in inertia), host.shape, tuple(markers),
                inertia_from_shape=host.inertia_from_shape and only_host)
