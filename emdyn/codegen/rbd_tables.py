"""Data tables of a model's kinematic tree for the C rigid-body kernel (runtime/rbd.c).

:func:`tables_from_dae` reads an emdyn :class:`~emdyn.model.dae.SymbolicDAE` into plain arrays
(the fields of ``rbd_model`` in rbd.h); :func:`to_c` prints them as static C arrays and
an ``rbd_model`` initializer, so a generated model carries its mechanism as data and the
kernel evaluates ID, M and their exact derivatives. Every physical number stays an entry
of emdyn's parameter vector ``p``: the tables hold offsets into it (``p_index``), the
same ``p`` the CasADi code reads. Frame rotations and joint axes are structural (they
are constants in the CasADi model too) and are stored as numbers.
"""

from __future__ import annotations

import numpy as np

from emdyn.codegen.c_text import c_array, c_double, c_identifier, initializer
from emdyn.runtime.headers import runtime_declarations

_H = runtime_declarations()
#: Joint type codes, the values of the ``RBD_*`` enum of rbd.h.
RBD_FIXED, RBD_REVOLUTE, RBD_PRISMATIC, RBD_FREE = (_H.constants[f"RBD_{n}"] for n in ("FIXED", "REVOLUTE",
                                                                                     "PRISMATIC", "FREE"))
_TYPE_CODE = {"fixed": RBD_FIXED, "revolute": RBD_REVOLUTE, "prismatic": RBD_PRISMATIC, "free": RBD_FREE}

#: Number of parameter slots per link (``RBD_NPAR``), and the order of an inertia's entries.
INERTIA_KEYS = ("xx", "yy", "zz", "xy", "xz", "yz")
RBD_NPAR = _H.constants["RBD_NPAR"]


def _link_parameter_names(body: str, joint: str) -> list:
    """Names in ``p`` of one link's RBD_NPAR slots (dynamics.declare_link_parameters), each
    at the slot rbd.h's ``RBD_P_*`` gives it."""
    pre, jpre = f"bodies.{body}", f"joints.{joint}"
    groups = {"RBD_P_MASS": [f"{pre}.mass"], "RBD_P_COM": [f"{pre}.com.{c}" for c in "xyz"],
              "RBD_P_INERTIA": [f"{pre}.inertia.{k}" for k in INERTIA_KEYS],
              "RBD_P_PARENT_POS": [f"{jpre}.parent_frame.position.{c}" for c in "xyz"],
              "RBD_P_CHILD_POS": [f"{jpre}.child_frame.position.{c}" for c in "xyz"]}
    slots = [None] * RBD_NPAR
    for group, names in groups.items():
        start = _H.constants[group]
        slots[start:start + len(names)] = names
    if None in slots or len(slots) != RBD_NPAR:
        raise RuntimeError(f"rbd.h's RBD_P_* slots do not lay out the {RBD_NPAR} link parameters: {slots}")
    return slots


def tables_from_dae(dae) -> dict:
    """The ``rbd_model`` tables of a DAE's kinematic tree (cut joints of closed loops
    excluded: their constraint rows are not the kernel's business).

    Returns
    -------
    dict
        ``n_links, nq, nv, n_markers, np`` (int); int arrays ``parent, type, q_index,
        v_index, p_index`` (16 per link), ``p_gravity`` (3), ``marker_link``; float arrays
        ``axis`` (3 per link), ``R_pj, R_cj`` (9 per link, row-major), ``q_lock``,
        ``marker_pos`` (3 per marker); and ``link_names``, ``joint_names``,
        ``marker_names`` (tuples of str) for reports.
    """
    tree = dae.tree
    where = {name: k for k, name in enumerate(dae.parameters.names)}
    parent, types, q_index, v_index, p_index = [], [], [], [], []
    axis, R_pj, R_cj, q_lock = [], [], [], []
    marker_link, marker_pos, marker_names = [], [], []
    # the kernel's coordinates: the model's, plus one of its own for each mimic joint
    # (the coupling maps the model's onto them; identity without mimic joints)
    q_of, q_scale, q_offset, v_of, v_scale = [], [], [], [], []
    for i, lk in enumerate(tree.links):
        j = lk.joint
        parent.append(lk.parent)
        if lk.nq or lk.mimic is not None:  # a coordinate of the kernel's own
            types.append(_TYPE_CODE[j.type])
            q_index.append(len(q_of))
            v_index.append(len(v_of))
            if lk.mimic is not None:
                lead_q, lead_v, mult, offset = lk.mimic
                q_of.append(lead_q)
                q_scale.append(float(mult))
                q_offset.append(float(offset))
                v_of.append(lead_v)
                v_scale.append(float(mult))
            else:
                q_of += range(lk.q_index, lk.q_index + lk.nq)
                q_scale += [1.0] * lk.nq
                q_offset += [0.0] * lk.nq
                v_of += range(lk.v_index, lk.v_index + lk.nv)
                v_scale += [1.0] * lk.nv
        else:  # fixed or locked: only a locked revolute/prismatic has a motion (at q0)
            types.append(_TYPE_CODE[j.type] if j.type in ("revolute", "prismatic") else RBD_FIXED)
            q_index.append(-1)
            v_index.append(-1)
        q_lock.append(float(j.q0[0]) if (not lk.nq and lk.mimic is None and j.q0) else 0.0)
        axis += [float(x) for x in j.axis]
        R_pj += [float(x) for x in np.asarray(j.parent_frame.rotation, dtype=float).ravel()]
        R_cj += [float(x) for x in np.asarray(j.child_frame.rotation, dtype=float).ravel()]
        p_index += [where[name] for name in _link_parameter_names(lk.body.name, j.name)]
        for mk in lk.body.markers:
            marker_link.append(i)
            marker_pos += [float(x) for x in mk.position]
            marker_names.append(mk.name)
    coupled = any(lk.mimic is not None for lk in tree.links)
    coupling = None if not coupled else {
        "nq": tree.nq, "nv": tree.nv, "q_of": np.array(q_of, dtype=np.int32), "q_scale": np.array(q_scale),
        "q_offset": np.array(q_offset), "v_of": np.array(v_of, dtype=np.int32), "v_scale": np.array(v_scale)}
    return {
        "n_links": len(tree.links), "nq": len(q_of), "nv": len(v_of), "np": len(dae.parameters),
        "coupling": coupling,
        "parent": np.array(parent, dtype=np.int32), "type": np.array(types, dtype=np.int32),
        "q_index": np.array(q_index, dtype=np.int32), "v_index": np.array(v_index, dtype=np.int32),
        "axis": np.array(axis, dtype=float), "R_pj": np.array(R_pj, dtype=float),
        "R_cj": np.array(R_cj, dtype=float), "q_lock": np.array(q_lock, dtype=float),
        "p_index": np.array(p_index, dtype=np.int32),
        "p_gravity": np.array([where[f"gravity.{c}"] for c in "xyz"], dtype=np.int32),
        "n_markers": len(marker_link), "marker_link": np.array(marker_link, dtype=np.int32),
        "marker_pos": np.array(marker_pos, dtype=float),
        "link_names": tuple(lk.body.name for lk in tree.links),
        "joint_names": tuple(lk.joint.name for lk in tree.links),
        "marker_names": tuple(marker_names),
    }


