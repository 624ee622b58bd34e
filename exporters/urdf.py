"""URDF writer and reader.

URDF has one frame per link, and it is the frame of the link's parent joint; the
Model lets a link's frame differ from its joint's (Joint.pose, relative to the
child). So each URDF link frame sits at its joint frame, the link's inertial,
visual and collision origins are re-expressed there, and the Model's Joint.pose
is kept in a <scan2sim:joint_pose> element of the joint so that the reader
recovers every link pose exactly. Conventions, custom elements and what URDF
cannot hold: docs/urdf.md."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from lxml import etree

from . import kept
from .chains import (DOF_TYPES, NOMINAL_KEY, FlatJoint, FlatLink, expand, fold, mark_dummies, merge_massless_fixed,
                     merged_note, weld_massless_base)
from .files import relative_meshes, resolve_mesh_uri
from .meta import (NAMESPACE, Meta, apply_contact_extras, apply_coupling_extras, contact_extras, coupling_extras,
                   extras_for, joint_groups)
from .model import (WORLD, Box, Capsule, Collision, Contact, Coupling, Curve, Cylinder, Dof, Inertial, Link,
                    Material, Mesh, Model, ModelError, Sphere, Visual, shared_contact)
from .sidecar import read_muscles_sidecar
from .transforms import Pose
from .units import SI, Units, from_units
from .xmlsafe import FileReader, local, parse_numbers, parse_xml
from .xmlnum import element as _sub, number as _num, vector as _vec
from .xmlwrite import write_xml_model

UNSET = 1e16
"""Written where URDF demands a number the Model does not have (effort and velocity
of a revolute or prismatic joint, the range of an unlimited prismatic joint); the
Meta block records the DoF property as null so the reader gives None back."""

_NS = f"{{{NAMESPACE}}}"
META = _NS + "meta"
ROOT_POSE = _NS + "root_pose"
JOINT_POSE = _NS + "joint_pose"
_READ = {"robot": ("link", "joint", "material", META, ROOT_POSE),
         "link": ("inertial", "visual", "collision", "contact"),
         "joint": ("origin", "parent", "child", "axis", "limit", "dynamics", "mimic", JOINT_POSE)}
"""The children of each element the reader reads; the others are kept (kept.py)."""
CAPSULE = _NS + "capsule"
FRICTION = _NS + "friction"
XACRO_NS = "http://www.ros.org/wiki/xacro"

_EXTRA_DOF_FIELDS = ("stiffness", "spring_reference", "armature")
_NULLABLE_DOF_FIELDS = ("lower", "upper", "effort", "velocity")


def _origin(parent, pose: Pose, tag: str = "origin"):
    return _sub(parent, tag, xyz=_vec(pose.xyz), rpy=_vec(pose.rpy))


def _exactly_identity(pose: Pose) -> bool:
    return pose.xyz == (0.0, 0.0, 0.0) and pose.quat == (1.0, 0.0, 0.0, 0.0)


def _rotates(pose: Pose) -> bool:
    return pose.quat != (1.0, 0.0, 0.0, 0.0)


# --- writing -----------------------------------------------------------------------------------------------


def _geometry(parent, g) -> None:
    geo = _sub(parent, "geometry")
    if isinstance(g, Mesh):
        _sub(geo, "mesh", filename=g.path, scale=_vec(g.scale))
    elif isinstance(g, Box):
        _sub(geo, "box", size=_vec(g.size))
    elif isinstance(g, Sphere):
        _sub(geo, "sphere", radius=_num(g.radius))
    elif isinstance(g, Cylinder):
        _sub(geo, "cylinder", radius=_num(g.radius), length=_num(g.length))
    elif isinstance(g, Capsule):
        # URDF has no capsule: a cylinder as long as the whole capsule keeps its reach
        # (a leg's tip still touches the ground); the marker lets our reader restore it.
        _sub(geo, "cylinder", radius=_num(g.radius), length=_num(g.length + 2 * g.radius))
        _sub(parent, CAPSULE)
    else:
        raise TypeError(f"unknown geometry {g!r}")


def _welded_base(model: Model) -> str | None:
    """The root a reader welded to the world because it was massless (weld_massless_base),
    where it still sits at the model origin: written back as it was found, a massless
    URDF root with no world link, which PyBullet fixes."""
    j = model.world_joint
    if j is None or not j.is_fixed or j.child not in model.meta.get(NOMINAL_KEY, ()) or \
            j.name != f"{j.child}_to_world" or not (model.root.pose @ j.pose).is_identity(1e-12):
        return None
    return j.child


def _write_link(robot, lk: FlatLink, offset: Pose, massless: bool = False) -> None:
    """`offset`: the Model link frame relative to the URDF link frame (the joint frame)."""
    el = _sub(robot, "link", name=lk.name)
    if massless:
        ine = _sub(el, "inertial")
        _sub(ine, "origin", xyz=_vec(offset.transform_point(lk.inertial.com)), rpy="0.0 0.0 0.0")
        _sub(ine, "mass", value="0")
        _sub(ine, "inertia", ixx="0", ixy="0", ixz="0", iyy="0", iyz="0", izz="0")
    elif lk.inertial is not None:
        i = lk.inertial
        inertia = i.rotated(offset.rotation).inertia if _rotates(offset) else i.inertia
        ixx, iyy, izz, ixy, ixz, iyz = inertia
        ine = _sub(el, "inertial")
        _sub(ine, "origin", xyz=_vec(offset.transform_point(i.com)), rpy="0.0 0.0 0.0")
        _sub(ine, "mass", value=_num(i.mass))
        _sub(ine, "inertia", ixx=_num(ixx), ixy=_num(ixy), ixz=_num(ixz), iyy=_num(iyy), iyz=_num(iyz),
             izz=_num(izz))
    for v in lk.visuals:
        ve = _sub(el, "visual", name=v.name)
        _origin(ve, offset @ v.pose)
        _geometry(ve, v.geometry)
        if v.material is not None:
            me = _sub(ve, "material", name=v.material.name)
            _sub(me, "color", rgba=_vec(v.material.rgba))
    for c in lk.collisions:
        ce = _sub(el, "collision", name=c.name)
        _origin(ce, offset @ c.pose)
        _geometry(ce, c.geometry)
        if c.friction is not None:
            _sub(ce, FRICTION, value=_num(c.friction))
    # PyBullet's own URDF extension: contact is per link there.
    shared = shared_contact(lk.collisions, ("friction",))
    held = [("lateral_friction", shared["friction"])] if shared else []
    held += [(LINK_CONTACT[f], getattr(lk.collisions[0].contact, f)) for f in link_contact(lk)]
    if held:
        contact = _sub(el, "contact")
        for tag, value in held:
            _sub(contact, tag, value=_num(value))


LINK_CONTACT = {"rolling": "rolling_friction", "torsional": "spinning_friction", "restitution": "restitution",
                "stiffness": "stiffness", "damping": "damping"}
"""Contact properties PyBullet's <contact> extension holds, per link."""


