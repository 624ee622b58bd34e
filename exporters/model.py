"""The Model: one neutral, typed description of a body (links, joints, DoFs,
inertials, geometry, muscles). SI units, SDF-like frames; see docs/model.md."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal, Union

import numpy as np

from scan2sim.errors import UserError

from .transforms import IDENTITY, Pose, inertia_matrix

WORLD = "world"
"""Reserved parent name: a joint whose parent is WORLD tethers the model to the world."""


class ModelError(UserError, ValueError):
    """A model (or a file describing one) is invalid. `problems` lists each as (path, message)."""

    def __init__(self, problems, source: str | None = None):
        if isinstance(problems, str):
            problems = [("", problems)]
        self.problems = list(problems)
        self.source = source
        super().__init__(self._text())

    def _text(self) -> str:
        lines = [f"{p}: {m}" if p else m for p, m in self.problems]
        where = f"{self.source}: " if self.source else ""
        if len(lines) == 1:
            return where + lines[0]
        return where + f"{len(lines)} problems:\n  " + "\n  ".join(lines)


@dataclass
class Material:
    name: str = "default"
    rgba: tuple[float, float, float, float] = (0.8, 0.8, 0.8, 1.0)


@dataclass
class Mesh:
    """A triangle mesh file. `path` is absolute in memory, relative to the model
    directory on disk; `scale` maps file units to model units per axis."""

    path: str
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)


@dataclass
class Box:
    size: tuple[float, float, float]


@dataclass
class Sphere:
    radius: float


@dataclass
class Cylinder:
    """Along the local z axis."""

    radius: float
    length: float


@dataclass
class Capsule:
    """A cylinder of `length` along local z with hemispherical caps of `radius`."""

    radius: float
    length: float


Geometry = Union[Mesh, Box, Sphere, Cylinder, Capsule]


@dataclass
class Visual:
    name: str
    geometry: Geometry
    pose: Pose = IDENTITY
    material: Material | None = None


@dataclass
class Contact:
    """How a collision shape touches others. A None field leaves the engine's default;
    each format writes what it has a field for and carries the rest in its metadata."""
    contype: int = 1
    conaffinity: int = 1
    """Collision bitmasks, as MuJoCo's: two shapes collide when the contype of either
    shares a bit with the conaffinity of the other; 0 and 0 collide with nothing."""
    torsional: float | None = None
    """Torsional (spinning) friction coefficient, m."""
    rolling: float | None = None
    """Rolling friction coefficient, m."""
    restitution: float | None = None
    """Coefficient of restitution, 0 to 1 (SDF bounce, PyBullet restitution)."""
    stiffness: float | None = None
    """Contact stiffness, N/m (SDF ODE kp, PyBullet contactStiffness)."""
    damping: float | None = None
    """Contact damping, N s/m (SDF ODE kd, PyBullet contactDamping)."""
    solref: tuple[float, float] | None = None
    """MuJoCo's solver reference: (time constant s, damping ratio), or negative
    (-stiffness, -damping) per unit mass."""
    solimp: tuple[float, ...] | None = None
    """MuJoCo's solver impedance: dmin, dmax, width (m), midpoint, power."""
    condim: int | None = None
    """Contact dimensionality (MuJoCo: 1, 3, 4 or 6)."""
    margin: float | None = None
    """Distance (m) at which contacts become active."""

    @property
    def collides(self) -> bool:
        return bool(self.contype or self.conaffinity)

    def is_default(self) -> bool:
        return self == Contact()


CONTACT_FIELDS = ("contype", "conaffinity", "torsional", "rolling", "restitution", "stiffness", "damping", "solref",
                  "solimp", "condim", "margin")


def shared_contact(collisions, fields: tuple[str, ...] = CONTACT_FIELDS) -> dict[str, object]:
    """The `fields` set (not None) and equal on every one of `collisions`: what a
    format or engine that holds contact per link can take. "friction" is the sliding
    coefficient (`Collision.friction`)."""
    out = {}
    for f in fields:
        values = {c.friction if f == "friction" else getattr(c.contact, f) for c in collisions}
        if len(values) == 1 and None not in values:
            out[f] = values.pop()
    return out


def contact_to_dict(c: Contact, fields: tuple[str, ...] = CONTACT_FIELDS) -> dict:
    """The `fields` of `c` that differ from the defaults (JSON-ready)."""
    default = Contact()
    out = {}
    for k in fields:
        v = getattr(c, k)
        if v != getattr(default, k):
            out[k] = list(v) if isinstance(v, tuple) else v
    return out


