"""YAML spec -> validated :class:`~emdyn.spec.schema.Spec` (the only public entry: :func:`load_spec`).

Format (``format: emdyn/1``)::

    format: emdyn/1
    name: robot3                 # optional; default: the file name
    gravity: [0, -9.81, 0]       # optional; default [0, 0, 0] m/s^2
    mode: motor                  # or ideal; default motor
    index_reduction: stabilized  # or tangent_space: how loops close; default stabilized
    mechanism: {urdf: robot.urdf, floating: false, package_paths: [..], nonphysical_inertia: error}
    merge_fixed: true            # bodies welded by fixed joints lumped into their parents
    bodies:
      <name>: {mass, com, inertia | shape, markers}
      <name>: {flexible: {length, width, thickness, mass, stiffness | first_frequency, ...}, markers}
    joints:
      <name>: {type, parent, child, axis, parent_frame, child_frame, q0, qd0, locked, cut, limits, mimic}
    force_elements:
      <name>: {type: spring_damper, joint, stiffness, damping, rest}
      <name>: {type: joint_friction, joint, viscous, coulomb, smoothing}
    motors:
      <name>: {catalog, joint, gear, Ka, Kb, Ra, La, ..., driver, input, command}

With ``mechanism: {urdf: ...}`` the bodies, joints and joint friction come from a URDF
(:mod:`emdyn.spec.urdf`); the spec's own ``bodies`` and ``joints`` may add markers to its
links and initial states to its joints, or add bodies and joints of their own.

Every problem is collected and raised together as one :class:`~emdyn.errors.SpecError`.
Fields left out that have documented defaults are listed in ``Spec.defaults`` (and by
``emdyn check``), so no default is hidden.
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import replace
from importlib import resources
from pathlib import Path

import numpy as np

from emdyn.errors import ExpressionError, SpecError
from emdyn.spec import flexible, merge
from emdyn.spec import units as U
from emdyn.spec.geometry import quaternion_matrix, rpy_matrix, shape_mass_properties
from emdyn.spec.reader import (
    ELEMENT_NAME_RULE,
    MAX_MAGNITUDE,
    MISSING,
    Reader,
    field_name,
    is_element_name,
    is_identifier,
)
from emdyn.spec.schema import (
    DRIVER_TYPES,
    INDEX_REDUCTIONS,
    JOINT_NQ,
    JOINT_NV,
    JOINT_TYPES,
    MODES,
    MOTOR_FIELD_CHECKS,
    WORLD,
    Body,
    ConstantInput,
    Driver,
    ExpressionInput,
    Frame,
    Joint,
    JointFriction,
    JointLimits,
    Marker,
    Mimic,
    Motor,
    Shape,
    SineInput,
    Spec,
    SpringDamper,
    StepInput,
    TableInput,
)
from emdyn.spec.validate import check_physics, check_tree
from emdyn.spec.yaml_source import Document, load_document

FORMAT = "emdyn/1"
MOTOR_FORMAT = "emdyn-motor/1"
#: The optimal-input task format (:mod:`emdyn.optimization.task`), told apart from specs.
TASK_FORMAT = "emdyn-task/1"
#: Most bodies (and joints) of a spec: a chain of this many links builds its model in ~25 s
#: and 230 MB (emdyn check), and its named outputs' C compiles for many minutes.
MAX_BODIES = 2000
#: Longest catalogue entry name (a file name in a catalogue folder).
MAX_CATALOG_NAME = 64
#: The shipped catalogue's folder inside emdyn/spec/.
CATALOG_FOLDER = "catalog"
#: Relative smoothing width of the driver's +-bus-voltage limit (fraction of the bus).
DEFAULT_SATURATION_FRACTION = 0.01
#: Motor-side speed [rad/s] over which Coulomb friction's sign is smoothed (tanh).
DEFAULT_FRICTION_SMOOTHING = 1.0

#: Longest model name: it becomes file names (generated/<name>/<name>_residual.c, the cache
#: folder <name>-<key>), and most file systems allow 255 bytes per name.
MAX_NAME_LENGTH = 64

TOP_KEYS = ("format", "name", "description", "gravity", "mode", "index_reduction", "mechanism", "merge_fixed",
            "bodies", "joints", "force_elements", "motors")
MECHANISM_KEYS = ("urdf", "floating", "package_paths", "nonphysical_inertia")
#: What a spec may say about a link of its URDF, and about a joint of it.
URDF_BODY_OVERLAY = ("markers", "description")
URDF_JOINT_OVERLAY = ("q0", "qd0", "locked", "limits", "description")
#: Joint rate [rad/s or m/s] over which a joint_friction's Coulomb sign is smoothed (tanh):
#: a hundredth of the motor-side default through a 100:1 gear.
DEFAULT_JOINT_FRICTION_SMOOTHING = 0.01
BODY_KEYS = ("mass", "com", "inertia", "shape", "markers", "description")
JOINT_KEYS = ("type", "parent", "child", "axis", "parent_frame", "child_frame", "q0", "qd0",
              "locked", "cut", "limits", "mimic", "description")
LIMIT_KEYS = ("position", "velocity", "effort")
#: URDF joint types a hand-written spec may reach for, and emdyn's joint for each.
URDF_TYPE_NAMES = {"continuous": "revolute (a revolute joint without position limits)", "floating": "free"}
MIMIC_KEYS = ("joint", "multiplier", "offset")
FRAME_KEYS = ("position", "rpy", "quaternion")
SHAPE_KEYS = {"box": ("size",), "cylinder": ("radius", "length", "axis"),
              "sphere": ("radius",), "rod": ("length", "axis")}
_MOTOR_DIMENSIONS = {
    "Ka": U.BACK_EMF, "Kb": U.TORQUE_CONSTANT, "Ra": U.RESISTANCE, "La": U.INDUCTANCE, "rotor_inertia": U.INERTIA,
    "damping": U.ROT_DAMPING, "static_friction": U.TORQUE, "friction_smoothing": U.ANGULAR_VELOCITY,
    "peak_current": U.CURRENT, "bus_voltage": U.VOLTAGE, "gear": U.DIMENSIONLESS,
}
#: name: (dimension, check) of a motor's numeric fields, in the schema's order.
MOTOR_FIELDS = {name: (_MOTOR_DIMENSIONS[name], check) for name, check in MOTOR_FIELD_CHECKS.items()}
CATALOG_ONLY_KEYS = ("format", "name", "vendor", "source", "mass", "description")
MOTOR_KEYS = tuple(MOTOR_FIELDS) + ("catalog", "joint", "driver", "input", "command", "description")
#: Units of a free joint's q0 = [x, y, z, qw, qx, qy, qz] and qd0 = [wx, wy, wz, vx, vy, vz].
FREE_Q0_DIMS = (U.LENGTH,) * 3 + (U.DIMENSIONLESS,) * 4
FREE_QD0_DIMS = (U.ANGULAR_VELOCITY,) * 3 + (U.VELOCITY,) * 3
#: The type a loader check sees for a joint with ``cut: true``, and for a mimic joint.
CUT_JOINT = "cut"
MIMIC_JOINT = "mimic"


def _cut_joint_message(what: str, joint: str, joint_types: dict) -> str:
    """Why ``what`` cannot act on the cut joint ``joint``, and which joints it can."""
    usable = [n for n, t in joint_types.items() if t in ("revolute", "prismatic")]
    return (f"'{joint}' is a cut joint (`cut: true`: the closure of a loop, with no coordinate of its own), "
            f"so {what} cannot act on it; revolute and prismatic joints: {usable}")
INPUT_KEYS = {
    "constant": ("value",), "step": ("times", "levels", "initial"),
    "table": ("times", "values", "csv", "interpolation"),
    "sine": ("amplitude", "frequency", "phase", "offset"),
    "cosine": ("amplitude", "frequency", "phase", "offset"),
    "expression": ("expression",),
}


def load_spec(path: str | Path, *, mode: str | None = None, catalog_dirs=()) -> Spec:
    """Read, validate and resolve a spec file.

    Parameters
    ----------
    path : str or Path
        The YAML spec.
    mode : {"motor", "ideal"}, optional
        Overrides the spec's ``mode`` field.
    catalog_dirs : sequence of Path
        Extra folders searched for ``<catalog>.yaml`` motor entries, before the
        ``motors/`` folder beside the spec and emdyn's shipped catalogue
        (:func:`shipped_catalog`).

    Raises
    ------
    SpecError
        Listing every problem, each with file, line and field.
    """
    doc = load_document(path)
    search = [Path(d) for d in catalog_dirs] + [Path(path).resolve().parent / "motors", shipped_catalog()]
    return _SpecBuilder(doc, search).build(mode)


def shipped_catalog() -> Path:
    """The folder of emdyn's own motor catalogue: package data of :mod:`emdyn.spec`, found
    where the package is installed (a wheel or a source checkout alike)."""
    return Path(str(resources.files(__package__).joinpath(CATALOG_FOLDER)))


class _SpecBuilder:
    def __init__(self, doc: Document, catalog_dirs):
        self.doc = doc
        self.r = Reader(doc)
        self.catalog_dirs = catalog_dirs
        self.reported_catalogs: set = set()  # catalogue files whose problems are in r.issues

    def build(self, mode_override):
        r, data = self.r, self.doc.data
        other = {TASK_FORMAT: "an optimal-input task (run `emdyn optimize` on it)",
                 MOTOR_FORMAT: "a motor catalogue entry (name it in a spec's motors: {catalog: ...})"}
        if data is None or data == {}:  # an empty document: one issue, not one per missing field
            r.error((), f"the file is empty; a spec has 'format: {FORMAT}', 'bodies' and 'joints'")
            raise SpecError(r.issues)
        fmt = data.get("format") if isinstance(data, dict) else None
        if isinstance(fmt, str) and fmt in other:  # not a spec: say what it is, once
            r.error(("format",), f"this file is {other[fmt]}, not a model spec (format '{FORMAT}')")
            raise SpecError(r.issues)
        if fmt != FORMAT:
            # one issue, quoting nothing of the file: a wrong path may name any file (a
            # password file read as YAML would list its lines as unknown keys)
            given = "" if not isinstance(fmt, str) else f" (it says format '{fmt[:40]}')"
            r.error(("format",), f"not an emdyn model spec{given}: a spec starts with 'format: {FORMAT}'")
            raise SpecError(r.issues)
        # with a URDF mechanism, the bodies and joints come from it
        needed = ("format",) if isinstance(data, dict) and "mechanism" in data else ("format", "bodies", "joints")
        top = r.mapping((), data, required=needed, optional=TOP_KEYS)
        if top is None:
            raise SpecError(r.issues)
        name = r.string(("name",), data.get("name", MISSING), default=Path(self.doc.file).stem)
        if name is not None and not is_identifier(name):
            given = "name" in data if isinstance(data, dict) else False
            r.error(("name",), f"name '{name}' must start with a letter and contain only letters, digits, '_'" +
                    ("" if given else f" (without a `name:` field the model is named after the file, "
                                      f"'{Path(self.doc.file).name}': add `name: ...`)"))
        elif name is not None and len(name) > MAX_NAME_LENGTH:
            r.error(("name",), f"name is {len(name)} characters long; at most {MAX_NAME_LENGTH} (it names the "
                    f"generated C files, symbols and the cache folder)")
        gravity = r.vector(("gravity",), data.get("gravity", MISSING), U.ACCELERATION, default=(0.0, 0.0, 0.0))
        mode = r.choice(("mode",), data.get("mode", MISSING), MODES, default="motor")
        if mode_override is not None:
            mode = r.choice(("mode",), mode_override, MODES)
        index_reduction = r.choice(("index_reduction",), data.get("index_reduction", MISSING), INDEX_REDUCTIONS,
                                   default="stabilized")

        body_entries = r.named_mappings(("bodies",), data.get("bodies", MISSING))
        joint_entries = r.named_mappings(("joints",), data.get("joints", MISSING))
        force_entries = r.named_mappings(("force_elements",), data.get("force_elements", MISSING))
        self.urdf = self._mechanism(data.get("mechanism", MISSING))
        if self.urdf is not None:
            body_entries, joint_entries, force_entries = self._overlay(body_entries, joint_entries, force_entries)
        merge_fixed = r.boolean(("merge_fixed",), data.get("merge_fixed", MISSING), default=True)
        for key, entries in (("bodies", body_entries), ("joints", joint_entries)):
            if len(entries) > MAX_BODIES:
                r.error((key,), f"{len(entries)} {key}; at most {MAX_BODIES} (README.md, 'Limits')")
                raise SpecError(r.issues)
        self.flexible = {}
        bodies = self._bodies(body_entries)
        # references resolve against every declared name, so one broken entry does not
        # cascade into "unknown ..." errors at each place that names it
        joints = [self._attach_to_flexible(j) for j in
                  self._joints(joint_entries, [n for n in body_entries if n != WORLD])]
        joint_types = {n: (e.get("type") if isinstance(e, dict) else None) for n, e in joint_entries.items()}
        # a cut joint (a loop's closure) has no coordinate: nothing drives or springs it, and
        # neither a mimic joint (its coordinate is another joint's)
        cut = [n for n, e in joint_entries.items() if isinstance(e, dict) and e.get("cut") is True]
        joint_types.update({n: CUT_JOINT for n in cut if joint_types[n] in JOINT_TYPES})
        mimics = [n for n, e in joint_entries.items() if isinstance(e, dict) and e.get("mimic") is not None]
        joint_types.update({n: MIMIC_JOINT for n in mimics if joint_types[n] in JOINT_TYPES})
        self._check_mimics(joints, joint_entries)
        forces = self._forces(force_entries, joint_types)
        for exp in self.flexible.values():  # the elements a flexible body expanded into
            bodies += list(exp.bodies[1:])
            joints += list(exp.joints)
            forces += list(exp.springs)
        sections = {"bodies": body_entries, "joints": joint_entries, "force_elements": force_entries,
                    "motors": data.get("motors")}
        self._check_generated_names(sections)
        motors = self._motors(r.named_mappings(("motors",), data.get("motors", MISSING)), joint_types)
        self._unique_names(sections)
        dropped = [f"{self.urdf.file}: {d}" for d in self.urdf.dropped] if self.urdf else []
        if not r.issues:
            check_tree(r, bodies, joints)
        if not r.issues:
            generated = {b.name for e in self.flexible.values() for b in e.bodies[1:]}
            generated |= set(self.urdf.generated) if self.urdf else set()
            flexible_names = generated | set(self.flexible)
            weld = merge.welded(bodies, joints, keep=flexible_names) if merge_fixed else {}
            accept = self.nonphysical_inertia == "warn"
            check_physics(r, bodies, joints, motors, generated=generated, welded=set(weld), accept_nonphysical=accept,
                          mode=mode)
            if weld and not r.issues:
                bodies, joints = merge.merge_fixed(bodies, joints, weld)
                dropped += [f"body '{child}' merged into '{parent}' (welded by fixed joint '{j}'; its frame is "
                            f"marker '{child}')" for child, (parent, j) in weld.items()]
        if r.issues:
            raise SpecError(r.issues)
        return Spec(name=name, file=self.doc.file, format=FORMAT, gravity=gravity, bodies=tuple(bodies),
                    joints=tuple(joints), force_elements=tuple(forces), motors=tuple(motors), mode=mode,
                    index_reduction=index_reduction, flexible=tuple(self.flexible.values()),
                    defaults=tuple(r.defaults), dropped=tuple(dropped), warnings=tuple(r.warnings))

    # -- a mechanism from a URDF -----------------------------------------------
    def _mechanism(self, raw):
        """``mechanism: {urdf: ..., floating, package_paths, nonphysical_inertia}`` -> the
        URDF robot (its problems joined to the spec's), or None."""
        from emdyn.spec.urdf import read_urdf

        r = self.r
        self.nonphysical_inertia = "error"
        if raw is MISSING:
            return None
        p = ("mechanism",)
        if r.mapping(p, raw, required=("urdf",), optional=MECHANISM_KEYS) is None:
            return None
        path = r.local_file(p + ("urdf",), raw.get("urdf", MISSING), "the URDF")
        floating = r.boolean(p + ("floating",), raw.get("floating", MISSING), default=False)
        self.nonphysical_inertia = r.choice(p + ("nonphysical_inertia",), raw.get("nonphysical_inertia", MISSING),
                                            ("error", "warn"), default="error")
        dirs = raw.get("package_paths", [])
        if not isinstance(dirs, list) or not all(isinstance(d, str) for d in dirs):
            r.error(p + ("package_paths",), "expected a list of folders that package:// URIs resolve against")
            dirs = []
        base = Path(self.doc.file).resolve().parent
        if path is None:
            return None
        try:
            robot = read_urdf(path, floating=bool(floating), package_dirs=[base / d for d in dirs])
        except SpecError as exc:
            r.issues.extend(exc.issues)
            return None
        return robot

    def _overlay(self, bodies, joints, forces):
        """The URDF's entries with the spec's additions: markers on its links, initial
        states and limits on its joints; the spec's other entries join as they are."""
        r, u = self.r, self.urdf
        self.doc.splice(u.file, u.lines)
        out_b, out_j, out_f = dict(u.bodies), dict(u.joints), dict(u.force_elements)
        for section, own, merged, allowed in (("bodies", bodies, out_b, URDF_BODY_OVERLAY),
                                              ("joints", joints, out_j, URDF_JOINT_OVERLAY)):
            for name, entry in own.items():
                if name not in merged:
                    merged[name] = entry
                    continue
                if not isinstance(entry, dict):
                    r.error((section, name), "expected a mapping")
                    continue
                what = "link" if section == "bodies" else "joint"
                for key in entry:
                    if key not in allowed:
                        r.error((section, name, key), f"'{name}' is a {what} of {Path(u.file).name}, which gives "
                                f"its '{key}'; a spec adds only {list(allowed)} to it (edit the URDF, or "
                                f"`emdyn import` it into YAML to change anything)")
                given = {k: v for k, v in entry.items() if k in allowed}
                if isinstance(given.get("limits"), dict) and isinstance(merged[name].get("limits"), dict):
                    # per limit: the spec's velocity limit leaves the URDF's position and effort ones
                    given["limits"] = {**merged[name]["limits"], **given["limits"]}
                merged[name] = {**merged[name], **given}
        out_f.update(forces)  # a force element of the spec's own replaces the URDF's of that name
        return out_b, out_j, out_f

    def _check_mimics(self, joints, entries):
        """A mimic joint follows a revolute or prismatic joint of its own type that has a
        coordinate (not locked, cut or itself a mimic)."""
        by_name = {j.name: j for j in joints}
        for j in joints:
            if j.mimic is None:
                continue
            p = ("joints", j.name, "mimic", "joint")
            leader = by_name.get(j.mimic.joint)
            if leader is None:
                if j.mimic.joint not in entries:
                    r_valid = [n for n, k in by_name.items() if k.type in ("revolute", "prismatic")]
                    self.r.reference(p, j.mimic.joint, r_valid, "joint")
                continue
            if leader.mimic is not None or leader.cut or leader.locked or leader.type != j.type:
                self.r.error(p, f"'{j.name}' mimics '{leader.name}', which must be a {j.type} joint with a "
                             "coordinate of its own (not locked, cut or a mimic itself)")

    def _check_generated_names(self, data):
        declared = {n for sec in ("bodies", "joints", "force_elements", "motors")
                    for n in (data.get(sec) or {} if isinstance(data.get(sec), dict) else {})}
        for exp in self.flexible.values():
            made = [b.name for b in exp.bodies[1:]] + [j.name for j in exp.joints] + [f.name for f in exp.springs]
            for name in made:
                if name in declared:
                    self.r.error(("bodies", exp.beam.name), f"flexible body '{exp.beam.name}' generates the name "
                                 f"'{name}', which the spec already uses; rename one of them")

    def _attach_to_flexible(self, joint):
        """A joint whose parent is a flexible body attaches to the element holding its
        parent_frame position (given in the undeformed beam frame)."""
        exp = self.flexible.get(joint.parent)
        if exp is None:
            return joint
        body, pos = exp.locate(joint.parent_frame.position)
        return replace(joint, parent=body, parent_frame=Frame(pos, joint.parent_frame.rotation))

    def _unique_names(self, data):
        """Element names share one namespace: they become signal-name prefixes."""
        seen = {WORLD: ("bodies",)}
        for section in ("bodies", "joints", "force_elements", "motors"):
            entries = data.get(section)
            if not isinstance(entries, dict):
                continue
            for name, entry in entries.items():
                if name in seen and self._shared_urdf_name(section, name, seen[name][0]):
                    continue
                if name in seen:
                    self.r.error((section, name), f"name '{name}' is already used in {seen[name][0]}; "
                                 "bodies, joints, markers, force elements and motors need distinct names")
                else:
                    seen[name] = (section,)
                markers = entry.get("markers") if isinstance(entry, dict) and section == "bodies" else None
                # (a markers field that is no mapping is reported where it is read)
                for marker in markers if isinstance(markers, dict) else ():
                    if not is_element_name(marker):  # it names outputs and CSV columns: '<marker>.x'
                        self.r.error((section, name, "markers", marker), f"marker name {marker!r} {ELEMENT_NAME_RULE}")
                    elif marker in seen:
                        self.r.error((section, name, "markers", marker),
                                     f"name '{marker}' is already used in {seen[marker][0]}")
                    else:
                        seen[marker] = (section,)

    def _shared_urdf_name(self, section, name, first) -> bool:
        """A URDF link and joint may share a name: a body names no signal of its own, so
        the joint's signals '<name>.q', ... stay unambiguous."""
        u = self.urdf
        return u is not None and first == "bodies" and section == "joints" and name in u.bodies \
            and name in u.joints

    # -- bodies ----------------------------------------------------------------
    def _bodies(self, entries):
        r, out = self.r, []
        if not entries:
            r.error(("bodies",), "a spec needs at least one body")
        for name, raw in entries.items():
            p = ("bodies", name)
            if name == WORLD:
                r.error(p, f"'{WORLD}' is the fixed root and cannot be declared as a body")
                continue
            if isinstance(raw, dict) and "flexible" in raw:
                body = self._flexible(p, raw)
                if body is not None:
                    out.append(body)
                continue
            if r.mapping(p, raw, required=("mass",), optional=BODY_KEYS) is None:
                continue
            # (a missing mass is reported by the mapping check above, or as the misspelling it is)
            mass = r.quantity(p + ("mass",), raw["mass"], U.MASS, nonnegative=True) if "mass" in raw else None
            shape = self._shape(p + ("shape",), raw["shape"]) if "shape" in raw else None
            if "inertia" in raw:
                inertia = self._inertia(p + ("inertia",), raw["inertia"])
                com = r.vector(p + ("com",), raw.get("com", MISSING), U.LENGTH,
                               default=shape.center if shape else (0.0, 0.0, 0.0), derived=shape is not None)
            elif shape is not None and mass is not None:
                com_s, inertia_s = shape_mass_properties(shape, mass)
                inertia = tuple(tuple(map(float, row)) for row in inertia_s)
                com = r.vector(p + ("com",), raw.get("com", MISSING), U.LENGTH, default=tuple(com_s), derived=True)
            else:
                if mass and "shape" not in raw:  # (a shape given but invalid is reported at it)
                    r.error(p, "give 'inertia' (about the centre of mass) or a 'shape' to derive it from")
                inertia = ((0.0,) * 3,) * 3
                com = r.vector(p + ("com",), raw.get("com", MISSING), U.LENGTH, default=(0.0, 0.0, 0.0))
            markers = []
            for mname, mpos in (raw.get("markers") or {}).items() if isinstance(raw.get("markers"), dict) else ():
                pos = r.vector(p + ("markers", mname), mpos, U.LENGTH)
                if pos is not None:
                    markers.append(Marker(mname, name, pos))
            if raw.get("markers") is not None and not isinstance(raw.get("markers"), dict):
                r.error(p + ("markers",), "expected a mapping of marker name -> [x, y, z]")
            if mass is not None and inertia is not None and com is not None:
                out.append(Body(name, mass, com, inertia, shape, tuple(markers),
                                inertia_from_shape="inertia" not in raw and shape is not None))
        return out

    def _flexible(self, p, raw):
        """A flexible beam body: expand it (emdyn.spec.flexible) and return its root body;
        the other generated bodies, joints and springs join the spec afterwards."""
        r = self.r
        if r.mapping(p, raw, required=("flexible",), optional=("flexible", "markers", "description")) is None:
            return None
        fp = p + ("flexible",)
        f = r.mapping(fp, raw["flexible"], required=("length", "width", "thickness", "mass"),
                      optional=("length", "width", "thickness", "mass", "elements", "stiffness", "first_frequency",
                                "damping_ratio", "poisson"))
        if f is None:
            return None
        g = lambda key: f.get(key, MISSING)
        length = r.quantity(fp + ("length",), g("length"), U.LENGTH, positive=True)
        width = r.quantity(fp + ("width",), g("width"), U.LENGTH, positive=True)
        thick = r.quantity(fp + ("thickness",), g("thickness"), U.LENGTH, positive=True)
        mass = r.quantity(fp + ("mass",), g("mass"), U.MASS, positive=True)
        n = f.get("elements", flexible.DEFAULT_ELEMENTS)
        if not isinstance(n, int) or isinstance(n, bool) or not 1 <= n <= flexible.MAX_ELEMENTS:
            r.error(fp + ("elements",), f"elements must be a whole number in [1, {flexible.MAX_ELEMENTS}], got {n!r}")
            n = None
        zeta = r.quantity(fp + ("damping_ratio",), g("damping_ratio"), U.DIMENSIONLESS, default=0.0,
                          nonnegative=True)
        nu = r.quantity(fp + ("poisson",), g("poisson"), U.DIMENSIONLESS, default=flexible.DEFAULT_POISSON)
        if nu is not None and not -1.0 < nu <= 0.5:  # G = E / (2 (1 + nu)) > 0 needs nu > -1; 0.5: incompressible
            r.error(fp + ("poisson",), f"Poisson's ratio must lie in (-1, 0.5], got {nu:g}")
            nu = None
        stiffness = freq = None
        if ("stiffness" in f) == ("first_frequency" in f):
            r.error(fp, "give either 'stiffness' {EI_y, EI_z, GJ} or 'first_frequency', not both or neither")
        elif "stiffness" in f:
            sp = fp + ("stiffness",)
            if r.mapping(sp, f["stiffness"], required=("EI_y", "EI_z", "GJ")) is not None:
                vals = [r.quantity(sp + (k,), f["stiffness"].get(k, MISSING), U.BENDING_STIFFNESS, positive=True)
                        for k in ("EI_y", "EI_z", "GJ")]
                stiffness = None if None in vals else tuple(vals)
        else:
            freq = r.quantity(fp + ("first_frequency",), g("first_frequency"), U.FREQUENCY, positive=True)
        if None in (length, width, thick, mass, n, zeta, nu) or (stiffness is None and freq is None):
            return None
        exp = flexible.expand(flexible.FlexibleBeam(p[-1], length, width, thick, mass, n, stiffness, freq, zeta, nu))
        markers = raw.get("markers")
        markers = {} if markers is None else markers
        if not isinstance(markers, dict):
            r.error(p + ("markers",), "expected a mapping of marker name -> [x, y, z]")
            markers = {}
        by_body: dict = {}
        for mname, mpos in markers.items():
            pos = r.vector(p + ("markers", mname), mpos, U.LENGTH)
            if pos is not None:
                body, local = exp.locate(pos)
                by_body.setdefault(body, []).append(Marker(mname, body, local))
        bodies = tuple(replace(b, markers=tuple(by_body.get(b.name, ()))) for b in exp.bodies)
        self.flexible[p[-1]] = replace(exp, bodies=bodies)
        return bodies[0]

    def _shape(self, p, raw):
        r = self.r
        if r.mapping(p, raw, required=("type",), optional=("type", "center", "size", "radius", "length", "axis"))\
                is None:
            return None
        kind = r.choice(p + ("type",), raw.get("type", MISSING), tuple(SHAPE_KEYS), reported=True)
        if kind is None:
            return None
        for key in raw:
            if key not in SHAPE_KEYS[kind] + ("type", "center"):
                r.error(p + (key,), f"a {kind} has no field '{key}'; it takes {list(SHAPE_KEYS[kind])}")
        center = r.vector(p + ("center",), raw.get("center", MISSING), U.LENGTH, default=(0.0, 0.0, 0.0))
        axis = 0
        if kind in ("cylinder", "rod"):
            axis_name = r.choice(p + ("axis",), raw.get("axis", MISSING), ("x", "y", "z"))
            axis = "xyz".index(axis_name) if axis_name else 0
        if kind == "box":
            size = r.vector(p + ("size",), raw.get("size", MISSING), U.LENGTH)
            if size is not None and min(size) < 0:
                r.error(p + ("size",), "box sizes must be >= 0")
        elif kind == "cylinder":
            rad = r.quantity(p + ("radius",), raw.get("radius", MISSING), U.LENGTH, positive=True)
            length = r.quantity(p + ("length",), raw.get("length", MISSING), U.LENGTH, positive=True)
            size = None if rad is None or length is None else (rad, length)
        elif kind == "sphere":
            rad = r.quantity(p + ("radius",), raw.get("radius", MISSING), U.LENGTH, positive=True)
            size = None if rad is None else (rad,)
        else:
            length = r.quantity(p + ("length",), raw.get("length", MISSING), U.LENGTH, positive=True)
            size = None if length is None else (length,)
        if size is None or center is None:
            return None
        return Shape(kind, tuple(size), axis, center)

    def _inertia(self, p, raw):
        r = self.r
        if isinstance(raw, list):
            if len(raw) != 3 or not all(isinstance(row, list) and len(row) == 3 for row in raw):
                r.error(p, "expected a 3x3 list of lists or {xx, yy, zz, xy, xz, yz}")
                return None
            rows = [[r.quantity(p + (i, j), raw[i][j], U.INERTIA) for j in range(3)] for i in range(3)]
            if any(v is None for row in rows for v in row):
                return None
            if any(abs(rows[i][j] - rows[j][i]) > 1e-12 * (1 + abs(rows[i][j])) for i in range(3) for j in range(3)):
                r.error(p, "inertia matrix must be symmetric")
            return tuple(tuple(row) for row in rows)
        if r.mapping(p, raw, required=("xx", "yy", "zz"), optional=("xy", "xz", "yz")) is None:
            return None
        v = {k: r.quantity(p + (k,), raw.get(k, 0.0 if k in ("xy", "xz", "yz") else MISSING), U.INERTIA)
             for k in ("xx", "yy", "zz", "xy", "xz", "yz")}
        if any(x is None for x in v.values()):
            return None
        return ((v["xx"], v["xy"], v["xz"]), (v["xy"], v["yy"], v["yz"]), (v["xz"], v["yz"], v["zz"]))

    # -- joints ----------------------------------------------------------------
    def _joints(self, entries, body_names):
        r, out = self.r, []
        if not entries:
            r.error(("joints",), "a spec needs at least one joint (a body's link to the world)")
        valid_parents = [WORLD] + list(body_names)
        for name, raw in entries.items():
            p = ("joints", name)
            if r.mapping(p, raw, required=("type", "parent", "child"), optional=JOINT_KEYS) is None:
                continue
            if raw.get("type") in URDF_TYPE_NAMES:  # URDF's names for emdyn's joints
                r.error(p + ("type",), f"'{raw['type']}' is URDF's name; emdyn's joint is "
                        f"type: {URDF_TYPE_NAMES[raw['type']]}")
                continue
            jtype = r.choice(p + ("type",), raw.get("type", MISSING), JOINT_TYPES, reported=True)
            parent = r.reference(p + ("parent",), raw.get("parent", MISSING), valid_parents, "body")
            child = r.reference(p + ("child",), raw.get("child", MISSING), list(body_names), "body")
            if jtype is None:
                continue
            axis = (1.0, 0.0, 0.0)
            if jtype in ("revolute", "prismatic"):
                axis = r.vector(p + ("axis",), raw.get("axis", MISSING), U.DIMENSIONLESS)
                if axis is not None:
                    n = math.sqrt(sum(a * a for a in axis))
                    if n == 0:
                        r.error(p + ("axis",), "axis must be non-zero")
                        axis = None
                    else:
                        axis = tuple(a / n for a in axis)
            elif "axis" in raw:
                r.error(p + ("axis",), f"a {jtype} joint has no axis")
            pf = self._frame(p + ("parent_frame",), raw.get("parent_frame", MISSING))
            cf = self._frame(p + ("child_frame",), raw.get("child_frame", MISSING))
            q0, qd0 = self._joint_initial(p, jtype, raw)
            locked = r.boolean(p + ("locked",), raw.get("locked", MISSING))
            if locked and jtype not in ("revolute", "prismatic"):
                r.error(p + ("locked",), f"only revolute and prismatic joints can be locked, not {jtype}")
            cut = r.boolean(p + ("cut",), raw.get("cut", MISSING))
            if cut and jtype == "free":
                r.error(p + ("cut",), "a free joint constrains nothing and cannot close a loop")
            if cut and locked:
                r.error(p + ("locked",), "a cut joint has no coordinate to lock")
            if cut and ("q0" in raw or "qd0" in raw):
                r.error(p + ("q0" if "q0" in raw else "qd0",),
                        "a cut joint has no coordinates of its own: its motion follows from the loop")
            limits = self._limits(p + ("limits",), raw["limits"], jtype) if "limits" in raw else None
            mimic = self._mimic(p + ("mimic",), raw["mimic"], jtype, raw) if "mimic" in raw else None
            if None in (parent, child, axis, pf, cf, q0, qd0) or ("limits" in raw and limits is None) or \
                    ("mimic" in raw and mimic is None):
                continue
            if jtype == "free" and cf != Frame():
                r.error(p + ("child_frame",), "a free joint moves the child's own frame: give only parent_frame")
            if locked and any(qd0):
                r.error(p + ("qd0",), "a locked joint cannot have an initial velocity")
            if limits is not None and limits.position is not None and q0 and \
                    not limits.position[0] <= q0[0] <= limits.position[1]:
                lo, hi = limits.position
                r.warn(p + ("q0",), f"the initial position {q0[0]:g} lies outside the joint's position limits "
                       f"[{lo:g}, {hi:g}] (limits are reported, never enforced: give q0 inside them)")
            out.append(Joint(name, jtype, parent, child, axis, pf, cf, q0, qd0, locked, cut, limits, mimic))
        return out

    def _limits(self, p, raw, jtype):
        """``limits: {position: [lower, upper], velocity, effort}`` of a revolute or prismatic joint."""
        r = self.r
        if r.mapping(p, raw, optional=LIMIT_KEYS) is None:
            return None
        if jtype not in ("revolute", "prismatic"):
            r.error(p, f"a {jtype} joint has no limits (they bound a revolute or prismatic coordinate)")
            return None
        rot = jtype == "revolute"
        position = None
        if "position" in raw:
            position = r.vector(p + ("position",), raw["position"], U.ANGLE if rot else U.LENGTH, n=2)
            if position is not None and position[0] > position[1]:
                r.error(p + ("position",), f"lower limit {position[0]:g} is above the upper {position[1]:g}")
                return None
        velocity = r.quantity(p + ("velocity",), raw["velocity"], U.ANGULAR_VELOCITY if rot else U.VELOCITY,
                              positive=True) if "velocity" in raw else None
        effort = r.quantity(p + ("effort",), raw["effort"], U.TORQUE if rot else U.FORCE,
                            positive=True) if "effort" in raw else None
        if ("position" in raw and position is None) or ("velocity" in raw and velocity is None) or \
                ("effort" in raw and effort is None):
            return None
        return JointLimits(position, velocity, effort)

    def _mimic(self, p, raw, jtype, joint_raw):
        """``mimic: {joint, multiplier, offset}``: q = multiplier q_joint + offset, no coordinate."""
        r = self.r
        if r.mapping(p, raw, required=("joint",), optional=MIMIC_KEYS) is None:
            return None
        if jtype not in ("revolute", "prismatic"):
            r.error(p, f"a {jtype} joint cannot mimic another (only revolute and prismatic joints)")
            return None
        for key in ("q0", "qd0", "locked", "cut"):
            if key in joint_raw:
                r.error(p, f"a mimic joint follows its joint's coordinate; it has no '{key}' of its own")
                return None
        leader = r.string(p + ("joint",), raw.get("joint", MISSING))
        mult = r.quantity(p + ("multiplier",), raw.get("multiplier", MISSING), U.DIMENSIONLESS, default=1.0)
        offset = r.quantity(p + ("offset",), raw.get("offset", MISSING), U.ANGLE if jtype == "revolute" else U.LENGTH,
                            default=0.0)
        if None in (leader, mult, offset):
            return None
        return Mimic(leader, mult, offset)

    def _joint_initial(self, p, jtype, raw):
        r = self.r
        nq, nv = JOINT_NQ[jtype], JOINT_NV[jtype]
        qdim = {"revolute": U.ANGLE, "prismatic": U.LENGTH}.get(jtype)
        vdim = {"revolute": U.ANGULAR_VELOCITY, "prismatic": U.VELOCITY}.get(jtype)
        if jtype == "fixed":
            for key in ("q0", "qd0"):
                if key in raw:
                    r.error(p + (key,), "a fixed joint has no coordinates")
            return (), ()
        if jtype == "free":
            q0 = self._free_values(p + ("q0",), raw, "q0", FREE_Q0_DIMS, "[x, y, z, qw, qx, qy, qz]",
                                   (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0))
            if q0 is not None:
                scale = max(abs(c) for c in q0[3:])  # first, so that a tiny quaternion does not underflow
                if scale == 0:
                    r.error(p + ("q0",), "the quaternion part of q0 must be non-zero")
                    q0 = None
                else:
                    # no pow: the same on every libm
                    n = math.sqrt(math.fsum((c / scale) * (c / scale) for c in q0[3:]))
                    q0 = q0[:3] + tuple(c / scale / n for c in q0[3:])
            qd0 = self._free_values(p + ("qd0",), raw, "qd0", FREE_QD0_DIMS, "[wx, wy, wz, vx, vy, vz] (body "
                                    "frame)", (0.0,) * 6)
            return q0, qd0
        q0 = r.quantity(p + ("q0",), raw.get("q0", MISSING), qdim, default=0.0)
        qd0 = r.quantity(p + ("qd0",), raw.get("qd0", MISSING), vdim, default=0.0)
        assert nq == nv == 1
        return (None if q0 is None else (q0,)), (None if qd0 is None else (qd0,))

    def _free_values(self, p, raw, key, dims, layout, default):
        """A free joint's q0 or qd0: one value per entry of ``dims``, each in its own unit
        (positions m, quaternion 1, rates rad/s, velocities m/s)."""
        r = self.r
        if key not in raw:
            units = ", ".join(dict.fromkeys(dim.si for dim in dims))
            r.defaults.append(f"{field_name(p)} = [{', '.join(f'{v:g}' for v in default)}] ({units})")
            return default
        value = raw[key]
        if not isinstance(value, list) or len(value) != len(dims):
            r.error(p, f"a free joint's {key} is {layout} ({len(dims)} values), got {value!r}")
            return None
        out = [r.quantity(p + (i,), v, dim) for i, (v, dim) in enumerate(zip(value, dims))]
        return None if None in out else tuple(out)

    def _frame(self, p, raw):
        r = self.r
        if raw is MISSING:
            return Frame()
        if r.mapping(p, raw, optional=FRAME_KEYS) is None:
            return None
        pos = r.vector(p + ("position",), raw.get("position", MISSING), U.LENGTH, default=(0.0, 0.0, 0.0))
        rot = np.eye(3)
        if "rpy" in raw and "quaternion" in raw:
            r.error(p, "give either 'rpy' or 'quaternion', not both")
        elif "rpy" in raw:
            rpy = r.vector(p + ("rpy",), raw["rpy"], U.ANGLE)
            if rpy is None:
                return None
            rot = rpy_matrix(*rpy)
        elif "quaternion" in raw:
            quat = r.number_list(p + ("quaternion",), raw["quaternion"], U.DIMENSIONLESS)
            if quat is None or len(quat) != 4 or not any(quat):
                r.error(p + ("quaternion",), "expected [w, x, y, z], not all zero")
                return None
            rot = quaternion_matrix(*quat)
        if pos is None:
            return None
        return Frame(pos, tuple(tuple(float(v) for v in row) for row in rot))

    # -- force elements --------------------------------------------------------
    def _forces(self, entries, joint_types):
        r, out = self.r, []
        keys = {"spring_damper": ("stiffness", "damping", "rest"),
                "joint_friction": ("viscous", "coulomb", "smoothing")}
        for name, raw in entries.items():
            p = ("force_elements", name)
            kind = raw.get("type") if isinstance(raw, dict) else None
            own = keys.get(kind, keys["spring_damper"])
            if r.mapping(p, raw, required=("type", "joint"), optional=("type", "joint", "description") + own) is None:
                continue
            kind = r.choice(p + ("type",), raw.get("type", MISSING), tuple(keys), reported=True)
            joint = r.reference(p + ("joint",), raw.get("joint", MISSING), list(joint_types), "joint")
            if joint is None:
                continue
            jt = joint_types[joint]
            if jt == CUT_JOINT:
                r.error(p + ("joint",), _cut_joint_message(f"a {kind}", joint, joint_types))
                continue
            if jt == MIMIC_JOINT:
                r.error(p + ("joint",), f"'{joint}' is a mimic joint (its coordinate is another joint's): put the "
                        f"{kind} on the joint it mimics")
                continue
            if jt not in JOINT_TYPES:
                continue  # that joint's own entry is already reported
            if jt not in ("revolute", "prismatic"):
                r.error(p + ("joint",), f"a {kind} acts on a revolute or prismatic joint; '{joint}' is {jt}")
                continue
            rot = jt == "revolute"
            if kind == "joint_friction":
                c = r.quantity(p + ("viscous",), raw.get("viscous", MISSING), U.ROT_DAMPING if rot else U.LIN_DAMPING,
                               default=0.0, nonnegative=True)
                mu = r.quantity(p + ("coulomb",), raw.get("coulomb", MISSING), U.TORQUE if rot else U.FORCE,
                                default=0.0, nonnegative=True)
                width = r.quantity(p + ("smoothing",), raw.get("smoothing", MISSING),
                                   U.ANGULAR_VELOCITY if rot else U.VELOCITY,
                                   default=DEFAULT_JOINT_FRICTION_SMOOTHING, positive=True)
                if None not in (c, mu, width):
                    out.append(JointFriction(name, joint, c, mu, width))
                continue
            if kind is None:
                continue
            k = r.quantity(p + ("stiffness",), raw.get("stiffness", MISSING),
                           U.ROT_STIFFNESS if rot else U.LIN_STIFFNESS, default=0.0, nonnegative=True)
            c = r.quantity(p + ("damping",), raw.get("damping", MISSING),
                           U.ROT_DAMPING if rot else U.LIN_DAMPING, default=0.0, nonnegative=True)
            rest = r.quantity(p + ("rest",), raw.get("rest", MISSING), U.ANGLE if rot else U.LENGTH, default=0.0)
            if None not in (k, c, rest):
                out.append(SpringDamper(name, joint, k, c, rest))
        return out

    # -- motors ----------------------------------------------------------------
    def _catalog(self, p, name):
        """Raw fields of a catalogue entry, or None (issue recorded)."""
        r = self.r
        if not isinstance(name, str) or not is_identifier(name.replace("-", "_")):
            r.error(p, f"catalog entry must be a plain name, got {name!r}")
            return None
        if len(name) > MAX_CATALOG_NAME:
            r.error(p, f"catalog entry name is {len(name)} characters long; at most {MAX_CATALOG_NAME}")
            return None
        for folder in self.catalog_dirs:
            path = folder / f"{name}.yaml"
            if path.is_file():
                # a broken entry's problems join the spec's (located in the entry's file), once
                # however many motors name it: the spec's own problems are still all reported
                try:
                    doc = load_document(path)
                except SpecError as exc:
                    self._report_catalog(path, exc.issues)
                    return None
                sub = Reader(doc)
                sub.mapping((), doc.data, required=("format",), optional=CATALOG_ONLY_KEYS + tuple(MOTOR_FIELDS))
                if isinstance(doc.data, dict) and doc.data.get("format") not in (MOTOR_FORMAT, None):
                    sub.error(("format",), f"a motor catalogue entry has format '{MOTOR_FORMAT}'")
                if sub.issues:
                    self._report_catalog(path, sub.issues)
                    return None
                return doc
        known = sorted({f.stem for d in self.catalog_dirs if d.is_dir() for f in d.glob("*.yaml") if f.is_file()})
        from emdyn.spec.reader import suggestion
        r.error(p, f"no motor catalogue entry '{name}'{suggestion(name, known)}")
        return None

    def _report_catalog(self, path, issues) -> None:
        """Add a catalogue file's problems to the spec's, the first time the file is named."""
        key = str(path.resolve())
        if key not in self.reported_catalogs:
            self.reported_catalogs.add(key)
            self.r.issues.extend(issues)

    def _motors(self, entries, joint_types):
        r, out = self.r, []
        driven = {}
        for name, raw in entries.items():
            p = ("motors", name)
            if r.mapping(p, raw, required=("joint", "driver", "input"), optional=MOTOR_KEYS) is None:
                continue
            cat_doc = self._catalog(p + ("catalog",), raw["catalog"]) if "catalog" in raw else None
            catalog_failed = "catalog" in raw and cat_doc is None
            joint = r.reference(p + ("joint",), raw.get("joint", MISSING), list(joint_types), "joint")
            if joint is not None and joint_types[joint] == CUT_JOINT:
                r.error(p + ("joint",), _cut_joint_message("a motor", joint, joint_types))
            elif joint is not None and joint_types[joint] == MIMIC_JOINT:
                r.error(p + ("joint",), f"'{joint}' is a mimic joint (its coordinate is another joint's): drive the "
                        "joint it mimics")
            elif joint is not None and joint_types[joint] in JOINT_TYPES:
                if joint_types[joint] not in ("revolute", "prismatic"):
                    r.error(p + ("joint",), f"a motor drives a revolute or prismatic joint; '{joint}' is "
                            f"{joint_types[joint]}")
                elif joint in driven:
                    r.error(p + ("joint",), f"joint '{joint}' is already driven by motor '{driven[joint]}'")
                else:
                    driven[joint] = name
            vals = {}
            linear = joint is not None and joint_types.get(joint) == "prismatic"
            for key, (dim, check) in MOTOR_FIELDS.items():
                kw = {check: True}
                if key == "gear" and linear:  # motor rad per metre of travel
                    dim = U.LINEAR_GEAR
                if key in raw:
                    vals[key] = r.quantity(p + (key,), raw[key], dim, **kw)
                elif key == "gear" and self.urdf is not None and joint in self.urdf.reductions:
                    # the URDF's <transmission> says the reduction (recorded among the defaults)
                    vals[key] = r.quantity(p + (key,), MISSING, dim, default=self.urdf.reductions[joint])
                elif cat_doc is not None and key in cat_doc.data:
                    sub = Reader(cat_doc)
                    vals[key] = sub.quantity((key,), cat_doc.data[key], dim, **kw)
                    r.issues.extend(i for i in sub.issues if i not in r.issues)  # once per catalogue file
                elif key == "friction_smoothing":
                    vals[key] = r.quantity(p + (key,), MISSING, dim, default=DEFAULT_FRICTION_SMOOTHING)
                elif key in ("damping", "static_friction", "rotor_inertia"):
                    vals[key] = r.quantity(p + (key,), MISSING, dim, default=0.0)
                else:
                    if not catalog_failed:  # else already reported: the catalogue is unknown
                        where = f" (not in catalogue entry '{raw['catalog']}')" if cat_doc is not None else ""
                        r.error(p, f"missing motor field '{key}' [{dim.si}]{where}")
                    vals[key] = None
            command = r.choice(p + ("command",), raw.get("command", MISSING), ("voltage", "torque"),
                               default="voltage")
            driver = self._driver(p + ("driver",), raw.get("driver", MISSING), vals.get("bus_voltage"))
            # an invalid command is reported at it: the input's unit cannot be checked then;
            # a missing input is reported by the mapping check above
            # a commanded "torque" on a prismatic joint is a force [N] (the gear is in rad/m)
            effort = U.FORCE if linear else U.TORQUE
            inp = None if command is None or "input" not in raw else self._input(
                p + ("input",), raw["input"], effort if command == "torque" else U.VOLTAGE)
            if joint is None or driver is None or inp is None or any(v is None for v in vals.values()):
                continue
            out.append(Motor(name=name, joint=joint, driver=driver, input=inp, command=command,
                             catalog=str(raw.get("catalog", "")), **vals))
        return out

    def _driver(self, p, raw, bus):
        r = self.r
        if isinstance(raw, str):
            raw = {"type": raw}
        if r.mapping(p, raw, required=("type",),
                     optional=("type", "gain", "sense_resistance", "saturation_width")) is None:
            return None
        dtype = r.choice(p + ("type",), raw.get("type", MISSING), DRIVER_TYPES, reported=True)
        if dtype == "voltage":
            for key in ("gain", "sense_resistance", "saturation_width"):
                if key in raw:
                    r.error(p + (key,), f"a voltage driver has no '{key}' (that is current_feedback's)")
            return Driver("voltage")
        if dtype != "current_feedback":
            return None
        gain = r.quantity(p + ("gain",), raw.get("gain", MISSING), U.DIMENSIONLESS, positive=True)
        r1 = r.quantity(p + ("sense_resistance",), raw.get("sense_resistance", MISSING), U.RESISTANCE, positive=True)
        width_default = DEFAULT_SATURATION_FRACTION * bus if bus else 1.0
        width = r.quantity(p + ("saturation_width",), raw.get("saturation_width", MISSING), U.VOLTAGE,
                           default=width_default, positive=True)
        if None in (gain, r1, width):
            return None
        return Driver("current_feedback", gain, r1, width)

    def _input(self, p, raw, dim):
        r = self.r
        if isinstance(raw, bool):
            r.error(p, "an input is a number, an expression of t, or a mapping with 'type'")
            return None
        if isinstance(raw, (int, float)):
            v = r.quantity(p, raw, dim)
            return None if v is None else ConstantInput(v)
        if isinstance(raw, str):
            if not U.is_quantity_text(raw):
                return self._expression(p, raw)
            # a number with a unit: checked as every quantity is (dimension, finite, size),
            # not parsed again as an expression, whose error would be about syntax
            others = (U.TORQUE, U.FORCE) if dim is U.VOLTAGE else (U.VOLTAGE,)
            other = next((d for d in others if U.unit_text(raw) and U.is_quantity_text(raw, dim=d)), None)
            if other is not None:  # ('12', no unit, is either: SI in the command's unit)
                r.error(p, f"'{raw}' is a {other.name}, and this motor's command is a {dim.name}: set "
                        f"`command: {'voltage' if other is U.VOLTAGE else 'torque'}` to give the input as a "
                        f"{other.name}")
                return None
            v = r.quantity(p, raw, dim)
            return None if v is None else ConstantInput(v)
        if r.mapping(p, raw, required=("type",), optional=("type",) + sum(INPUT_KEYS.values(), ())) is None:
            return None
        kind = r.choice(p + ("type",), raw.get("type", MISSING), tuple(INPUT_KEYS), reported=True)
        if kind is None:
            return None
        for key in raw:
            if key != "type" and key not in INPUT_KEYS[kind]:
                r.error(p + (key,), f"a {kind} input has no field '{key}'; it takes {list(INPUT_KEYS[kind])}")
        g = lambda key: raw.get(key, MISSING)
        if kind == "constant":
            v = r.quantity(p + ("value",), g("value"), dim)
            return None if v is None else ConstantInput(v)
        if kind == "step":
            times = r.number_list(p + ("times",), g("times"), U.TIME)
            levels = r.number_list(p + ("levels",), g("levels"), dim)
            initial = r.quantity(p + ("initial",), g("initial"), dim, default=0.0)
            if times is None or levels is None or initial is None:
                return None
            if len(times) != len(levels):
                r.error(p + ("levels",), f"{len(levels)} levels for {len(times)} times; give one level per time")
                return None
            if any(b <= a for a, b in zip(times, times[1:])):
                r.error(p + ("times",), "step times must be strictly increasing")
                return None
            return StepInput(times, levels, initial)
        if kind == "table":
            return self._table(p, raw, dim)
        if kind in ("sine", "cosine"):
            amp = r.quantity(p + ("amplitude",), g("amplitude"), dim)
            freq = r.quantity(p + ("frequency",), g("frequency"), U.FREQUENCY, nonnegative=True)
            phase = r.quantity(p + ("phase",), g("phase"), U.ANGLE, default=0.0)
            offset = r.quantity(p + ("offset",), g("offset"), dim, default=0.0)
            if None in (amp, freq, phase, offset):
                return None
            return SineInput(amp, freq, phase, offset, "sin" if kind == "sine" else "cos")
        text = r.string(p + ("expression",), g("expression"))
        return None if text is None else self._expression(p + ("expression",), text)

    def _expression(self, p, text):
        from emdyn.spec.expressions import evaluate, parse_expression
        try:
            expr = parse_expression(text)
        except ExpressionError as exc:
            self.r.error(p, f"invalid input expression: {exc}")
            return None
        with np.errstate(all="ignore"):  # the value is the message; numpy's warning is not
            start = float(np.asarray(evaluate(expr, np.array([0.0]), 1)).ravel()[0])
        if not math.isfinite(start):
            # refused here, where its field can be named: an input that is NaN everywhere
            # ('sqrt(-1)') would otherwise fail the run as a residual failure naming no input
            self.r.error(p, f"the input is {start} at t = 0 s; it must be a finite number of t")
            return None
        return ExpressionInput(text)

    def _table(self, p, raw, dim):
        r = self.r
        interp = r.choice(p + ("interpolation",), raw.get("interpolation", MISSING), ("linear", "hold"),
                          default="linear")
        if "csv" in raw:
            if "times" in raw or "values" in raw:
                r.error(p, "give either 'csv' or inline 'times'/'values', not both")
                return None
            csv_path = r.local_file(p + ("csv",), raw["csv"], "the table file")
            if csv_path is None:
                return None
            try:
                times, values = read_table_csv(csv_path)
            except TableFileError as exc:
                r.error(p + ("csv",), str(exc))
                return None
            source = str(raw["csv"])
        else:
            times = r.number_list(p + ("times",), raw.get("times", MISSING), U.TIME)
            values = r.number_list(p + ("values",), raw.get("values", MISSING), dim)
            source = ""
        if times is None or values is None or interp is None:
            return None
        if len(times) != len(values):
            r.error(p, f"{len(values)} values for {len(times)} times")
            return None
        if any(b <= a for a, b in zip(times, times[1:])):
            r.error(p + ("times",), "table times must be strictly increasing")
            return None
        return TableInput(times, values, interp, source)


#: Largest table file read [bytes]: a 3-hour log at 1 kHz is ~0.5 GB of text; a spec's
#: input is far shorter, and a size check keeps a wrong path (a device, a data dump)
#: from being read without end.
MAX_TABLE_BYTES = 64 * 2**20


class TableFileError(ValueError):
    """A table file that cannot be an input: the message names the file and the line."""


def read_table_csv(path: Path) -> tuple[tuple, tuple]:
    """Times [s] and values [SI] of a two-column CSV table (an optional header line,
    ``#`` comments and blank lines skipped).

    Raises
    ------
    TableFileError
        Not a readable regular file, larger than MAX_TABLE_BYTES, not UTF-8, no data
        rows, a row without exactly two numbers, or a value that is not finite or is
        beyond |MAX_MAGNITUDE|.
    """
    try:
        if not path.is_file():
            raise TableFileError(f"'{path}' is not a file")
        size = path.stat().st_size
        if size > MAX_TABLE_BYTES:
            raise TableFileError(f"'{path}' is {size / 2**20:.0f} MiB; a table file is at most "
                                 f"{MAX_TABLE_BYTES // 2**20} MiB")
        data = path.read_bytes()
    except OSError as exc:
        raise TableFileError(f"cannot read '{path}': {exc.strerror}") from None
    try:
        text = data.decode("utf-8-sig")  # (-sig: a spreadsheet's "CSV UTF-8" starts with a byte-order mark)
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise TableFileError(f"'{path}' line {line}: not UTF-8 text") from None
    rows = [(k, row) for k, row in enumerate(csv.reader(text.splitlines()), start=1)
            if row and any(cell.strip() for cell in row) and not row[0].lstrip().startswith("#")]
    if rows and all(_HEADER_CELL.fullmatch(cell.strip()) for cell in rows[0][1]):
        rows = rows[1:]  # a header line: names, not numbers (0x1 is neither, and is refused)
    if not rows:
        raise TableFileError(f"'{path}' has no data rows (t [s], value [SI])")
    times, values = [], []
    for k, row in rows:
        cells = [cell.strip() for cell in row]
        # the cells are not quoted back: the file may be anything (a wrong path, a secret)
        if len(cells) != 2:
            raise TableFileError(f"'{path}' line {k}: expected two numbers (t [s], value [SI]), got "
                                 f"{len(cells)} cells")
        bad = [i + 1 for i, c in enumerate(cells) if not _is_number(c)]
        if bad:
            raise TableFileError(f"'{path}' line {k}: cell {bad[0]} is not a decimal number (t [s], value [SI])")
        t, v = float(cells[0]), float(cells[1])
        if not (math.isfinite(t) and math.isfinite(v)) or max(abs(t), abs(v)) > MAX_MAGNITUDE:
            raise TableFileError(f"'{path}' line {k}: {cells[0]}, {cells[1]} must be finite numbers within "
                                 f"{MAX_MAGNITUDE:g}")
        times.append(t)
        values.append(v)
    return tuple(times), tuple(values)


#: A CSV cell that is a number: decimal digits, an optional exponent (no hexadecimal, no
#: digit-group underscores, which Python's float() would take: '1_0' is 10).
_NUMBER_CELL = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
#: A header cell: a name, such as t, time, "m1.vin [V]".
_HEADER_CELL = re.compile(r"[A-Za-z_][\w .\[\]()/*^-]*")


def _is_number(text: str) -> bool:
    return _NUMBER_CELL.fullmatch(text) is not None