def link_contact(lk: Link) -> tuple[str, ...]:
    """The LINK_CONTACT properties a link's <contact> holds for all its collisions: those
    set and the same on each (PyBullet needs stiffness and damping together)."""
    out = list(shared_contact(lk.collisions, tuple(LINK_CONTACT)))
    if ("stiffness" in out) != ("damping" in out):
        out = [f for f in out if f not in ("stiffness", "damping")]
    return tuple(out)


def _write_joint(robot, j: FlatJoint, origin: Pose, extras: dict[str, dict]) -> None:
    d = j.dof
    el = _sub(robot, "joint", name=j.name, type=j.kind)
    _sub(el, "parent", link=j.parent)
    _sub(el, "child", link=j.child)
    _origin(el, origin)
    if not _exactly_identity(j.pose):
        _origin(el, j.pose, JOINT_POSE)
    if d is None:
        return
    _sub(el, "axis", xyz=_vec(d.axis))

    def value(prop: str, v: float | None, placeholder: float) -> str:
        if v is None:
            extras.setdefault(d.name, {})[prop] = None
            return _num(placeholder)
        return _num(v)

    if j.kind != "continuous" or d.effort is not None or d.velocity is not None:
        attrs = {}
        if j.kind != "continuous":
            attrs = dict(lower=value("lower", d.lower, -UNSET), upper=value("upper", d.upper, UNSET))
        _sub(el, "limit", **attrs, effort=value("effort", d.effort, UNSET),
             velocity=value("velocity", d.velocity, UNSET))
    _sub(el, "dynamics", damping=_num(d.damping), friction=_num(d.friction))
    if mimics(d):
        slope, intercept = d.coupling.curve.coefficients
        _sub(el, "mimic", joint=d.coupling.coordinate, multiplier=_num(slope * d.coupling.curve.scale),
             offset=_num(intercept * d.coupling.curve.scale))


