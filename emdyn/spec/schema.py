"""The validated, SI-resolved spec: frozen plain data handed to the model builder.

Nothing here knows YAML or CasADi. Every number is SI; every vector a tuple of
floats; every rotation a row-major 3x3 tuple. Frame conventions:

- Each body has its own frame; ``com``, ``inertia``, markers and shapes are expressed
  in it.
- A joint connects a parent body frame P to a child body frame C through a joint frame:
  ``parent_frame`` is the pose of the joint frame J in P, ``child_frame`` the pose of
  the joint's moving frame J' in C. The joint's motion is J -> J' (rotation about or
  translation along ``axis``, given in J); so the child's pose in the parent is
  ``T_PC(q) = parent_frame * M(q) * child_frame^-1``.
- ``world`` is the fixed root body (no mass).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

Vec3 = tuple  # (x, y, z) floats
Mat3 = tuple  # ((r00, r01, r02), (r10, ...), (...)) floats

IDENTITY3: Mat3 = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
ZERO3: Vec3 = (0.0, 0.0, 0.0)
WORLD = "world"

JOINT_TYPES = ("revolute", "prismatic", "fixed", "free")
#: Configuration and velocity sizes per joint type. A free joint's q is position (3)
#: then a unit quaternion (w, x, y, z); its v is the child's angular then linear
#: velocity, both in the child frame.
JOINT_NQ = {"revolute": 1, "prismatic": 1, "fixed": 0, "free": 7}
JOINT_NV = {"revolute": 1, "prismatic": 1, "fixed": 0, "free": 6}

DRIVER_TYPES = ("voltage", "current_feedback")
MODES = ("motor", "ideal")
#: Loop-closure formulations: Gear-Gupta-Leimkuhler stabilized index 2 (Phi = 0 and
#: Phi_q v = 0 with a second multiplier), or the seed's tangent-space form (Eq. 11, 21).
INDEX_REDUCTIONS = ("stabilized", "tangent_space")
#: A motor's numeric fields and the check each value must pass (the loader applies them to
#: the spec, parameter overrides to the values that replace them).
MOTOR_FIELD_CHECKS = {
    "Ka": "positive", "Kb": "positive", "Ra": "positive", "La": "nonnegative",
    "rotor_inertia": "nonnegative", "damping": "nonnegative", "static_friction": "nonnegative",
    "friction_smoothing": "positive", "peak_current": "positive", "bus_voltage": "positive", "gear": "nonzero",
}


@dataclass(frozen=True)
class Frame:
    """A pose: ``position`` [m] of the frame origin and ``rotation`` (columns = frame axes)."""

    position: Vec3 = ZERO3
    rotation: Mat3 = IDENTITY3


@dataclass(frozen=True)
class Shape:
    """A primitive solid for inertia and drawing.

    Attributes
    ----------
    kind : {"box", "cylinder", "sphere", "rod"}
    size : tuple of float
        box: (lx, ly, lz) [m]; cylinder: (radius, length) [m]; sphere: (radius,) [m];
        rod: (length,) [m] (a thin rod, no transverse extent).
    axis : int
        cylinder and rod: 0, 1 or 2, the body axis the length lies along.
    center : Vec3
        Centre of the solid in the body frame [m].
    """

    kind: str
    size: tuple
    axis: int = 0
    center: Vec3 = ZERO3


@dataclass(frozen=True)
class Marker:
    """A named point on a body, reported as ``<name>.x|y|z`` in world coordinates [m]."""

    name: str
    body: str
    position: Vec3


@dataclass(frozen=True)
class Body:
    """A rigid body.

    Attributes
    ----------
    mass : float
        [kg]
    com : Vec3
        Centre of mass in the body frame [m].
    inertia : Mat3
        Inertia tensor about the centre of mass, body axes [kg m^2].
    shape : Shape or None
        The solid the inertia came from, kept for drawing.
    markers : tuple of Marker
    inertia_from_shape : bool
        The inertia is the shape's for the mass (none given): an override of the mass
        scales it too.
    """

    name: str
    mass: float
    com: Vec3
    inertia: Mat3
    shape: Shape | None = None
    markers: tuple = ()
    inertia_from_shape: bool = False


@dataclass(frozen=True)
class JointLimits:
    """Limits of a joint (URDF ``<limit>``): reported, used as bounds, never a model clamp.

    Attributes
    ----------
    position : tuple of float or None
        (lower, upper) [rad or m].
    velocity : float or None
        Largest |qd| [rad/s or m/s].
    effort : float or None
        Largest |joint torque| [N m] or |force| [N].
    """

    position: tuple | None = None
    velocity: float | None = None
    effort: float | None = None


@dataclass(frozen=True)
class Mimic:
    """An exact coupling to another joint (URDF ``<mimic>``): ``q = multiplier * q_joint +
    offset``. The mimic joint adds no coordinate; its motion subspace acts through the
    coordinate of ``joint``."""

    joint: str
    multiplier: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True)
class Joint:
    """A joint of the kinematic tree (seed Eq. 1-3: relative coordinates).

    Attributes
    ----------
    type : {"revolute", "prismatic", "fixed", "free"}
    axis : Vec3
        Unit axis in the joint frame (revolute, prismatic).
    q0, qd0 : tuple of float
        Initial position [rad or m; free: x y z qw qx qy qz] and velocity.
    locked : bool
        Held at ``q0``: contributes no coordinate (the seed locks motor 1's joint).
    cut : bool
        A cut joint (seed Eq. 5): it closes a kinematic loop between two bodies already
        in the tree and enters as constraints Phi(q) = 0 with Lagrange multipliers
        instead of coordinates.
    """

    name: str
    type: str
    parent: str
    child: str
    axis: Vec3
    parent_frame: Frame
    child_frame: Frame
    q0: tuple
    qd0: tuple
    locked: bool = False
    cut: bool = False
    limits: JointLimits | None = None
    mimic: Mimic | None = None


@dataclass(frozen=True)
class SpringDamper:
    """Linear (prismatic) or rotational (revolute) spring-damper acting on one joint.

    Generalized force ``-stiffness (q - rest) - damping qd`` [N m or N].
    """

    name: str
    joint: str
    stiffness: float
    damping: float
    rest: float


@dataclass(frozen=True)
class JointFriction:
    """Joint-side viscous and Coulomb friction (URDF ``<dynamics damping friction>``).

    Generalized force ``-viscous qd - coulomb tanh(qd / smoothing)`` [N m or N].

    Attributes
    ----------
    viscous : float
        [N m s/rad or N s/m].
    coulomb : float
        [N m or N].
    smoothing : float
        Joint rate [rad/s or m/s] over which the Coulomb term's sign is smoothed.
    """

    name: str
    joint: str
    viscous: float
    coulomb: float
    smoothing: float


@dataclass(frozen=True)
class Driver:
    """The motor driver (seed Fig. 2, Eq. 23-24).

    Attributes
    ----------
    type : {"voltage", "current_feedback"}
        ``voltage``: the input is the terminal voltage. ``current_feedback``: amplifier
        output ``A (V_in - R1 I)``, smoothly limited to +-bus voltage, drives the sense
        resistor R1 and the armature in series.
    gain : float
        A (dimensionless); current_feedback only.
    sense_resistance : float
        R1 [ohm]; current_feedback only.
    saturation_width : float
        Width [V] of the smooth corner of the +-bus-voltage limit.
    """

    type: str
    gain: float = 0.0
    sense_resistance: float = 0.0
    saturation_width: float = 0.0


@dataclass(frozen=True)
class ConstantInput:
    value: float


@dataclass(frozen=True)
class StepInput:
    """``initial`` before ``times[0]``; ``levels[i]`` from ``times[i]`` on."""

    times: tuple
    levels: tuple
    initial: float = 0.0


@dataclass(frozen=True)
class TableInput:
    """Tabulated input; ``interpolation`` is "linear" or "hold"; constant outside."""

    times: tuple
    values: tuple
    interpolation: str = "linear"
    source: str = ""


@dataclass(frozen=True)
class SineInput:
    """``offset + amplitude * f(2 pi frequency t + phase)`` with f = sin or cos."""

    amplitude: float
    frequency: float
    phase: float = 0.0
    offset: float = 0.0
    kind: str = "sin"


@dataclass(frozen=True)
class ExpressionInput:
    """An arithmetic expression of ``t`` [s] in the whitelisted grammar of
    :mod:`emdyn.spec.expressions`."""

    text: str


@dataclass(frozen=True)
class Motor:
    """A DC motor with gear and driver on one joint (seed Eq. 13-15, Table II).

    Attributes
    ----------
    Ka : float
        Back-EMF constant [V s/rad] (seed's "voltage constant").
    Kb : float
        Torque constant [N m/A].
    Ra, La : float
        Armature resistance [ohm] and inductance [H].
    rotor_inertia : float
        [kg m^2], motor side; reflected to the joint as ``gear**2 * rotor_inertia``.
    damping : float
        Viscous damping [N m s/rad], motor side.
    static_friction : float
        Coulomb friction [N m], motor side, smoothed as ``tanh(w / friction_smoothing)``.
    friction_smoothing : float
        Motor speed [rad/s] over which the friction sign is smoothed.
    peak_current : float
        [A], a limit for reports and optimization (not a model clamp).
    bus_voltage : float
        [V], the driver's output limit.
    gear : float
        Ratio N: motor speed = N * joint rate; joint torque = N * motor torque (on a
        prismatic joint N is in rad/m and the joint effort a force).
    command : {"voltage", "torque"}
        ``torque``: the input's values are joint torques [N m] (forces [N] on a prismatic
        joint) converted to V_in by the driver's ideal gain (seed Eq. 24) with this spec's
        numbers.
    """

    name: str
    joint: str
    Ka: float
    Kb: float
    Ra: float
    La: float
    rotor_inertia: float
    damping: float
    static_friction: float
    friction_smoothing: float
    peak_current: float
    bus_voltage: float
    gear: float
    driver: Driver
    input: object
    command: str = "voltage"
    catalog: str = ""


@dataclass(frozen=True)
class Spec:
    """A whole validated system.

    Attributes
    ----------
    mode : {"motor", "ideal"}
        ``ideal`` replaces every motor (circuit, rotor, friction) by the joint torque its
        command asks for: the seed's "user-specified torque" model.
    defaults : tuple of str
        Field paths whose values were filled from documented defaults.
    warnings : tuple of str
        Non-fatal findings (e.g. Ka != Kb).
    """

    name: str
    file: str
    format: str
    gravity: Vec3
    bodies: tuple
    joints: tuple
    force_elements: tuple = ()
    motors: tuple = ()
    mode: str = "motor"
    index_reduction: str = "stabilized"
    flexible: tuple = ()      # emdyn.spec.flexible.Expansion of each flexible body
    defaults: tuple = ()
    #: What the spec's sources said that the model does not keep (a URDF's visuals, ...),
    #: and the bodies merged into their parents: "<where>: <what>".
    dropped: tuple = ()
    warnings: tuple = field(default=(), compare=False)

    def body(self, name: str) -> Body:
        return next(b for b in self.bodies if b.name == name)

    def joint(self, name: str) -> Joint:
        return next(j for j in self.joints if j.name == name)

    @property
    def tree_joints(self) -> tuple:
        """Joints of the kinematic tree (every joint but the cut joints)."""
        return tuple(j for j in self.joints if not j.cut)

    @property
    def cut_joints(self) -> tuple:
        return tuple(j for j in self.joints if j.cut)

    def with_index_reduction(self, method: str) -> Spec:
        """The same system with another loop-closure formulation."""
        if method not in INDEX_REDUCTIONS:
            raise ValueError(f"index_reduction must be one of {INDEX_REDUCTIONS}, got {method!r}")
        return replace(self, index_reduction=method)

    def with_mode(self, mode: str) -> Spec:
        """The same system with motors (``"motor"``) or ideal torques (``"ideal"``)."""
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        return replace(self, mode=mode)
