"""URDF file -> the ``bodies``, ``joints`` and ``force_elements`` of an emdyn spec.

A URDF robot is read into the same plain data a YAML spec holds (SI floats, emdyn field
names), with the URDF line of every element, so the spec loader validates it with the
rules and messages of a hand-written spec and ``emdyn import`` writes it out as YAML.

Mapping (URDF -> emdyn; names are kept verbatim):

- ``<link>`` -> body: ``<inertial><mass>`` -> ``mass``; ``<inertial><origin xyz>`` -> ``com``;
  ``<inertia>`` is given in the inertial frame ``<origin rpy>`` and is rotated into the
  link frame, ``I = R I' R^T``. A link without ``<inertial>`` is massless. A link named
  ``world`` is emdyn's fixed root.
- ``<joint>`` -> joint: ``<origin>`` -> ``parent_frame`` (the URDF child link frame is the
  joint frame, so ``child_frame`` is the identity); ``<axis>`` (default ``1 0 0``) ->
  ``axis``; ``revolute`` and ``continuous`` -> revolute, ``prismatic``, ``fixed``,
  ``floating`` -> free. ``planar`` (motion in the plane normal to ``axis``) becomes three
  joints through two massless bodies: prismatic ``<joint>_x`` and ``<joint>_y`` along
  in-plane axes e1, e2 (e1 the joint frame's x axis, or its y axis when x is within 26 deg
  of ``axis``, made normal to it; e2 = axis x e1), then the revolute ``<joint>`` about
  ``axis``; the bodies are ``<joint>_x_link`` and ``<joint>_y_link``.
- ``<limit lower upper velocity effort>`` -> ``limits`` (a continuous joint's position
  limits are dropped: it has none); ``<mimic joint multiplier offset>`` -> ``mimic``, an
  exact coupling ``q = multiplier q_joint + offset`` that adds no coordinate;
  ``<dynamics damping friction>`` -> a ``joint_friction`` force element named
  ``<joint>_friction`` (only when one of them is non-zero).
- ``<transmission>`` with one joint and a ``<mechanicalReduction>`` -> that joint's
  reduction, the default ``gear`` of a motor on it.
- The root link is welded to ``world`` by a fixed joint ``root_joint``, or, with
  ``floating``, moves on a free joint ``root_joint`` (Pinocchio's name for it).
- Dropped, and listed: ``<visual>``, ``<collision>``, ``<gazebo>``, ``<material>`` and any
  other element emdyn has no use for.

Names are kept verbatim when they hold ASCII letters, digits, ``_``, ``-``, ``.`` and ``/``
(ROS namespaces) and start with a letter or ``_`` (a signal is ``<name>.<quantity>``: ``link_8.0.q``); any
other name is refused with its line. A link and a joint may share a name. Names reach generated C only as escaped
string literals (:func:`emdyn.codegen.c_text.c_string`).

The XML is parsed by lxml (line numbers for every element, and a parser that can be told
to resolve no entities, load no DTD and open no network), bounded in size, and refused if
it declares a DTD.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from emdyn.errors import SpecError, SpecIssue
from emdyn.spec.geometry import rpy_matrix
from emdyn.spec.reader import ELEMENT_NAME_RULE, MAX_ELEMENT_NAME, is_element_name
from emdyn.spec.yaml_source import read_regular_file

#: Largest URDF read [bytes]. The largest robot of example-robot-data (TIAGo dual) is 211 kB.
MAX_URDF_BYTES = 8 * 2**20
#: The joint a URDF's root link gets to the world (Pinocchio names its free root joint so).
ROOT_JOINT = "root_joint"
#: A URDF link of this name is the world itself (a common ROS idiom).
URDF_WORLD = "world"
JOINT_TYPES = {"revolute": "revolute", "continuous": "revolute", "prismatic": "prismatic", "fixed": "fixed",
               "floating": "free"}
#: Elements of a link and a joint that emdyn reads; any other child is listed as dropped.
LINK_READ = ("inertial",)
JOINT_READ = ("origin", "parent", "child", "axis", "limit", "mimic", "dynamics", "calibration",
              "safety_controller")


@dataclass(frozen=True)
class UrdfRobot:
    """A URDF robot as emdyn spec data.

    Attributes
    ----------
    file : str
        The URDF's path as given.
    name : str
        The ``<robot name>``.
    bodies, joints, force_elements : dict
        Name -> entry, in emdyn's spec schema (SI floats).
    lines : dict
        Field path (as in a spec: ``("joints", name, "axis")``) -> 1-based URDF line.
    reductions : dict
        Joint -> mechanical reduction of its ``<transmission>``.
    dropped : tuple of str
        ``"line N: what"`` for each element emdyn does not keep.
    generated : tuple of str
        The massless bodies emdyn made (a planar joint's two).
    """

    file: str
    name: str
    bodies: dict
    joints: dict
    force_elements: dict
    lines: dict
    reductions: dict = field(default_factory=dict)
    dropped: tuple = ()
    generated: tuple = ()


def read_urdf(path, *, floating: bool = False, package_dirs=()) -> UrdfRobot:
    """Read a URDF file.

    Parameters
    ----------
    path : str or Path
    floating : bool
        The root link moves freely (a free joint ``root_joint``) instead of being welded to
        the world.
    package_dirs : sequence of Path
        Folders ``package://<pkg>/...`` mesh URIs resolve against (``<dir>/<pkg>/...``),
        for the list of dropped geometry.

    Raises
    ------
    SpecError
        Unreadable, not XML, not a URDF, or an element emdyn cannot represent; every
        problem with its URDF line.
    """
    file = str(path)
    data = read_regular_file(file, MAX_URDF_BYTES, field="<urdf>", what="a URDF",
                             too_large=f"larger than {MAX_URDF_BYTES // 2**20} MiB; the largest robot of "
                                       "example-robot-data is ~0.2 MB")
    root = _parse(file, data)
    return _Converter(file, floating, [Path(d) for d in package_dirs]).convert(root)


def _parse(file: str, data: bytes):
    from lxml import etree  # imported here: only a URDF spec needs it

    parser = etree.XMLParser(resolve_entities=False, no_network=True, load_dtd=False, huge_tree=False,
                             remove_comments=True, remove_pis=True)
    try:
        root = etree.fromstring(data, parser)
    except etree.XMLSyntaxError as exc:
        line = exc.position[0] if exc.position else None
        raise SpecError([SpecIssue(file, line, "<urdf>", f"not well-formed XML: {exc.msg}")]) from None
    if root.getroottree().docinfo.internalDTD is not None:
        raise SpecError([SpecIssue(file, 1, "<urdf>", "the file declares a DTD (<!DOCTYPE ...>); a URDF has none, "
                                   "and its entities are not expanded")])
    if root.tag != "robot":
        raise SpecError([SpecIssue(file, root.sourceline, "<urdf>", f"the root element is <{root.tag}>, not <robot>: "
                                   "not a URDF (a xacro file must be expanded first: xacro robot.urdf.xacro > "
                                   "robot.urdf)")])
    return root


class _Converter:
    def __init__(self, file, floating, package_dirs):
        self.file = file
        self.floating = floating
        self.package_dirs = package_dirs
        self.issues: list = []
        self.lines: dict = {}
        self.dropped: list = []
        self.generated: list = []     # bodies a planar joint's expansion made
        self.made_joints: list = []

    def error(self, element, fieldpath, message):
        self.issues.append(SpecIssue(self.file, getattr(element, "sourceline", None), fieldpath, message))

    def drop(self, element, what):
        self.dropped.append(f"line {element.sourceline}: {_printable(what, 300)}")

    # -- numbers -----------------------------------------------------------------------
    def numbers(self, element, attr, n, default, fieldpath):
        text = element.get(attr) if element is not None else None
        if text is None:
            return tuple(default) if default is not None else None
        try:
            values = tuple(float(v) for v in text.split())
        except ValueError:
            self.error(element, fieldpath, f"{attr}=\"{text[:60]}\" is not {n} number(s)")
            return None
        if len(values) != n or not all(math.isfinite(v) for v in values):
            self.error(element, fieldpath, f"{attr}=\"{text[:60]}\" must be {n} finite number(s)")
            return None
        return values

    def number(self, element, attr, default, fieldpath):
        v = self.numbers(element, attr, 1, None if default is None else (default,), fieldpath)
        return None if v is None else v[0]

    def origin(self, element, fieldpath):
        """``<origin xyz rpy>`` of ``element`` -> (xyz, rpy), each None if invalid."""
        o = element.find("origin")
        xyz = self.numbers(o, "xyz", 3, (0.0, 0.0, 0.0), fieldpath + ".position")
        rpy = self.numbers(o, "rpy", 3, (0.0, 0.0, 0.0), fieldpath + ".rpy")
        return xyz, rpy

    def name(self, element, kind):
        name = element.get("name")
        if name is None:
            self.error(element, f"<{kind}>", f"a <{kind}> without a name")
        elif not is_element_name(name):
            self.error(element, f"<{kind} name=\"{name[:60]}\">", f"an emdyn name {ELEMENT_NAME_RULE} (at most "
                       f"{MAX_ELEMENT_NAME} characters): rename it in the URDF")
            return None
        return name

    # -- the robot ---------------------------------------------------------------------
    def convert(self, root) -> UrdfRobot:
        bodies, joints, forces = {}, {}, {}
        seen_links, seen_joints = {}, {}
        for el in root:
            if not isinstance(el.tag, str):
                continue
            if el.tag == "link":
                name = self.name(el, "link")
                if name is None:
                    continue
                if name in seen_links:
                    self.error(el, f"bodies.{name}", f"link '{name}' is defined twice (first at line "
                               f"{seen_links[name]})")
                    continue
                seen_links[name] = el.sourceline
                body = self.link(el, name)
                if body is not None and name != URDF_WORLD:
                    bodies[name] = body
            elif el.tag == "joint":
                name = self.name(el, "joint")
                if name is None:
                    continue
                if name in seen_joints:
                    self.error(el, f"joints.{name}", f"joint '{name}' is defined twice (first at line "
                               f"{seen_joints[name]})")
                    continue
                seen_joints[name] = el.sourceline
                planar = el.get("type") == "planar"
                joint, friction = self.joint(el, name)
                if joint is not None and planar:
                    self.planar(el, name, joint, bodies, joints)
                elif joint is not None:
                    joints[name] = joint
                if friction is not None:
                    forces[f"{name}_friction"] = friction
                    self.lines[("force_elements", f"{name}_friction")] = el.find("dynamics").sourceline
            elif el.tag == "transmission":
                continue  # read below, once every joint is known
            else:
                self.drop(el, f"<{el.tag}>")
        clash = sorted(set(self.generated) & set(seen_links) | set(self.made_joints) & set(seen_joints))
        if clash:
            self.error(root, "<robot>", f"the URDF already has {clash}, names emdyn gives the parts of a planar joint")
        reductions = self.transmissions(root, joints)
        self.root_joint(root, bodies, joints)
        if self.issues:
            raise SpecError(self.issues)
        return UrdfRobot(self.file, root.get("name", Path(self.file).stem), bodies, joints, forces, self.lines,
                         reductions, tuple(self.dropped), tuple(self.generated))

    def planar(self, el, name, rotation, bodies, joints):
        """A planar joint as prismatic ``<name>_x``, prismatic ``<name>_y`` and revolute
        ``<name>`` through the massless bodies ``<name>_x_link`` and ``<name>_y_link``."""
        n = np.array(rotation["axis"], dtype=float)
        n = n / np.linalg.norm(n)
        base = np.eye(3)[0] if abs(n[0]) < 0.9 else np.eye(3)[1]
        e1 = base - (base @ n) * n
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(n, e1)
        bx, by = f"{name}_x_link", f"{name}_y_link"
        massless = {"mass": 0.0, "com": [0.0, 0.0, 0.0], "inertia": [[0.0] * 3 for _ in range(3)]}
        bodies[bx], bodies[by] = dict(massless), dict(massless)
        first = {"type": "prismatic", "parent": rotation["parent"], "child": bx, "axis": [float(v) for v in e1]}
        if "parent_frame" in rotation:
            first["parent_frame"] = rotation.pop("parent_frame")
        joints[f"{name}_x"] = first
        joints[f"{name}_y"] = {"type": "prismatic", "parent": bx, "child": by, "axis": [float(v) for v in e2]}
        joints[name] = {**rotation, "parent": by}
        for made in (f"{name}_x", f"{name}_y"):
            self.lines[("joints", made)] = el.sourceline
        for made in (bx, by):
            self.lines[("bodies", made)] = el.sourceline
        self.generated += [bx, by]
        self.made_joints += [f"{name}_x", f"{name}_y"]

    def link(self, el, name):
        p = ("bodies", name)
        self.lines[p] = el.sourceline
        for child in el:
            if isinstance(child.tag, str) and child.tag not in LINK_READ:
                self.drop(child, f"<{child.tag}> of link '{name}'{self.geometry(child)}")
        inertial = el.find("inertial")
        if inertial is None:
            return {"mass": 0.0, "com": [0.0, 0.0, 0.0], "inertia": [[0.0] * 3 for _ in range(3)]}
        self.lines[p + ("mass",)] = inertial.sourceline
        self.lines[p + ("inertia",)] = inertial.sourceline
        self.lines[p + ("com",)] = inertial.sourceline
        mass_el = inertial.find("mass")
        if mass_el is not None and mass_el.get("value") is None:
            self.error(mass_el, f"bodies.{name}.mass", "<mass> has no value attribute")
            return None
        mass = self.number(mass_el, "value", 0.0, f"bodies.{name}.mass")
        xyz, rpy = self.origin(inertial, f"bodies.{name}.com")
        i_el = inertial.find("inertia")
        keys = ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")
        vals = [self.number(i_el, k, 0.0, f"bodies.{name}.inertia.{k}") for k in keys]
        if None in (mass, xyz, rpy) or None in vals:
            return None
        xx, yy, zz, xy, xz, yz = vals
        inertia = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
        if any(rpy):
            rot = rpy_matrix(*rpy)
            inertia = rot @ inertia @ rot.T
        return {"mass": mass, "com": list(xyz), "inertia": [[float(v) for v in row] for row in inertia]}

    def geometry(self, el) -> str:
        """`` (mesh <uri> -> <file>)`` for a visual or collision with a mesh, else ''."""
        mesh = el.find("geometry/mesh")
        if mesh is None or mesh.get("filename") is None:
            return ""
        uri = mesh.get("filename")
        found = self.resolve(uri)
        return f" (mesh {uri} -> {found if found else 'not found'})"

    def resolve(self, uri: str):
        """The file a mesh URI names: ``package://pkg/rest`` against the package folders,
        ``file://`` as a path, anything else relative to the URDF's folder."""
        if uri.startswith("package://"):
            rest = uri[len("package://"):]
            for d in self.package_dirs:
                candidate = d / rest
                if candidate.is_file():
                    return str(candidate)
            return None
        candidate = Path(uri[len("file://"):]) if uri.startswith("file://") else Path(self.file).parent / uri
        return str(candidate) if candidate.is_file() else None

    def joint(self, el, name):
        p = ("joints", name)
        self.lines[p] = el.sourceline
        f = f"joints.{name}"
        for child in el:
            if isinstance(child.tag, str) and child.tag not in JOINT_READ:
                self.drop(child, f"<{child.tag}> of joint '{name}'")
        for child in ("calibration", "safety_controller"):
            if el.find(child) is not None:
                self.drop(el.find(child), f"<{child}> of joint '{name}'")
        utype = el.get("type")
        planar = utype == "planar"
        if planar:  # expanded by convert(): its rotation part here
            utype = "revolute"
            for tag in ("limit", "dynamics", "mimic"):
                if el.find(tag) is not None:
                    self.drop(el.find(tag), f"<{tag}> of planar joint '{name}'")
                    el.remove(el.find(tag))
        if utype not in JOINT_TYPES:
            self.error(el, f + ".type", f"type=\"{utype}\" is not a URDF joint type; URDF has {list(JOINT_TYPES)} "
                       "and planar")
            return None, None
        jtype = JOINT_TYPES[utype]
        out = {"type": jtype}
        self.lines[p + ("type",)] = el.sourceline
        for key in ("parent", "child"):
            sub = el.find(key)
            link = sub.get("link") if sub is not None else None
            if link is None:
                self.error(el, f"{f}.{key}", f"joint '{name}' has no <{key} link=...>")
                return None, None
            out[key] = link
            self.lines[p + (key,)] = sub.sourceline
        xyz, rpy = self.origin(el, f + ".parent_frame")
        if xyz is None or rpy is None:
            return None, None
        frame = {}
        if any(xyz):
            frame["position"] = list(xyz)
        if any(rpy):
            frame["rpy"] = list(rpy)
        if frame:
            out["parent_frame"] = frame
            if el.find("origin") is not None:
                self.lines[p + ("parent_frame",)] = el.find("origin").sourceline
        if jtype in ("revolute", "prismatic"):
            axis_el = el.find("axis")
            axis = self.numbers(axis_el, "xyz", 3, (1.0, 0.0, 0.0), f + ".axis")
            if axis is None:
                return None, None
            out["axis"] = list(axis)
            if axis_el is not None:
                self.lines[p + ("axis",)] = axis_el.sourceline
        limits = self.limits(el, name, utype)
        if limits:
            out["limits"] = limits
            self.lines[p + ("limits",)] = el.find("limit").sourceline
        mimic = el.find("mimic")
        if mimic is not None and jtype not in ("revolute", "prismatic"):
            self.drop(mimic, f"<mimic> of {utype} joint '{name}' (it has no coordinate to couple)")
            mimic = None
        if mimic is not None:
            master = mimic.get("joint")
            if master is None:
                self.error(mimic, f + ".mimic", "<mimic> names no joint")
                return None, None
            m = {"joint": master}
            mult = self.number(mimic, "multiplier", 1.0, f + ".mimic.multiplier")
            off = self.number(mimic, "offset", 0.0, f + ".mimic.offset")
            if mult is None or off is None:
                return None, None
            m["multiplier"], m["offset"] = mult, off
            out["mimic"] = m
            self.lines[p + ("mimic",)] = mimic.sourceline
        friction = None
        dyn = el.find("dynamics")
        if dyn is not None:
            damping = self.number(dyn, "damping", 0.0, f + ".dynamics.damping")
            coulomb = self.number(dyn, "friction", 0.0, f + ".dynamics.friction")
            if damping is None or coulomb is None:
                return None, None
            if jtype not in ("revolute", "prismatic"):
                if damping or coulomb:
                    self.drop(dyn, f"<dynamics> of {utype} joint '{name}' (no coordinate to act on)")
            elif mimic is not None:
                if damping or coulomb:
                    self.drop(dyn, f"<dynamics> of mimic joint '{name}' (it has no coordinate of its own)")
            elif damping or coulomb:
                friction = {"type": "joint_friction", "joint": name, "viscous": damping, "coulomb": coulomb}
        return out, friction

    def limits(self, el, name, utype):
        lim = el.find("limit")
        if lim is None:
            return {}
        f = f"joints.{name}.limits"
        out = {}
        if utype not in ("revolute", "prismatic", "continuous"):
            self.drop(lim, f"<limit> of {utype} joint '{name}' (it has no coordinate to limit)")
            return out
        if utype in ("revolute", "prismatic"):
            lower = self.number(lim, "lower", 0.0, f + ".lower")
            upper = self.number(lim, "upper", 0.0, f + ".upper")
            # URDF's defaults are lower = upper = 0, which means no position limit was given
            if lower is not None and upper is not None and (lower, upper) != (0.0, 0.0):
                out["position"] = [lower, upper]
        elif utype == "continuous" and (lim.get("lower") or lim.get("upper")):
            self.drop(lim, f"position limits of continuous joint '{name}' (it has none)")
        for key in ("velocity", "effort"):
            v = self.number(lim, key, None, f"{f}.{key}") if lim.get(key) is not None else None
            if v is not None and v > 0:  # 0 is what xacro writes for "not given"
                out[key] = v
        return out

    def transmissions(self, root, joints) -> dict:
        out = {}
        for tr in root.iter("transmission"):
            tr_joints = tr.findall("joint")
            reduction_el = tr.find(".//mechanicalReduction")
            if len(tr_joints) != 1 or reduction_el is None:
                self.drop(tr, f"<transmission name=\"{tr.get('name', '')}\"> (not one joint with a mechanical "
                          "reduction)")
                continue
            jname = tr_joints[0].get("name")
            try:
                reduction = float(reduction_el.text)
            except (TypeError, ValueError):
                self.error(reduction_el, f"<transmission name=\"{tr.get('name', '')}\">",
                           f"mechanicalReduction '{reduction_el.text}' is not a number")
                continue
            if jname not in joints:
                self.drop(tr, f"<transmission> of unknown joint '{jname}'")
            elif reduction == 0 or not math.isfinite(reduction):
                self.error(reduction_el, f"joints.{jname}", f"mechanicalReduction {reduction} must be finite and "
                           "non-zero")
            else:
                out[jname] = reduction
        return out

    def root_joint(self, root, bodies, joints):
        """Join the root link to the world: welded, or on a free joint."""
        welded = [n for n, j in joints.items() if j["parent"] == URDF_WORLD]
        if welded:  # the URDF joins its root to a link named world itself
            if self.floating:
                self.error(root, "mechanism.floating", f"the URDF joins its root to its link '{URDF_WORLD}' by "
                           f"joint '{welded[0]}'; a floating base needs a root without one (or make that joint "
                           "type=\"floating\")")
            return
        children = {j["child"] for j in joints.values()}
        roots = [b for b in bodies if b not in children]
        if len(roots) != 1:
            if not self.issues:
                self.error(root, "<robot>", f"a URDF is a tree with one root link; the links without a parent "
                           f"joint are {roots}")
            return
        if ROOT_JOINT in joints:
            self.error(root, f"joints.{ROOT_JOINT}", f"the URDF has a joint '{ROOT_JOINT}', the name emdyn gives "
                       "the root link's joint to the world; rename it")
            return
        joints[ROOT_JOINT] = {"type": "free" if self.floating else "fixed", "parent": URDF_WORLD, "child": roots[0]}
        self.lines[("joints", ROOT_JOINT)] = root.sourceline


def _printable(text: str, limit: int = 200) -> str:
    """``text`` cut to ``limit`` characters, each unprintable one as '?': what the URDF says
    becomes comments of an imported spec, where a newline from an attribute (&#10;) would
    start a YAML line of its own."""
    return "".join(c if c.isprintable() else "?" for c in text[:limit])


def spec_text(robot: UrdfRobot, *, name: str | None = None, gravity=(0.0, 0.0, -9.81)) -> str:
    """The editable emdyn spec (YAML text) equivalent to ``robot``: its bodies, joints and
    joint friction written out, what was dropped and the transmissions' reductions as
    comments. Loading it gives the model a ``mechanism: {urdf: ...}`` spec gives."""
    import yaml  # the spec stage's own YAML library

    model_name = name or re.sub(r"[^A-Za-z0-9_]", "_", robot.name)
    if not model_name[:1].isalpha():
        model_name = "robot_" + model_name
    data = {"format": "emdyn/1", "name": model_name,
            "description": f"imported from {_printable(Path(robot.file).name)} by emdyn import",
            "gravity": [float(g) for g in gravity],
            "bodies": robot.bodies, "joints": robot.joints}
    if robot.force_elements:
        data["force_elements"] = robot.force_elements
    head = [f"# {_printable(Path(robot.file).name)}, robot '{_printable(robot.name)}', imported by `emdyn import`: "
            f"{len(robot.bodies)} links, {len(robot.joints)} joints.",
            "# Add motors: {<name>: {catalog: ..., joint: <joint>, gear: ..., driver: ..., input: ...}}."]
    if robot.reductions:
        head.append("# Mechanical reductions of the URDF's transmissions (gear of a motor on the joint):")
        head += [f"#   {j}: {r:g}" for j, r in robot.reductions.items()]
    if robot.dropped:
        head.append(f"# Not kept ({len(robot.dropped)}):")
        head += [f"#   {d}" for d in robot.dropped]
    body = yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=110, allow_unicode=False)
    return "\n".join(head) + "\n" + body