def contact_from_dict(d: dict, base: Contact | None = None) -> Contact:
    """`base` (default: the defaults) with the fields of `d`; ValueError with a sentence
    for an unknown field or a value of the wrong kind."""
    if not isinstance(d, dict):
        raise ValueError("a contact is not an object")
    out = Contact() if base is None else base
    values = {}
    for k, v in d.items():
        if k not in CONTACT_FIELDS:
            raise ValueError(f"unknown contact property {k!r}")
        if k in ("contype", "conaffinity", "condim"):
            if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 0):
                raise ValueError(f"contact {k} must be a whole number >= 0, not {v!r}")
        elif k in ("solref", "solimp"):
            n = 2 if k == "solref" else 5
            if v is not None and (not isinstance(v, (list, tuple)) or not 1 <= len(v) <= n
                                  or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                             and math.isfinite(x) for x in v)):
                raise ValueError(f"contact {k} must be up to {n} finite numbers, not {v!r}")
            v = None if v is None else tuple(float(x) for x in v)
        elif v is not None:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ValueError(f"contact {k} must be a finite number >= 0, not {v!r}")
            v = float(v)
        values[k] = v
    return replace(out, **values)


@dataclass
class Collision:
    name: str
    geometry: Geometry
    pose: Pose = IDENTITY
    friction: float | None = None
    """Sliding (Coulomb) friction coefficient; None leaves the engine's default."""
    contact: Contact = field(default_factory=Contact)