def mimics(d) -> bool:
    """A coupling URDF's <mimic> holds: linear in one other DoF."""
    c = d.coupling
    return c is not None and c.coordinate is not None and c.curve.kind == "linear" and len(c.curve.coefficients) == 2


def _unique_joint_names(flat_joints: list[FlatJoint]) -> None:
    seen: set[str] = set()
    for j in flat_joints:
        if j.name in seen:
            raise ModelError(f"two URDF joints would be named {j.name!r} (URDF names a single-DoF joint after "
                             "its DoF and a fixed joint after itself); rename the joint or the DoF")
        seen.add(j.name)


def urdf_tree(model: Model, units: Units = SI) -> etree._ElementTree:
    """The URDF document for a model already expressed in `units` with final mesh paths."""
    roots = model.roots
    if len(roots) > 1:
        free = [r.name for r in roots if model.parent_joint(r.name) is None]
        if free:
            raise ModelError(f"URDF holds one tree of links, and this model has {len(roots)} top-level bodies, "
                             f"{len(free)} of them free ({', '.join(free[:3])}); write it as MJCF or SDF")
    flat_links, flat_joints = expand(model.links, model.joints)
    _unique_joint_names(flat_joints)
    by_child = {j.child: j for j in flat_joints}
    # URDF link frame = the link's joint frame; a free root keeps its own frame.
    frames = {WORLD: Pose()}
    for lk in flat_links:
        j = by_child.get(lk.name)
        frames[lk.name] = lk.pose if j is None else lk.pose @ j.pose
    extras = extras_for(model, _EXTRA_DOF_FIELDS)

    robot = etree.Element("robot", name=model.name, nsmap={"scan2sim": NAMESPACE})
    robot.append(etree.Comment(f" written by scan2sim in {units.name} units (see docs/urdf.md) "))
    welded = _welded_base(model)
    if model.base == "free":
        _origin(robot, frames[model.root.name], ROOT_POSE)
    elif welded is None:
        _sub(robot, "link", name=WORLD)
    for lk in flat_links:
        j = by_child.get(lk.name)
        # A link read as massless and welded to the world is written as it was found.
        _write_link(robot, lk, Pose() if j is None else j.pose.inverse(),
                    massless=lk.name in model.meta.get(NOMINAL_KEY, ())
                    and (lk.name == welded or (j is not None and j.parent == WORLD and j.dof is None)))
    for j in flat_joints:
        if not (welded and j.child == welded and j.parent == WORLD):
            _write_joint(robot, j, frames[j.parent].inverse() @ frames[j.child], extras)
    meta = Meta(units=units, joint_dofs=joint_groups(model), model_name=model.name,
                dummy_links=[lk.name for lk in flat_links if lk.dummy], dof_extras=extras,
                kept=model.meta.get(kept.KEY, []), contacts=contact_extras(model, lambda lk, c: link_contact(lk)),
                couplings=coupling_extras(model, mimics))
    meta_el = etree.Element(META)
    meta_el.text = meta.to_json()
    robot.insert(1, meta_el)
    kept.write_back(model.meta.get(kept.KEY), "urdf", units.name, kept.flat_places(robot))
    return etree.ElementTree(robot)


def write_urdf(model: Model, path: str | Path, units: Units = SI, force: bool = False, inputs=()) -> Path:
    """Write `model` (SI) as URDF in `units`, meshes copied into meshes/ beside it and
    muscles into NAME.muscles.json; all or nothing."""

    def to_xml(m: Model, mesh_uris: dict[str, str]):
        relative_meshes(m, mesh_uris)
        return urdf_tree(m, units)

    return write_xml_model(model, path, units, to_xml, muscles_side_file=True, force=force, inputs=inputs)


