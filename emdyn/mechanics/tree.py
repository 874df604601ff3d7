"""The kinematic tree of a spec: body order, parent links and coordinate slices.

Plain numeric data derived from :class:`~emdyn.spec.schema.Spec`; no symbols. Bodies are
ordered parents-first so one forward and one backward sweep visit each once (the
recursive structure of the seed's Eq. 1-4).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from emdyn.spec.schema import JOINT_NQ, JOINT_NV, WORLD


@dataclass(frozen=True)
class TreeLink:
    """One body and the joint to its parent.

    Attributes
    ----------
    body, joint : spec Body, Joint
    parent : int
        Index of the parent link in :attr:`KinematicTree.links`, -1 for world.
    q_index, v_index : int
        Start of this joint's coordinates in q and v (-1 when it has none).
    nq, nv : int
        Sizes (0 for fixed, locked and mimic joints).
    mimic : tuple or None
        A mimic joint's coupling ``(q_index, v_index, multiplier, offset)``: its position
        is ``multiplier * q[q_index] + offset`` and its rate ``multiplier * v[v_index]``.
    """

    body: object
    joint: object
    parent: int
    q_index: int
    v_index: int
    nq: int
    nv: int
    mimic: tuple | None = None


@dataclass(frozen=True)
class KinematicTree:
    links: tuple
    nq: int
    nv: int

    def link_of_joint(self, name: str) -> TreeLink:
        return next(lk for lk in self.links if lk.joint.name == name)


def build_tree(spec) -> KinematicTree:
    """Order bodies parents-first and assign coordinate slices.

    Joints keep spec order among siblings, so coordinates appear in the order a user wrote
    the joints whenever the tree allows it.
    """
    joint_of = {j.child: j for j in spec.tree_joints}
    order: list = []
    placed = {WORLD}
    pending = list(spec.tree_joints)
    while pending:
        progressed = False
        for j in list(pending):
            if j.parent in placed:
                order.append(j)
                placed.add(j.child)
                pending.remove(j)
                progressed = True
        if not progressed:  # validation guarantees a tree; this guards internal misuse
            raise ValueError("joints do not form a tree rooted at world")
    index = {}
    links = []
    qi = vi = 0
    for j in order:
        active = not j.locked and j.type != "fixed" and j.mimic is None
        nq, nv = (JOINT_NQ[j.type], JOINT_NV[j.type]) if active else (0, 0)
        links.append(TreeLink(spec.body(j.child), j, index.get(j.parent, -1),
                              qi if nq else -1, vi if nv else -1, nq, nv))
        index[j.child] = len(links) - 1
        qi += nq
        vi += nv
    by_joint = {lk.joint.name: lk for lk in links}
    for i, lk in enumerate(links):  # a mimic joint moves with its leader's coordinate
        m = lk.joint.mimic
        if m is not None:
            lead = by_joint[m.joint]
            links[i] = replace(lk, mimic=(lead.q_index, lead.v_index, m.multiplier, m.offset))
    assert all(b.name in joint_of for b in spec.bodies)
    return KinematicTree(tuple(links), qi, vi)