#: Array members of rbd_model by element type.
_INT_ARRAYS = ("parent", "type", "q_index", "v_index", "p_index", "p_gravity", "marker_link")
_DOUBLE_ARRAYS = ("axis", "R_pj", "R_cj", "q_lock", "marker_pos")


def to_c(tables: dict, prefix: str) -> str:
    """C source: ``static const`` arrays ``<prefix>rbd_<field>`` and
    ``static const rbd_model <prefix>rbd_model`` pointing at them (needs ``#include "rbd.h"``).

    Names go through :func:`~emdyn.codegen.c_text.c_identifier`; no spec text reaches
    the C otherwise.
    """
    name = {f: c_identifier(f"{prefix}rbd_{f}") for f in _INT_ARRAYS + _DOUBLE_ARRAYS + ("model",)}
    lines = []
    for f in _INT_ARRAYS:
        lines.append(c_array("int", name[f], [int(x) for x in tables[f]], str))
    for f in _DOUBLE_ARRAYS:
        lines.append(c_array("double", name[f], [float(x) for x in tables[f]], c_double))
    fields = {"n_links": int(tables["n_links"]), "nq": int(tables["nq"]), "nv": int(tables["nv"]),
              "n_markers": int(tables["n_markers"]), **{f: name[f] for f in _INT_ARRAYS + _DOUBLE_ARRAYS}}
    body = initializer("rbd_model", {k: str(v) for k, v in fields.items()})
    lines.append(f"static const rbd_model {name['model']} = {{{body}}};")
    coupling = tables.get("coupling")
    if coupling is not None:
        cname = {f: c_identifier(f"{prefix}coupling_{f}") for f in _COUPLING_INT + _COUPLING_DOUBLE}
        for f in _COUPLING_INT:
            lines.append(c_array("int", cname[f], [int(x) for x in coupling[f]], str))
        for f in _COUPLING_DOUBLE:
            lines.append(c_array("double", cname[f], [float(x) for x in coupling[f]], c_double))
        cfields = {"nq": str(int(coupling["nq"])), "nv": str(int(coupling["nv"])),
                   **{f: cname[f] for f in _COUPLING_INT + _COUPLING_DOUBLE}}
        lines.append(f"static const emdyn_coupling {coupling_name(prefix)} = "
                     f"{{{initializer('emdyn_coupling', cfields)}}};")
    return "\n".join(lines) + "\n"


#: Array members of emdyn_coupling (emdyn_model.h) by element type.
_COUPLING_INT = ("q_of", "v_of")
_COUPLING_DOUBLE = ("q_scale", "q_offset", "v_scale")


def coupling_name(prefix: str) -> str:
    """The C name :func:`to_c` gives a coupled model's ``emdyn_coupling``."""
    return c_identifier(f"{prefix}coupling_map")


def derivative_pattern(tables: dict) -> tuple:
    """Structural nonzeros of dID/dq (nv x nq) and dID/dv, M (nv x nv) as boolean arrays:
    coordinate pairs on one branch (one link an ancestor of, or the same as, the other)."""
    n, parent = int(tables["n_links"]), tables["parent"]
    nq, nv = int(tables["nq"]), int(tables["nv"])
    ql = [(int(tables["q_index"][i]), 7 if tables["type"][i] == RBD_FREE else 1) for i in range(n)]
    vl = [(int(tables["v_index"][i]), 6 if tables["type"][i] == RBD_FREE else 1) for i in range(n)]
    dq, dv = np.zeros((nv, nq), dtype=bool), np.zeros((nv, nv), dtype=bool)
    for d in range(n):
        if vl[d][0] < 0:
            continue
        i = d
        while i >= 0:
            if vl[i][0] >= 0:
                rd, ri = slice(vl[d][0], vl[d][0] + vl[d][1]), slice(vl[i][0], vl[i][0] + vl[i][1])
                cd, ci = slice(ql[d][0], ql[d][0] + ql[d][1]), slice(ql[i][0], ql[i][0] + ql[i][1])
                dq[rd, ci] = dq[ri, cd] = True
                dv[rd, ri] = dv[ri, rd] = True
            i = int(parent[i])
    return dq, dv