# --- reading -----------------------------------------------------------------------------------------------


class _Reader(FileReader):
    def __init__(self, path: Path, model_dir: Path, allow_outside: bool):
        super().__init__(path, model_dir, allow_outside)
        self.materials: dict[str, tuple[float, ...]] = {}

    def floats(self, el, attr: str, n: int, where: str, default=None) -> tuple[float, ...] | None:
        text = el.get(attr) if el is not None else None
        if text is None:
            return default
        try:
            return tuple(parse_numbers(text, n))
        except ValueError as e:
            self.fail(f"{where}@{attr}", str(e))

    def number(self, el, attr: str, where: str, default: float | None = None, required: bool = False):
        if required and (el is None or el.get(attr) is None):
            self.fail(where, f"needs a {attr!r} attribute")
        vals = self.floats(el, attr, 1, where)
        return default if vals is None else vals[0]

    def name(self, el, where: str) -> str:
        name = (el.get("name") or "").strip()
        if not name:
            self.fail(where, f"a <{local(el.tag)}> has no name")
        return name

    def origin(self, el, where: str, tag: str = "origin") -> Pose:
        o = el.find(tag)
        if o is None:
            return Pose()
        w = f"{where}/{'scan2sim:' if tag.startswith(_NS) else ''}{local(tag)}"
        return Pose.from_rpy(self.floats(o, "xyz", 3, w, (0.0, 0.0, 0.0)), self.floats(o, "rpy", 3, w, (0.0, 0.0, 0.0)))

    def geometry(self, el, where: str):
        g, kind, w = self.shape(el.find("geometry"), where, "has no <geometry>")
        if kind == "mesh":
            uri = (g.get("filename") or "").strip()
            if not uri:
                self.fail(w, "needs a 'filename' attribute")
            scale = self.floats(g, "scale", 3, w, (1.0, 1.0, 1.0))
            return Mesh(resolve_mesh_uri(uri, self.file_dir, self.allow_outside, w, self.model_dir), scale)
        if kind == "box":
            if g.get("size") is None:
                self.fail(w, "needs a 'size' attribute")
            return Box(self.floats(g, "size", 3, w))
        if kind == "sphere":
            return Sphere(self.number(g, "radius", w, required=True))
        if kind in ("cylinder", "capsule"):
            radius = self.number(g, "radius", w, required=True)
            length = self.number(g, "length", w, required=True)
            if kind == "capsule":
                # PyBullet's extension; its length, like ours, leaves out the caps.
                return Capsule(radius, length)
            if el.find(CAPSULE) is not None:
                if length < 2 * radius:
                    self.fail(w, f"is marked as a capsule but is shorter ({length}) than its two caps ({2 * radius})")
                return Capsule(radius, length - 2 * radius)
            return Cylinder(radius, length)
        self.fail(w, f"{kind} geometry is not supported; use a mesh, box, sphere or cylinder")

    def material(self, el, where: str) -> Material | None:
        m = el.find("material")
        if m is None:
            return None
        name = (m.get("name") or "").strip() or "default"
        color = m.find("color")
        if color is not None:
            return Material(name, self.floats(color, "rgba", 4, f"{where}/material/color", (0.8, 0.8, 0.8, 1.0)))
        return Material(name, self.materials.get(name, Material().rgba))

    def inertial(self, link_el, to_link: Pose, where: str) -> Inertial | None:
        """In the Model link frame; `to_link` maps URDF link frame coordinates into it."""
        el = link_el.find("inertial")
        if el is None:
            return None
        w = f"{where}/inertial"
        origin = self.origin(el, w)
        mass_el = el.find("mass")
        if mass_el is None:
            self.fail(w, "has no <mass>")
        mass = self.number(mass_el, "value", f"{w}/mass", required=True)
        t = el.find("inertia")
        if t is None:
            self.fail(w, "has no <inertia>")
        vals = tuple(self.number(t, k, f"{w}/inertia", required=True) for k in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz"))
        frame = to_link @ origin
        com = tuple(float(v) for v in frame.xyz)
        if not _rotates(frame):
            return Inertial(mass, com, vals)
        # The tensor is about the inertial frame's axes: rotate it into the link's.
        r = frame.rotation
        return Inertial.from_tensor(mass, com, r @ Inertial(mass, (0, 0, 0), vals).tensor @ r.T)

    def link_friction(self, link_el, where: str) -> float | None:
        lf = link_el.find("contact/lateral_friction")
        return None if lf is None else self.number(lf, "value", f"{where}/contact/lateral_friction")

    def read_link(self, el, name: str, to_link: Pose, pose: Pose) -> FlatLink:
        """`to_link`: the URDF link frame relative to the Model link frame (Joint.pose)."""
        where = f"link {name!r}"
        visuals = [Visual(v.get("name") or f"{name}_visual_{k}", self.geometry(v, f"{where}/visual[{k}]"),
                          to_link @ self.origin(v, f"{where}/visual[{k}]"), self.material(v, f"{where}/visual[{k}]"))
                   for k, v in enumerate(el.findall("visual"))]
        link_friction = self.link_friction(el, where)
        values = {}
        for field, tag in LINK_CONTACT.items():
            e = el.find(f"contact/{tag}")
            if e is not None:
                values[field] = self.number(e, "value", f"{where}/contact/{tag}", required=True)
                if values[field] < 0:
                    self.fail(f"{where}/contact/{tag}", f"is {values[field]:g}; it must be >= 0")
        collisions = []
        for k, c in enumerate(el.findall("collision")):
            w = f"{where}/collision[{k}]"
            own = c.find(FRICTION)
            friction = link_friction if own is None else self.number(own, "value", f"{w}/scan2sim:friction",
                                                                     required=True)
            collisions.append(Collision(c.get("name") or f"{name}_collision_{k}", self.geometry(c, w),
                                        to_link @ self.origin(c, w), friction, Contact(**values)))
        return FlatLink(name, pose, self.inertial(el, to_link, where), visuals, collisions)

    def read_joint(self, el) -> tuple[FlatJoint, Pose]:
        """The joint (pose: Model Joint.pose, relative to the child) and its URDF origin."""
        name = self.name(el, "joint")
        where = f"joint {name!r}"
        kind = el.get("type", "")
        if kind == "floating":
            self.fail(where, "is a floating joint, which scan2sim does not support; leave it out "
                             "(a link without a parent joint is a free base)")
        if kind == "planar":
            self.fail(where, "is a planar joint, which scan2sim does not support; write it as two prismatic "
                             "joints and a revolute joint through massless links")
        if kind not in DOF_TYPES:
            self.fail(where, f"type {kind!r} is not a URDF joint type; use revolute, continuous, prismatic or fixed")
        mimic = el.find("mimic")
        ends = []
        for role in ("parent", "child"):
            e = el.find(role)
            link = (e.get("link") or "").strip() if e is not None else ""
            if not link:
                self.fail(where, f"has no <{role} link=...>")
            ends.append(link)
        origin = self.origin(el, where)
        pose = self.origin(el, where, JOINT_POSE)
        dof_type = DOF_TYPES[kind]
        if dof_type is None:
            return FlatJoint(name, ends[0], ends[1], pose, None), origin
        axis = self.floats(el.find("axis"), "xyz", 3, f"{where}/axis", (1.0, 0.0, 0.0))
        if not np.linalg.norm(axis) > 0:
            self.fail(f"{where}/axis", "is the zero vector; give the direction the joint moves along")
        limit = el.find("limit")
        w = f"{where}/limit"
        if limit is None and kind != "continuous":
            self.fail(where, f"is {kind} but has no <limit lower upper effort velocity>; add one "
                             "(or make a hinge without limits continuous)")
        lower = upper = None
        if kind != "continuous":
            lower = self.number(limit, "lower", w, 0.0)
            upper = self.number(limit, "upper", w, 0.0)
            if lower > upper:
                self.fail(w, f"lower limit {lower} is above upper limit {upper}; swap them")
        dyn = el.find("dynamics")
        dof = Dof(name, dof_type, axis, lower, upper, self.number(limit, "effort", w), self.number(limit, "velocity", w),
                  damping=self.number(dyn, "damping", f"{where}/dynamics", 0.0),
                  friction=self.number(dyn, "friction", f"{where}/dynamics", 0.0))
        if mimic is not None:
            # q = multiplier * q(joint) + offset: a linear coupling (MuJoCo's URDF compiler makes it an equality).
            other = (mimic.get("joint") or "").strip()
            if not other:
                self.fail(f"{where}/mimic", "has no joint attribute; name the joint it follows")
            dof.coupling = Coupling(Curve("linear", (self.number(mimic, "multiplier", f"{where}/mimic", 1.0),
                                                     self.number(mimic, "offset", f"{where}/mimic", 0.0))), other)
        return FlatJoint(name, ends[0], ends[1], pose, dof), origin


def _check_tree(reader: _Reader, link_names: list[str], joints: list[FlatJoint]) -> str:
    """Fail on what no kinematic tree has; return the root link's name."""
    names = set()
    for n in link_names:
        if n in names:
            reader.fail(f"link {n!r}", "the link name is used twice; link names must be unique")
        names.add(n)
    parent_of: dict[str, str] = {}
    seen_joints: set[str] = set()
    for j in joints:
        where = f"joint {j.name!r}"
        if j.name in seen_joints:
            reader.fail(where, "the joint name is used twice; joint names must be unique")
        seen_joints.add(j.name)
        for role, link in (("parent", j.parent), ("child", j.child)):
            if link not in names:
                reader.fail(f"{where}/{role}", f"names link {link!r}, which does not exist in this file")
        if j.parent == j.child:
            reader.fail(where, f"connects link {j.child!r} to itself")
        if j.child in parent_of:
            reader.fail(where, f"link {j.child!r} is the child of two joints ({parent_of[j.child]!r} and "
                               f"{j.name!r}); a kinematic tree allows one parent per link")
        parent_of[j.child] = j.name
    parent = {j.child: j.parent for j in joints}
    settled: set[str] = set()  # links whose walk ended at the root: not walked again
    for n in link_names:
        path, cur = {n: 0}, n
        while cur in parent and cur not in settled:
            cur = parent[cur]
            if cur in path:
                cycle = list(path)[path[cur]:] + [cur]
                reader.fail("joints", "the joints form a cycle: " + " -> ".join(reversed(cycle)))
            path[cur] = len(path)
        settled.update(path)
    roots = [n for n in link_names if n not in parent]
    if len(roots) != 1:
        reader.fail("links", f"the links form {len(roots)} separate trees (roots: {', '.join(roots)}); "
                             "a URDF has exactly one root link")
    return roots[0]


def _apply_extras(flat_joints: list[FlatJoint], meta: Meta, reader: _Reader) -> None:
    for j in flat_joints:
        if j.dof is None:
            continue
        for key, value in meta.dof_extras.get(j.dof.name, {}).items():
            ok = (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value))
            if key in _EXTRA_DOF_FIELDS and ok:
                setattr(j.dof, key, float(value))
            elif key in _NULLABLE_DOF_FIELDS and (value is None or ok):
                setattr(j.dof, key, None if value is None else float(value))
            elif key in _EXTRA_DOF_FIELDS + _NULLABLE_DOF_FIELDS:
                reader.fail("scan2sim:meta", f"dof_extras[{j.dof.name!r}][{key!r}] is {value!r}, not a number; "
                                             "re-export the model")