@dataclass
class Inertial:
    """Mass (kg), centre of mass in the link frame (m), and the inertia tensor
    (kg m^2) about the centre of mass, in axes parallel to the link frame."""

    mass: float
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)
    inertia: tuple[float, float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    """(ixx, iyy, izz, ixy, ixz, iyz)"""

    @property
    def tensor(self) -> np.ndarray:
        return inertia_matrix(*self.inertia)

    @classmethod
    def from_tensor(cls, mass: float, com, tensor) -> "Inertial":
        t = np.asarray(tensor, dtype=float)
        t = 0.5 * (t + t.T)
        return cls(float(mass), tuple(float(v) for v in com),
                   (t[0, 0], t[1, 1], t[2, 2], t[0, 1], t[0, 2], t[1, 2]))

    def rotated(self, rotation) -> "Inertial":
        """The same body seen from a frame rotated by `rotation` (old axes -> new axes)."""
        r = np.asarray(rotation, dtype=float)
        return Inertial.from_tensor(self.mass, r @ np.asarray(self.com), r @ self.tensor @ r.T)


DofType = Literal["hinge", "slide"]
CurveKind = Literal["constant", "linear", "polynomial", "spline", "piecewise_linear"]


@dataclass
class Curve:
    """y = scale * f(x), a function of one coordinate (OpenSim's Constant, LinearFunction,
    PolynomialFunction, SimmSpline, PiecewiseLinearFunction, each optionally inside a
    MultiplierFunction). `coefficients`: constant (c,); linear (slope, intercept);
    polynomial highest power first. `x`, `y`: the knots of a spline or piecewise-linear
    function. Evaluated by `scan2sim.exporters.curves`."""

    kind: CurveKind
    coefficients: tuple[float, ...] = ()
    x: tuple[float, ...] = ()
    y: tuple[float, ...] = ()
    scale: float = 1.0


@dataclass
class Coupling:
    """A quantity that follows a coordinate: value = curve(value of `coordinate`, a DoF
    name). With no coordinate the curve must be a constant."""

    curve: Curve
    coordinate: str | None = None


@dataclass
class Dof:
    """One degree of freedom. `axis` is in the joint frame; angles in rad,
    lengths in m. None for a limit means unlimited."""

    name: str
    type: DofType = "hinge"
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    lower: float | None = None
    upper: float | None = None
    effort: float | None = None
    velocity: float | None = None
    damping: float = 0.0
    stiffness: float = 0.0
    spring_reference: float = 0.0
    armature: float = 0.0
    friction: float = 0.0
    default: float = 0.0
    """The value a model starts at and moment arms are computed about (OpenSim's default_value)."""
    coupling: Coupling | None = None
    """Set: the DoF is not free but follows another (a knee's translations follow its angle,
    OpenSim's CustomJoint functions and CoordinateCouplerConstraint)."""

    @property
    def limited(self) -> bool:
        return self.lower is not None and self.upper is not None


@dataclass
class Joint:
    """Connects `parent` (a link name or WORLD) to `child`. Its frame sits at the
    rotation centre, given relative to the child link; its DoFs act in order,
    parent side first. No DoFs means a fixed joint."""

    name: str
    parent: str
    child: str
    dofs: list[Dof] = field(default_factory=list)
    pose: Pose = IDENTITY

    @property
    def is_fixed(self) -> bool:
        return not self.dofs


@dataclass
class Link:
    name: str
    pose: Pose = IDENTITY
    """In the model frame, at the zero pose."""
    inertial: Inertial | None = None
    visuals: list[Visual] = field(default_factory=list)
    collisions: list[Collision] = field(default_factory=list)


@dataclass
class MusclePoint:
    """A point of a muscle's path. Fixed by default; with `coordinate` and `active_range`
    a conditional point, in the path only while that DoF is inside the range; with
    `motion` a moving point whose x, y, z each follow a DoF (None: the axis keeps
    `position`)."""

    link: str
    """A link name, or WORLD for a point fixed in the world."""
    position: tuple[float, float, float]
    """In the link frame."""
    coordinate: str | None = None
    active_range: tuple[float, float] | None = None
    motion: tuple[Coupling | None, Coupling | None, Coupling | None] | None = None

    @property
    def kind(self) -> Literal["fixed", "conditional", "moving"]:
        if self.motion is not None:
            return "moving"
        return "conditional" if self.active_range is not None else "fixed"


WrapShape = Literal["sphere", "cylinder", "ellipsoid", "torus"]


@dataclass
class WrapSurface:
    """A smooth obstacle muscle paths wrap over, fixed to a link. `dimensions`: sphere
    (radius,); cylinder (radius, length) along local z; ellipsoid (semi-axes a, b, c);
    torus (inner radius: the tube's, outer radius: of the circle through the tube's middle)
    about local z. `quadrant` limits the side the path
    may pass: "all", or "+x", "-x", "+y", "-y", "+z", "-z" in the surface's frame."""

    name: str
    link: str
    shape: WrapShape
    dimensions: tuple[float, ...]
    pose: Pose = IDENTITY
    quadrant: str = "all"


@dataclass
class PathWrap:
    """One wrap surface a muscle's path may wrap over, between path points `points`
    (indices into the muscle's points, inclusive; None: the whole path)."""

    surface: str
    points: tuple[int, int] | None = None


MuscleKind = Literal["millard2012", "thelen2003", "ekeberg"]
TendonKind = Literal["rigid", "elastic"]
MILLARD_CURVES = ("ActiveForceLengthCurve", "ForceVelocityCurve", "FiberForceLengthCurve", "TendonForceLengthCurve")
"""A Millard muscle's curves; its `parameters` name their properties "<curve>.<property>"."""


@dataclass
class Muscle:
    """A Hill-type muscle-tendon unit along a path of points, possibly wrapping over
    surfaces. `kind` picks the force law: Millard 2012 equilibrium, Thelen 2003, or the
    Ekeberg spring-damper; `tendon` whether the tendon stretches. `parameters` holds a
    law's own constants under their OpenSim names (Thelen's FmaxTendonStrain, ...;
    Millard's fiber_damping and curve properties such as
    "ActiveForceLengthCurve.minimum_value"); missing ones take the law's defaults."""

    name: str
    points: list[MusclePoint]
    max_isometric_force: float
    optimal_fiber_length: float
    tendon_slack_length: float
    pennation_angle: float = 0.0
    max_contraction_velocity: float = 10.0
    """In optimal fibre lengths per second."""
    wraps: list[PathWrap] = field(default_factory=list)
    kind: MuscleKind = "millard2012"
    tendon: TendonKind = "rigid"
    activation_time_constant: float = 0.01
    deactivation_time_constant: float = 0.04
    """Seconds; activation follows excitation with these (Thelen 2003's first-order dynamics)."""
    parameters: dict[str, float] = field(default_factory=dict)


@dataclass
class Model:
    name: str
    links: list[Link] = field(default_factory=list)
    joints: list[Joint] = field(default_factory=list)
    muscles: list[Muscle] = field(default_factory=list)
    meta: dict = field(default_factory=dict)
    """Free-form provenance (source file, generator, units it was read in)."""
    wrap_surfaces: list[WrapSurface] = field(default_factory=list)

    def link(self, name: str) -> Link:
        for link in self.links:
            if link.name == name:
                return link
        raise KeyError(f"no link named {name!r} in model {self.name!r}")

    def wrap_surface(self, name: str) -> WrapSurface:
        for w in self.wrap_surfaces:
            if w.name == name:
                return w
        raise KeyError(f"no wrap surface named {name!r} in model {self.name!r}")

    def dof(self, name: str) -> Dof:
        for d in self.dofs:
            if d.name == name:
                return d
        raise KeyError(f"no DoF named {name!r} in model {self.name!r}")

    @property
    def coordinates(self) -> list[Dof]:
        """The free DoFs: those no other DoF's value decides."""
        return [d for d in self.dofs if d.coupling is None]

    def joint(self, name: str) -> Joint:
        for joint in self.joints:
            if joint.name == name:
                return joint
        raise KeyError(f"no joint named {name!r} in model {self.name!r}")

    @property
    def dofs(self) -> list[Dof]:
        return [d for j in self.joints for d in j.dofs]

    @property
    def roots(self) -> list[Link]:
        """The root link of each tree, in link order: a link no joint hangs from another
        link. A model is usually one tree; an MJCF file with several bodies in its
        <worldbody> (a target, a ball, a cup) is several, each free or hanging from the
        world by its own joint."""
        moved = {j.child for j in self.joints if j.parent != WORLD}
        return [lk for lk in self.links if lk.name not in moved]

    @property
    def root(self) -> Link:
        """The root of the first tree: the body (the others are the scene's bodies)."""
        moved = {j.child for j in self.joints if j.parent != WORLD}
        root = next((lk for lk in self.links if lk.name not in moved), None)
        if root is None:
            raise ModelError(f"model {self.name!r} has no root link; every link hangs from another")
        return root

    @property
    def world_joint(self) -> Joint | None:
        """The joint from the world to the body's root (None: a free body)."""
        root = self.root.name
        return next((j for j in self.joints if j.parent == WORLD and j.child == root), None)

    @property
    def base(self) -> Literal["free", "fixed", "tethered"]:
        """free: no joint to the world; fixed: a fixed one; tethered: one with DoFs."""
        j = self.world_joint
        if j is None:
            return "free"
        return "fixed" if j.is_fixed else "tethered"

    def parent_joint(self, link_name: str) -> Joint | None:
        return next((j for j in self.joints if j.child == link_name), None)

    def child_joints(self, link_name: str) -> list[Joint]:
        return [j for j in self.joints if j.parent == link_name]

    def topological_links(self) -> list[Link]:
        """Links ordered parents first, from the root (assumes a valid tree)."""
        links = {lk.name: lk for lk in reversed(self.links)}  # the first of a name, as link() gives
        children: dict[str, list[str]] = {}
        for j in self.joints:
            children.setdefault(j.parent, []).append(j.child)
        out, stack = [], [lk.name for lk in reversed(self.roots)]
        while stack:
            name = stack.pop()
            out.append(links[name])
            stack.extend(reversed(children.get(name, [])))
        return out

    def total_mass(self) -> float:
        return float(sum(lk.inertial.mass for lk in self.links if lk.inertial))

    def center_of_mass(self) -> np.ndarray:
        """Whole-body centre of mass in the model frame, zero pose."""
        m, acc = 0.0, np.zeros(3)
        for lk in self.links:
            if lk.inertial and lk.inertial.mass > 0:
                acc += lk.inertial.mass * lk.pose.transform_point(lk.inertial.com)
                m += lk.inertial.mass
        return acc / m if m else acc

    def extent(self) -> float:
        """A body length scale: the diagonal of the box holding the link origins and
        centres of mass (never zero)."""
        pts = [lk.pose.xyz for lk in self.links]
        pts += [lk.pose.transform_point(lk.inertial.com) for lk in self.links if lk.inertial]
        if not pts:
            return 1.0
        pts = np.asarray(pts, dtype=float)
        d = float(np.linalg.norm(pts.max(0) - pts.min(0)))
        return d if d > 0 else 1.0

    def mesh_paths(self) -> list[str]:
        return sorted({g.geometry.path for lk in self.links for g in (*lk.visuals, *lk.collisions)
                       if isinstance(g.geometry, Mesh)})


def resolve_inside(base_dir: Path, reference: str, allow_outside: bool, where: str,
                   root: Path | None = None, what: str = "mesh path") -> Path:
    """An absolute path for a file reference relative to `base_dir`; refuses one that
    leaves `root` (default `base_dir`) unless allowed: a hostile model must not read
    the user's files."""
    from scan2sim.inputs import confine

    def error(message):
        return ModelError([(where, message)])
    return confine(base_dir, reference, allow_outside, what, root, error=error, folder="the model directory")