def read_urdf(path: str | Path, units: Units | None = None, allow_outside_paths: bool = False,
              model_dir: str | Path | None = None) -> Model:
    """Read a URDF file into an SI Model. `units` overrides the file's recorded unit
    system (URDF itself has none: a foreign file in mm and g needs MM_G). Mesh paths
    must stay inside `model_dir` (default: the file's folder) unless allowed."""
    path = Path(path)
    reader = _Reader(path, Path(model_dir) if model_dir else path.parent, allow_outside_paths)
    root = parse_xml(path, "URDF")
    if local(root.tag) != "robot":
        reader.fail("", f"the root element is <{local(root.tag)}>, not <robot>; is this a URDF file?")
    if next(root.iter(f"{{{XACRO_NS}}}*"), None) is not None:
        reader.fail("robot", "holds xacro macros; expand them first (xacro model.urdf.xacro > model.urdf)")
    meta_els = root.findall(META)
    if len(meta_els) > 1:
        reader.fail("robot", "holds more than one scan2sim:meta block; keep one")
    meta = Meta.from_json(meta_els[0].text or "{}", reader.source) if meta_els else None
    file_units = units or (meta.units if meta else SI)
    for m in root.findall("material"):
        if m.get("name") and m.find("color") is not None:
            reader.materials[m.get("name")] = reader.floats(m.find("color"), "rgba", 4, f"material {m.get('name')!r}",
                                                            Material().rgba)

    unread = [("", el) for el in kept.unread(root, _READ["robot"])]
    for el in root.findall("joint"):
        unread.extend((f"joint:{el.get('name')}", c) for c in kept.unread(el, _READ["joint"]))
    link_els = {}
    link_names = []
    for el in root.findall("link"):
        unread.extend((f"link:{el.get('name')}", c) for c in kept.unread(el, _READ["link"]))
        name = reader.name(el, "link")
        link_names.append(name)
        link_els.setdefault(name, el)
    read = [reader.read_joint(el) for el in root.findall("joint")]
    flat_joints = [j for j, _ in read]
    moving = {j.name for j in flat_joints if j.dof is not None}
    for j in flat_joints:
        if j.dof is not None and j.dof.coupling is not None and j.dof.coupling.coordinate not in moving:
            reader.fail(f"joint {j.name!r}/mimic", f"follows joint {j.dof.coupling.coordinate!r}, which this file "
                                                   "does not have as a moving joint; name one that moves")
    origins = {j.child: o for j, o in read}
    root_name = _check_tree(reader, link_names, flat_joints)
    world = link_els.get(WORLD)
    if world is not None:
        if any(world.find(t) is not None for t in ("inertial", "visual", "collision")):
            reader.fail(f"link {WORLD!r}", f"has mass or shapes, but scan2sim reserves {WORLD!r} for the world "
                                           "frame; rename the link")
        if root_name != WORLD:
            reader.fail(f"link {WORLD!r}", f"is moved by a joint, but scan2sim reserves {WORLD!r} for the world "
                                           "frame; rename the link")

    # URDF link frames, from the root down (world = model frame; a free root where recorded).
    frames = {root_name: reader.origin(root, "robot", ROOT_POSE) if root_name != WORLD else Pose()}
    children: dict[str, list[FlatJoint]] = {}
    for j in flat_joints:
        children.setdefault(j.parent, []).append(j)
    stack = [root_name]
    while stack:
        name = stack.pop()
        for j in children.get(name, []):
            frames[j.child] = frames[name] @ origins[j.child]
            stack.append(j.child)

    joint_pose = {j.child: j.pose for j in flat_joints}
    flat_links = []
    for name in link_names:
        if name == WORLD:
            continue
        # The URDF link frame is the joint frame: Joint.pose relative to the Model link frame.
        to_link = joint_pose.get(name, Pose())
        flat_links.append(reader.read_link(link_els[name], name, to_link, frames[name] @ to_link.inverse()))
    merged = {}
    # A base the file says weighs nothing is fixed where it is, as PyBullet fixes it, before
    # frames merge; what merging leaves massless at the base is fixed after.
    nominal = weld_massless_base(flat_links, flat_joints, stated=True)
    if meta:
        _apply_extras(flat_joints, meta, reader)
    else:
        merged = merge_massless_fixed(flat_links, flat_joints)
    nominal += weld_massless_base(flat_links, flat_joints)
    mark_dummies(flat_links, flat_joints, set(meta.dummy_links) if meta else None)
    links, joints = fold(flat_links, flat_joints, meta.joint_dofs if meta else None, source=reader.source)
    if meta:
        apply_contact_extras(links, meta.contacts, reader.source)
        apply_coupling_extras(joints, meta.couplings, reader.source)
    muscles, wraps = read_muscles_sidecar(path)
    info = {"source": str(path), "source_units": file_units.name, **merged_note(merged),
            **({NOMINAL_KEY: nominal} if nominal else {})}
    kept.record(info, meta.kept if meta else None, "urdf", unread, file_units.name, reader.source)
    model = Model(root.get("name") or (meta.model_name if meta else None) or path.stem, links, joints,
                  muscles, info, wraps)
    return from_units(model, file_units)
