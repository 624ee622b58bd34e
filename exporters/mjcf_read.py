"""MJCF (MuJoCo XML) reader: one body tree into a Model.

Follows MuJoCo's rules where they matter for the numbers: <compiler angle> (the
default is degree), eulerseq, every orientation form, <default> classes with
childclass, <frame>, joint ref (MuJoCo's body frames are at qpos0 = ref, the
Model's at q = 0), and the lengthrange/range pair a muscle derives its optimal
fibre and tendon slack lengths from. Parsing goes through xmlsafe; mesh files
must stay inside the model directory unless allowed."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import numpy as np
from lxml import etree

from . import kept
from .files import resolve_mesh_uri
from .kinematics import dof_motion
from .meta import Meta, apply_contact_extras
from .model import (WORLD, Box, Capsule, Collision, Contact, Cylinder, Dof, Inertial, Joint, Link, Material, Mesh, Model,
                    ModelError, Muscle, MusclePoint, Sphere, Visual, resolve_inside)
from .transforms import IDENTITY, Pose, axis_angle_matrix, matrix_to_quat
from .units import SI, Units, from_units
from .xmlsafe import local, parse_numbers, parse_xml

META_TEXT = "scan2sim"
EXTRAS_TEXT = "scan2sim.mjcf"
"""<custom><text> names: the shared Meta block and what only MJCF lacks (fixed
joints, joint frame orientations, renamed geoms and materials, muscle pennation)."""
MUSCLE_RANGE = (0.75, 1.05)
"""MuJoCo's default operating range of a muscle, in optimal fibre lengths."""
ORIENTATIONS = ("quat", "axisangle", "euler", "xyaxes", "zaxis")
_EXPAND = "expand it (compile and save the model in MuJoCo)"
UNNAMED_KEY = "unnamed_bodies"
"""The model meta entry listing the names the reader gave to unnamed MJCF bodies."""
MAX_INCLUDES = 256
"""More <include>s than this in one model is refused (an include bomb)."""
REFUSED = {"composite": _EXPAND, "replicate": _EXPAND, "attach": _EXPAND,
           "flexcomp": "scan2sim has no deformable bodies"}
UNSUPPORTED_GEOMS = ("plane", "hfield", "ellipsoid", "sdf")
READ_SECTIONS = ("compiler", "default", "asset", "worldbody", "tendon", "actuator", "custom")
"""Top-level elements the reader reads (in part: what it cannot use of them is kept)."""
REFERENCES = ("body", "body1", "body2", "geom", "geom1", "geom2", "joint", "joint1", "joint2", "site", "site1",
              "site2", "tendon", "tendon1", "tendon2", "actuator", "objname", "refname", "mesh", "material",
              "texture", "hfield", "target", "jointinparent", "cranksite", "slidersite", "refsite", "sidesite",
              "camera", "light", "skin")
"""Attributes that name another element."""
FILE_ATTRIBUTES = ("file", "fileright", "fileleft", "fileup", "filedown", "filefront", "fileback")
HINGE_TOLERANCE = 1e-9
"""Hinges of one body must turn about one point, to this fraction of the model's size."""



def _cross_norm(a, b) -> float:
    """|a x b| for 3-vectors (np.cross costs more than the arithmetic on one pair)."""
    a0, a1, a2 = (float(v) for v in a)
    b0, b1, b2 = (float(v) for v in b)
    return math.sqrt((a1 * b2 - a2 * b1) ** 2 + (a2 * b0 - a0 * b2) ** 2 + (a0 * b1 - a1 * b0) ** 2)

class _Attrs:
    """An element's attributes laid over those of its default class."""

    def __init__(self, reader: "_Reader", attrib, label: str, defaults: dict | None = None):
        self.reader = reader
        self.label = label
        self.explicit = dict(attrib)
        self.values = {**(defaults or {}), **self.explicit}

    def __contains__(self, key: str) -> bool:
        return key in self.values

    def get(self, key: str, default: str | None = None) -> str | None:
        return self.values.get(key, default)

    def fail(self, message: str):
        self.reader.fail(self.label, message)

    def floats(self, key: str, count=None, default=None) -> list[float] | None:
        text = self.values.get(key)
        if text is None:
            return None if default is None else list(default)
        try:
            return parse_numbers(text, count, f"{key}=")
        except ValueError as e:
            self.fail(str(e))

    def number(self, key: str, default: float | None) -> float | None:
        vals = self.floats(key, 1)
        return default if vals is None else vals[0]

    def choice(self, key: str, options: tuple[str, ...], default: str) -> str:
        value = self.values.get(key, default)
        if value not in options:
            self.fail(f"attribute {key}={value!r} must be one of {', '.join(options)}")
        return value


def _default_kinds(within: str, tag: str) -> tuple[str, ...]:
    """The <default> element kinds that apply to a `tag` element inside `within` (a
    section name, "worldbody", "body:NAME" or an element tag), as MuJoCo applies them."""
    if within in ("worldbody", "frame") or within.startswith("body:") or within == "body":
        return (tag,) if tag in ("geom", "site", "camera", "light", "joint") else ()
    if within == "actuator":
        return ("general", tag) if tag != "general" else ("general",)
    return {("tendon", "fixed"): ("tendon",), ("tendon", "spatial"): ("tendon",), ("asset", "material"): ("material",),
            ("asset", "mesh"): ("mesh",), ("contact", "pair"): ("pair",)}.get((within, tag)) or (
        ("equality",) if within == "equality" else ())


class _Reader:
    def __init__(self, path: Path, root, model_dir: Path | None, allow_outside: bool):
        self.path = path
        self.source = str(path)
        self.root = root
        self.model_dir = Path(model_dir) if model_dir else path.parent
        self.allow_outside = allow_outside
        self.kept: list[tuple[str, object]] = []
        """(parent, element as MuJoCo would read it here) for what the Model cannot hold."""
        for el in root.iter():
            tag = local(el.tag)
            if tag in REFUSED:
                self.fail(f"<{tag}>", f"is not supported; {REFUSED[tag]}")
        if local(root.tag) != "mujoco":
            self.fail("", f"the root element is <{local(root.tag)}>, not <mujoco>; is this an MJCF file?")
        self.referenced = {v for el in root.iter() if isinstance(el.tag, str)
                           for k, v in el.attrib.items() if k in REFERENCES}
        self.compiler()
        self.defaults()
        self.custom()
        self.assets()
        own = dict(self.extras.get("own_sections", {})) if self.meta else {}
        for el in kept.unread(self.root, READ_SECTIONS):
            if own.get(local(el.tag), 0) > 0:  # the writer's own, written before anything it kept
                own[local(el.tag)] -= 1
            else:
                self.keep("", el)

    def keep(self, parent: str, el, childclass: str | None = None, offset: Pose = IDENTITY) -> None:
        """Keep `el` as it would read in a file with no classes, angles in radians and
        orientations as quaternions, file paths absolute (as confined when read), and the
        enclosing <frame>s' offset as one <frame>."""
        el = copy.deepcopy(el)
        for e in el.iter():
            if not isinstance(e.tag, str):
                continue
            tag = local(e.tag)
            within = parent if e is el else local(e.getparent().tag)
            kinds = _default_kinds(within, tag)
            if kinds:
                cls = e.get("class") or (childclass if e is el else None) or "main"
                explicit = dict(e.attrib)
                for kind in kinds:
                    for key, value in self.classes.get(cls, {}).get(kind, {}).items():
                        if not (tag == "fixed" and key in ("width", "material", "rgba")):  # spatial only
                            e.set(key, explicit.get(key, value))
                e.attrib.pop("class", None)
            if any(k in e.attrib for k in ORIENTATIONS if k != "quat"):
                q = self.rotation(_Attrs(self, dict(e.attrib), f"{tag} {e.get('name')!r}"))
                for k in ORIENTATIONS:
                    e.attrib.pop(k, None)
                e.set("quat", " ".join(repr(float(v)) for v in q))
            for key in FILE_ATTRIBUTES:
                if key in e.attrib:
                    folder = self.path.parent / (self.texturedir if tag == "texture" else self.meshdir)
                    e.set(key, str((folder / e.get(key)).resolve()))
        if not offset.is_identity(0.0):
            frame = etree.Element("frame", pos=" ".join(repr(float(v)) for v in offset.xyz),
                                  quat=" ".join(repr(float(v)) for v in offset.quat))
            frame.append(el)
            el = frame
        self.kept.append((parent, el))

    def fail(self, where: str, message: str):
        raise ModelError([(where, message)], source=self.source)

    def attrs(self, el, tag: str, label: str, childclass: str | None = None) -> _Attrs:
        cls = el.get("class") or childclass or "main"
        if cls not in self.classes:
            self.fail(label, f"class {cls!r} is not defined in <default>")
        d = self.classes[cls]
        defaults = {**d.get("general", {}), **d.get("muscle", {})} if tag == "muscle" else d.get(tag, {})
        return _Attrs(self, el.attrib, label, defaults)

    # --- document-wide settings ---

    def compiler(self) -> None:
        c: dict[str, str] = {}
        for el in self.root.findall("compiler"):
            c.update(el.attrib)
        a = _Attrs(self, c, "compiler")
        self.angle = math.pi / 180 if a.choice("angle", ("degree", "radian"), "degree") == "degree" else 1.0
        self.eulerseq = c.get("eulerseq", "xyz")
        if len(self.eulerseq) != 3 or any(ch not in "xyzXYZ" for ch in self.eulerseq):
            a.fail(f"eulerseq={self.eulerseq!r} must be three letters from xyzXYZ")
        if c.get("coordinate", "local") != "local":
            a.fail("coordinate='global' (MuJoCo 1.x) is not supported; convert the file to local coordinates")
        self.inertiafromgeom = a.choice("inertiafromgeom", ("auto", "false", "true"), "auto")
        low, high = a.floats("inertiagrouprange", 2, (0, 5))
        self.inertia_groups = (int(low), int(high))
        self.boundmass, self.boundinertia = a.number("boundmass", 0.0), a.number("boundinertia", 0.0)
        self.settotalmass = a.number("settotalmass", -1.0)
        self.fusestatic = a.choice("fusestatic", ("true", "false"), "false") == "true"
        if self.boundmass < 0 or self.boundinertia < 0:
            a.fail("boundmass and boundinertia must be >= 0")
        self.autolimits = a.choice("autolimits", ("true", "false"), "true") == "true"
        self.meshdir = c.get("meshdir", c.get("assetdir", ""))
        self.texturedir = c.get("texturedir", c.get("assetdir", ""))

    def defaults(self) -> None:
        self.classes: dict[str, dict[str, dict[str, str]]] = {}

        def visit(el, inherited: dict, name: str) -> None:
            if name in self.classes:
                self.fail(f"default class {name!r}", "is defined twice; rename one")
            own = {tag: dict(v) for tag, v in inherited.items()}
            for child in el:
                tag = local(child.tag)
                if tag != "default":
                    own.setdefault(tag, {}).update(child.attrib)
            self.classes[name] = own
            for child in el.findall("default"):
                if not child.get("class"):
                    self.fail(f"default class {name!r}", "holds a nested <default> without a class attribute")
                visit(child, own, child.get("class"))

        for top in self.root.findall("default"):
            visit(top, {}, top.get("class", "main"))
        self.classes.setdefault("main", {})

    def custom(self) -> None:
        self.meta: Meta | None = None
        self.extras: dict = {}
        for el in self.root.findall("custom/text"):
            if el.get("name") == META_TEXT:
                self.meta = Meta.from_json(el.get("data", ""), self.source)
            elif el.get("name") == EXTRAS_TEXT:
                try:
                    self.extras = json.loads(el.get("data", ""))
                    sections = self.extras.values() if isinstance(self.extras, dict) else [None]
                    if not all(isinstance(v, (dict, int)) for v in sections):
                        raise ValueError("not an object of objects")
                except ValueError as e:
                    self.fail(f"custom text {EXTRAS_TEXT!r}", f"is damaged ({e}); re-export the model")

        for el in self.root.findall("custom/*"):
            if not (local(el.tag) == "text" and el.get("name") in (META_TEXT, EXTRAS_TEXT)):
                self.keep("custom", el)

    def extra(self, section: str, key: str, default=None):
        return self.extras.get(section, {}).get(key, default)

    def confine_files(self) -> None:
        """Every file the document names (textures, height fields, skins, includes,
        meshes) stays inside the model folder: MuJoCo itself opens them when it
        loads this file, even the ones this reader has no use for."""
        for el in self.root.iter():
            if local(el.tag) == "mesh":
                continue  # resolved below, with the mesh's name in any message
            for key, value in el.attrib.items():
                if key == "file" or key.startswith("file"):
                    try:
                        resolve_inside(self.path.parent, value, self.allow_outside,
                                       f"{local(el.tag)} {key}={value!r}", self.model_dir, what="file")
                    except ModelError as e:
                        raise ModelError(e.problems, source=self.source) from None

    def assets(self) -> None:
        self.confine_files()
        self.meshes: dict[str, Mesh] = {}
        self.mesh_inertia: dict[str, str] = {}
        self.materials: dict[str, Material] = {}
        base = self.path.parent / self.meshdir
        for el in self.root.findall("asset/*"):
            tag = local(el.tag)
            if tag == "mesh":
                a = self.attrs(el, "mesh", f"mesh {el.get('name') or el.get('file')!r}")
                file = a.get("file")
                if not file:
                    a.fail("has no file; meshes with inline vertices are not supported")
                for key in ("refpos", "refquat"):
                    if key in a:
                        a.fail(f"{key} (a MuJoCo 2 mesh offset) is not supported; transform the mesh file instead")
                name = a.get("name") or Path(file).stem
                if name in self.meshes:
                    self.fail(f"mesh {name!r}", "is defined twice; rename one")
                try:
                    path = resolve_mesh_uri(file, base, self.allow_outside, a.label, self.model_dir)
                except ModelError as e:
                    raise ModelError(e.problems, source=self.source) from None
                self.meshes[name] = Mesh(path, tuple(a.floats("scale", 3, (1.0, 1.0, 1.0))))
                self.mesh_inertia[name] = a.choice("inertia", ("legacy", "exact", "convex", "shell"), "legacy")
            elif tag != "material":
                self.keep("asset", el)
            if tag == "material":
                a = self.attrs(el, "material", f"material {el.get('name')!r}")
                name = el.get("name")
                if not name:
                    a.fail("has no name")
                original = self.extra("material_names", name, name)
                self.materials[name] = Material(original, tuple(a.floats("rgba", 4, (1.0, 1.0, 1.0, 1.0))))

    # --- frames ---

    def rotation(self, a: _Attrs) -> tuple[float, ...]:
        given = [k for k in ORIENTATIONS if k in a.explicit] or [k for k in ORIENTATIONS if k in a.values]
        if "fullinertia" in a.explicit:
            given.append("fullinertia")
        if len(given) > 1:
            a.fail(f"gives more than one orientation ({', '.join(given)}); keep one")
        if not given or given[0] == "fullinertia":
            return (1.0, 0.0, 0.0, 0.0)
        kind = given[0]
        if kind == "quat":
            q = a.floats("quat", 4)
            if np.linalg.norm(q) == 0:
                a.fail("quat is zero; give a unit quaternion (w x y z)")
            return tuple(q)
        if kind == "axisangle":
            v = a.floats("axisangle", 4)
            if np.linalg.norm(v[:3]) == 0:
                a.fail("axisangle has a zero axis")
            return matrix_to_quat(axis_angle_matrix(v[:3], v[3] * self.angle))
        if kind == "euler":
            r = np.eye(3)
            for ch, angle in zip(self.eulerseq, a.floats("euler", 3)):
                step = axis_angle_matrix(np.eye(3)["xyz".index(ch.lower())], angle * self.angle)
                r = r @ step if ch.islower() else step @ r
            return matrix_to_quat(r)
        if kind == "xyaxes":
            v = np.asarray(a.floats("xyaxes", 6))
            x, y = v[:3], v[3:]
            if np.linalg.norm(x) == 0:
                a.fail("xyaxes has a zero x axis")
            x = x / np.linalg.norm(x)
            y = y - x * (x @ y)
            if np.linalg.norm(y) < 1e-12:
                a.fail("xyaxes gives parallel x and y axes")
            y = y / np.linalg.norm(y)
            return matrix_to_quat(np.column_stack([x, y, np.cross(x, y)]))
        v = a.floats("zaxis", 3)
        if np.linalg.norm(v) == 0:
            a.fail("zaxis is zero")
        return _z_to(v)

    def pose(self, a: _Attrs) -> Pose:
        return Pose(tuple(a.floats("pos", 3, (0.0, 0.0, 0.0))), self.rotation(a))

    def contents(self, el, offset: Pose, childclass: str | None, label: str):
        """(tag, element, pose of the enclosing frames, class) for an element's
        children, with <frame> elements flattened."""
        for child in el:
            tag = local(child.tag)
            if tag == "frame":
                cc = child.get("childclass") or childclass
                fa = self.attrs(child, "frame", f"{label} frame", cc)
                yield from self.contents(child, offset @ self.pose(fa), cc, label)
            else:
                yield tag, child, offset, childclass


def _summed(parts: list[Inertial]) -> Inertial | None:
    """One body's mass and inertia from parts in its frame (parallel axes)."""
    if len(parts) <= 1:
        return parts[0] if parts else None
    total = sum(i.mass for i in parts)
    if not total > 0:
        return parts[0]
    com = sum(i.mass * np.asarray(i.com) for i in parts) / total
    tensor = np.zeros((3, 3))
    for i in parts:
        d = np.asarray(i.com) - com
        tensor += i.tensor + i.mass * (np.dot(d, d) * np.eye(3) - np.outer(d, d))
    return Inertial.from_tensor(total, tuple(com), tensor)


def solid_inertia(g) -> tuple[float, tuple[float, float, float]]:
    """Volume of a uniform solid primitive, and its principal moments per unit mass about
    its centre in its own axes (a cylinder's and a capsule's along z)."""
    if isinstance(g, Sphere):
        r = g.radius
        return 4.0 / 3.0 * math.pi * r ** 3, (0.4 * r * r,) * 3
    if isinstance(g, Box):
        x, y, z = g.size
        return x * y * z, ((y * y + z * z) / 12.0, (x * x + z * z) / 12.0, (x * x + y * y) / 12.0)
    r, h = g.radius, g.length
    cylinder = math.pi * r * r * h
    if isinstance(g, Cylinder):
        side = (3.0 * r * r + h * h) / 12.0
        return cylinder, (side, side, 0.5 * r * r)
    # A capsule: the cylinder and two hemispheres, each moment weighted by its share of the volume.
    ball = 4.0 / 3.0 * math.pi * r ** 3
    c, b = cylinder / (cylinder + ball), ball / (cylinder + ball)
    side = c * (3.0 * r * r + h * h) / 12.0 + b * (0.4 * r * r + h * h / 4.0 + 3.0 / 8.0 * h * r)
    return cylinder + ball, (side, side, c * 0.5 * r * r + b * 0.4 * r * r)


def _z_to(v) -> tuple[float, ...]:
    """MuJoCo's mjuu_z2quat: the shortest rotation taking +z to `v`."""
    v = np.asarray(v, dtype=float)
    axis = np.cross((0.0, 0.0, 1.0), v)
    s = float(np.linalg.norm(axis))
    if s < 1e-10:
        axis, s = np.array([1.0, 0.0, 0.0]), 0.0
    else:
        axis = axis / s
    angle = math.atan2(s, v[2])
    return (math.cos(angle / 2), *(axis * math.sin(angle / 2)))


def _translation(p) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = p
    return m


class _Tree:
    """Walks the body tree and builds the Model, in the file's units."""

    def __init__(self, r: _Reader):
        self.r = r
        self.links: list[Link] = []
        self.joints: list[Joint] = []
        self.sites: dict[str, tuple[str, tuple[float, ...]]] = {}
        self.site_els: list[tuple] = []
        self.unnamed: list[str] = []
        """Names given to unnamed bodies (written back without a name)."""
        self.names: set[str] = set()
        self.groups = {tuple(v): k for k, v in (r.meta.joint_dofs.items() if r.meta else ())}
        self.scale = 1e-300

    def fusable(self, el) -> bool:
        """compiler fusestatic: MuJoCo fuses a body without joints into its parent (a
        top-level one into the world) unless something names it."""
        if not self.r.fusestatic or el.get("name") in self.r.referenced:
            return False
        return not any(tag in ("joint", "freejoint") for tag, *_ in self.r.contents(el, IDENTITY, None, ""))

    def world_contents(self, el, offset: Pose, cc: str | None, label: str):
        """`el`'s contents with the bodies fused into the world opened up: their bodies
        are top-level, their geoms, lights and cameras the world's (their mass moves
        nothing)."""
        for tag, child, off, ccc in self.r.contents(el, offset, cc, label):
            if tag == "body" and self.fusable(child):
                a = _Attrs(self.r, child.attrib, f"body {child.get('name')!r}")
                yield from self.world_contents(child, off @ self.r.pose(a), child.get("childclass") or ccc, label)
            elif tag != "inertial":
                yield tag, child, off, ccc

    def run(self) -> None:
        roots = []
        for world in self.r.root.findall("worldbody"):
            for tag, el, offset, cc in self.world_contents(world, IDENTITY, None, "worldbody"):
                if tag == "body":
                    roots.append((el, offset, cc))
                elif tag == "site":
                    self.site_els.append(("worldbody", el, offset, cc))
                else:
                    self.r.keep("worldbody", el, cc, offset)
        for el in self.r.root.iter("body"):
            pos = _Attrs(self.r, el.attrib, f"body {el.get('name')!r}").floats("pos", 3, (0.0, 0.0, 0.0))
            self.scale = max(self.scale, float(np.linalg.norm(pos)))
        if not roots:
            self.r.fail("worldbody", "holds no body; a model needs at least one")
        # Each top-level body is a tree of its own: free, welded or moved by its joints.
        for el, offset, cc in roots:
            self.body(el, offset, None, None, cc)

    def body(self, el, offset: Pose, parent: str | None, parent_pose: Pose | None, childclass: str | None) -> None:
        name = el.get("name")
        if not name:
            name = self.fresh(f"body{len(self.links) + 1}")
            self.unnamed.append(name)
        label = f"body {name!r}"
        if name == WORLD or name in self.names:
            self.r.fail(label, "this name is reserved for the world" if name == WORLD
                        else "two bodies have this name; rename one")
        self.names.add(name)
        cc = el.get("childclass") or childclass
        if cc is not None and cc not in self.r.classes:
            self.r.fail(label, f"childclass {cc!r} is not defined in <default>")
        rel = offset @ self.r.pose(_Attrs(self.r, el.attrib, label))
        parts: dict[str, list] = {"joint": [], "freejoint": [], "inertial": [], "geom": [], "site": [], "body": []}
        fused: list = []
        self.gather(el, IDENTITY, cc, name, label, parts, fused)
        free, dofs, frame, correction = self.read_joints(name, label, parts, parent)
        pose = (parent_pose @ rel if parent_pose is not None else rel) @ correction
        geoms = self.read_geoms(name, label, [g[:3] for g in parts["geom"]])
        visuals, collisions = self.geoms(geoms)
        # This body's mass, and each fused body's, as MuJoCo adds them: each from its own geoms.
        inertials = [self.body_inertial(b_label, b_inertial, [g for g, o in zip(geoms, parts["geom"]) if o[3] == b_label])
                     for b_label, b_inertial in [(None, parts["inertial"]), *fused]]
        inertial = _summed([i for i in inertials if i is not None])
        self.links.append(Link(name, pose, self.bounded(inertial), visuals, collisions))
        if not free:
            self.joints.append(self.joint(name, parent, dofs, frame))
        for site, off, ccc in parts["site"]:
            sa = self.r.attrs(site, "site", f"{label} site {site.get('name')!r}", ccc)
            if site.get("name"):
                self.sites[site.get("name")] = (name, tuple(off.transform_point(sa.floats("pos", 3, (0, 0, 0)))))
            self.site_els.append((f"body:{name}", site, off, ccc))
        for child, off, ccc in parts["body"]:
            self.body(child, off, name, pose, ccc)

    def gather(self, el, offset: Pose, cc: str | None, name: str, label: str, parts: dict, fused: list,
               fused_label: str | None = None) -> None:
        """Sort `el`'s contents into `parts` (each entry: element, offset, class, and for a
        geom the label of the fused body it came from, None for the body's own); a fused
        body's contents join its parent's with its pose as offset, and (label, its own
        inertial) goes to `fused`."""
        written = self.r.extras.get("muscle_model", {})
        skip = {"body": set(written.get("moving_bodies", [])), "geom": set(written.get("wrap_geoms", []))}
        mine_inertial = []
        for tag, child, off, ccc in self.r.contents(el, offset, cc, label):
            if tag == "body" and self.fusable(child) and child.get("name") not in skip["body"]:
                a = _Attrs(self.r, child.attrib, f"body {child.get('name')!r}")
                self.gather(child, off @ self.r.pose(a), child.get("childclass") or ccc, name, label, parts, fused,
                            f"body {child.get('name')!r}")
            elif tag in parts and child.get("name") not in skip.get(tag, ()):
                if fused_label is not None and tag == "inertial":
                    mine_inertial.append((child, off, ccc))
                elif tag == "geom":
                    parts["geom"].append((child, off, ccc, fused_label))
                else:
                    parts[tag].append((child, off, ccc))
            elif tag not in parts:
                self.r.keep(f"body:{name}", child, ccc, off)
        if fused_label is not None:
            fused.append((fused_label, mine_inertial))

    def body_inertial(self, label: str, inertial_els: list, geoms: list) -> Inertial | None:
        """A body's mass and inertia: its <inertial>, or its geoms' as inertiafromgeom says."""
        inertial = self.inertial(label, inertial_els)
        if self.r.inertiafromgeom == "true" or (self.r.inertiafromgeom == "auto" and inertial is None):
            inertial = self.geom_inertial(geoms)
        return inertial

    def fresh(self, name: str) -> str:
        while name in self.names:
            name += "_"
        return name

    def read_joints(self, body: str, label: str, parts: dict, parent: str | None):
        """(free?, DoFs, joint frame relative to the link, link frame at q = 0
        relative to MuJoCo's body frame at qpos0)."""
        free = bool(parts["freejoint"])
        specs = []
        for k, (el, off, cc) in enumerate(parts["joint"]):
            jname = el.get("name") or f"{body}_joint{k}"
            a = self.r.attrs(el, "joint", f"{label} joint {jname!r}", cc)
            kind = a.choice("type", ("hinge", "slide", "ball", "free"), "hinge")
            if kind == "ball":
                a.fail("ball joints are not supported; replace it with three hinge joints at the same pos "
                       "(axes 1 0 0, 0 1 0 and 0 0 1)")
            if kind == "free":
                free = True
                continue
            axis = off.rotation @ np.asarray(a.floats("axis", 3, (0.0, 0.0, 1.0)))
            if np.linalg.norm(axis) < 1e-12:
                a.fail("axis is zero; give the direction the joint moves along")
            axis = axis / np.linalg.norm(axis)
            specs.append((jname, kind, off.transform_point(a.floats("pos", 3, (0.0, 0.0, 0.0))), axis, a))
        if free and (parent is not None or specs):
            self.r.fail(label, "a free joint must be the only joint of a body directly in <worldbody>")
        if free or not specs:
            return free, [], IDENTITY, IDENTITY
        hinges = [s for s in specs if s[1] == "hinge"]
        p = (hinges or specs)[0][2]
        g = np.eye(4)
        dofs = []
        for jname, kind, pos, axis, a in specs:
            if kind == "hinge":
                miss = _cross_norm(pos - p, axis)
                if miss > HINGE_TOLERANCE * max(self.scale, float(np.linalg.norm(pos)), float(np.linalg.norm(p))):
                    a.fail(f"its axis misses the pos of joint {hinges[0][0]!r} by {miss:.3g}; the hinges of one "
                           "body must turn about one point (give them the same pos)")
            moved = g[:3, :3] @ axis
            if kind == "hinge" and _cross_norm(g[:3, 3], moved) > HINGE_TOLERANCE * self.scale:
                a.fail("a slide joint before it has a non-zero ref, which moves this hinge's axis off the joint "
                       "centre; set ref='0' on the slide")
            dof, ref = self.dof(jname, kind, moved, a)
            dofs.append(dof)
            g = g @ dof_motion(kind, axis, -ref)
        frame, correction = Pose(tuple(p)), IDENTITY
        if not np.array_equal(g, np.eye(4)):
            # MuJoCo places bodies at qpos0 = ref; undo the refs to get the Model's zero pose.
            tp = _translation(p)
            correction = Pose.from_matrix(tp @ g @ np.linalg.inv(tp))
            frame = Pose.from_matrix(tp @ np.linalg.inv(g))
        name = self.groups.get(tuple(d.name for d in dofs), dofs[-1].name)
        q = self.r.extra("joint_frames", name)
        if q is not None:
            turn = Pose((0.0, 0.0, 0.0), tuple(q))
            frame = frame @ turn
            for d in dofs:
                d.axis = tuple(float(v) for v in turn.rotation.T @ np.asarray(d.axis))
        return False, dofs, frame, correction

    def dof(self, name: str, kind: str, axis, a: _Attrs) -> tuple[Dof, float]:
        angle = self.r.angle if kind == "hinge" else 1.0
        limited = a.choice("limited", ("true", "false", "auto"), "auto")
        lower = upper = None
        if limited == "true" or (limited == "auto" and self.r.autolimits and "range" in a):
            lower, upper = (v * angle for v in a.floats("range", 2, (0.0, 0.0)))
        effort = None
        frc = a.choice("actuatorfrclimited", ("true", "false", "auto"), "auto")
        if frc == "true" or (frc == "auto" and self.r.autolimits and "actuatorfrcrange" in a):
            lo, hi = a.floats("actuatorfrcrange", 2, (0.0, 0.0))
            if not lo == -hi:
                a.fail(f"actuatorfrcrange {lo:g} {hi:g} is not symmetric; scan2sim keeps one effort limit, "
                       "give -e e")
            effort = hi
        extras = self.r.meta.dof_extras.get(name, {}) if self.r.meta else {}
        velocity = extras.get("velocity")
        if effort is None and "effort" in extras:
            effort = float(extras["effort"])
        if "lower" in extras and "upper" in extras:
            lower, upper = float(extras["lower"]), float(extras["upper"])
        dof = Dof(name, kind, tuple(float(v) for v in axis), lower, upper, effort,
                  None if velocity is None else float(velocity),
                  damping=a.number("damping", 0.0), stiffness=a.number("stiffness", 0.0),
                  spring_reference=a.number("springref", 0.0) * angle, armature=a.number("armature", 0.0),
                  friction=a.number("frictionloss", 0.0))
        dof.default = a.number("ref", 0.0) * angle  # MuJoCo starts a joint at its ref (qpos0)
        return dof, dof.default

    def joint(self, child: str, parent: str | None, dofs: list[Dof], frame: Pose) -> Joint:
        parent = parent or WORLD
        if dofs:
            return Joint(self.groups.get(tuple(d.name for d in dofs), dofs[-1].name), parent, child, dofs, frame)
        fixed = self.r.extra("fixed_joints", child)
        if fixed is None:
            return Joint(f"{child}_fixed", parent, child)
        try:
            return Joint(str(fixed["name"]), parent, child, [], Pose(tuple(fixed["xyz"]), tuple(fixed["quat"])))
        except (KeyError, TypeError, ValueError) as e:
            self.r.fail(f"custom text {EXTRAS_TEXT!r}", f"is damaged ({e}); re-export the model")

    def inertial(self, label: str, els: list) -> Inertial | None:
        if not els:
            return None
        if len(els) > 1:
            self.r.fail(label, "has more than one <inertial>")
        el, off, _ = els[0]
        a = _Attrs(self.r, el.attrib, f"{label} inertial")
        mass = a.number("mass", None)
        if mass is None:
            a.fail("has no mass")
        if ("fullinertia" in a) == ("diaginertia" in a):
            a.fail("needs exactly one of diaginertia and fullinertia")
        pose = self.r.pose(a)
        if "fullinertia" in a:
            t = Inertial(mass, (0, 0, 0), tuple(a.floats("fullinertia", 6))).tensor
        else:
            t = np.diag(a.floats("diaginertia", 3))
        frame = off @ pose
        r = frame.rotation
        return Inertial.from_tensor(mass, frame.xyz, r @ t @ r.T)

    def bounded(self, inertial: Inertial | None) -> Inertial | None:
        """The compiler's boundmass and boundinertia: every body's mass and principal
        moments raised to at least these, as MuJoCo does (a body without any mass too)."""
        low_mass, low_moment = self.r.boundmass, self.r.boundinertia
        if low_mass <= 0 and low_moment <= 0:
            return inertial
        if inertial is None:
            inertial = Inertial(0.0, (0.0, 0.0, 0.0), (0.0,) * 6)
        moments, axes = np.linalg.eigh(inertial.tensor)
        tensor = axes @ np.diag(np.maximum(moments, low_moment)) @ axes.T if (moments < low_moment).any() \
            else inertial.tensor
        mass = max(inertial.mass, low_mass)
        return Inertial.from_tensor(mass, inertial.com, tensor) if mass > 0 else None

    def read_geoms(self, body: str, label: str, els: list) -> list[tuple[str, _Attrs, object, Pose]]:
        """Each geom of a body once: its name, attributes (with its class), shape and pose in the body."""
        out = []
        for k, (el, off, cc) in enumerate(els):
            name = el.get("name") or f"{body}_geom{k}"
            a = self.r.attrs(el, "geom", f"{label} geom {name!r}", cc)
            shape, pose = self.shape(a)
            out.append((self.r.extra("geom_names", name, name), a, shape, off @ pose))
        return out

    def geom_inertial(self, geoms: list) -> Inertial | None:
        """The body's mass and inertia from its geoms, as MuJoCo's compiler derives them
        (inertiafromgeom): each geom in inertiagrouprange a uniform solid of its `mass`,
        else of `density` (default 1000) times its volume; None when they weigh nothing."""
        low, high = self.r.inertia_groups
        parts = []
        for _, a, shape, pose in geoms:
            if not low <= int(a.number("group", 0)) <= high:
                continue
            if a.choice("shellinertia", ("true", "false"), "false") == "true":
                a.fail("shellinertia='true' (a hollow geom's inertia) is not supported; give the body an <inertial>")
            if isinstance(shape, Mesh):
                volume, centre, unit = self.mesh_solid(a, shape)
            else:
                (volume, moments), centre = solid_inertia(shape), np.zeros(3)
                unit = np.diag(moments)
            mass = a.number("mass", None)
            if mass is None:
                mass = a.number("density", 1000.0) * volume
            if mass < 0:
                a.fail(f"mass {mass} is negative")
            parts.append((mass, pose.transform_point(centre), pose.rotation @ unit @ pose.rotation.T))
        total = sum(m for m, _, _ in parts)
        if not total > 0:
            return None
        com = sum(m * c for m, c, _ in parts) / total
        tensor = np.zeros((3, 3))
        for m, c, unit in parts:
            d = c - com
            tensor += m * (unit + np.dot(d, d) * np.eye(3) - np.outer(d, d))
        return Inertial.from_tensor(total, tuple(com), tensor)

    def mesh_solid(self, a: _Attrs, g: Mesh) -> tuple[float, np.ndarray, np.ndarray]:
        """Volume, centre (geom frame) and tensor per unit mass about it of a mesh geom's
        solid, as MuJoCo integrates a closed mesh (its convex hull for inertia='convex')."""
        from .meshfile import load_mesh
        mode = self.r.mesh_inertia[a.get("mesh")]
        if mode == "shell":
            a.fail(f"mesh {a.get('mesh')!r} has inertia='shell' (a hollow mesh), which scan2sim does not derive; "
                   "give the body an <inertial>")
        mesh = load_mesh(g.path, f"mesh {a.get('mesh')!r}")
        mesh.apply_scale(np.asarray(g.scale, dtype=float))
        if mode == "convex":
            mesh = mesh.convex_hull
        if not mesh.is_watertight or not mesh.volume > 0:
            a.fail(f"mesh {a.get('mesh')!r} is not a closed surface, so it has no volume to derive the body's "
                   "inertia from; close the mesh or give the body an <inertial>")
        props = mesh.mass_properties  # at density 1
        return float(props["volume"]), np.asarray(props["center_mass"]), np.asarray(props["inertia"]) / props["volume"]

    def geoms(self, geoms: list) -> tuple[list[Visual], list[Collision]]:
        visuals, collisions = [], []
        for name, a, shape, pose in geoms:
            contype, conaffinity, group = (int(a.number(key, d)) for key, d in (("contype", 1), ("conaffinity", 1),
                                                                                 ("group", 0)))
            material = self.material(a, name)
            # A shape that collides, or one in a group MuJoCo does not show by default (a
            # collision shape that a run switches on: it collides with nothing until then).
            if contype or conaffinity or group > 2:
                friction = a.floats("friction", (1, 2, 3))
                collisions.append(Collision(name, shape, pose, None if friction is None else friction[0],
                                            self.contact(a, contype, conaffinity, friction)))
                if group > 2:
                    continue
            visuals.append(Visual(name, shape, pose, material))
        return visuals, collisions

    def contact(self, a: _Attrs, contype: int, conaffinity: int, friction) -> Contact:
        condim = int(a.number("condim", 3)) if "condim" in a else None
        if condim is not None and condim not in (1, 3, 4, 6):
            a.fail(f"condim {condim} must be 1, 3, 4 or 6")
        solimp = tuple(a.floats("solimp", (1, 2, 3, 4, 5))) if "solimp" in a else None
        margin = a.number("margin", 0.0) if "margin" in a else None
        if contype < 0 or conaffinity < 0 or (margin is not None and margin < 0):
            a.fail("contype, conaffinity and margin must be >= 0")
        return Contact(contype, conaffinity, friction[1] if friction and len(friction) > 1 else None,
                       friction[2] if friction and len(friction) > 2 else None,
                       solref=tuple(a.floats("solref", 2)) if "solref" in a else None, solimp=solimp,
                       condim=condim, margin=margin)

    def shape(self, a: _Attrs):
        kind = a.get("type") or ("mesh" if "mesh" in a else "sphere")
        if kind in UNSUPPORTED_GEOMS:
            a.fail(f"{kind} geoms are not supported in a body; use a mesh, box, sphere, cylinder or capsule")
        if kind == "mesh":
            mesh = self.r.meshes.get(a.get("mesh", ""))
            if mesh is None:
                a.fail(f"mesh {a.get('mesh')!r} is not defined in <asset>")
            return Mesh(mesh.path, mesh.scale), self.r.pose(a)
        if kind not in ("box", "sphere", "cylinder", "capsule"):
            a.fail(f"geom type {kind!r} is unknown")
        if "mesh" in a:  # MuJoCo then ignores size and fits the primitive to the mesh
            a.fail(f"fits a {kind} to mesh {a.get('mesh')!r}, which scan2sim does not do; give the {kind} its "
                   "size (or fromto) and remove the mesh attribute, or make it a mesh geom")
        size = a.floats("size", (1, 2, 3), (0.0, 0.0, 0.0))
        pose = self.r.pose(a)
        half = None
        if "fromto" in a and kind != "sphere":
            v = np.asarray(a.floats("fromto", 6))
            # MuJoCo turns z towards from - to: the same solid as to - from, a different frame.
            axis = v[:3] - v[3:]
            if np.linalg.norm(axis) == 0:
                a.fail("fromto gives the same start and end point")
            pose = Pose(tuple((v[:3] + v[3:]) / 2), _z_to(axis))
            half = float(np.linalg.norm(axis)) / 2
        need = {"sphere": 1, "capsule": 1 if half else 2, "cylinder": 1 if half else 2, "box": 2 if half else 3}[kind]
        if len(size) < need:
            a.fail(f"a {kind} needs {need} size number(s), found {len(size)}")
        if kind == "sphere":
            return Sphere(size[0]), pose
        if kind == "box":
            return Box((2 * size[0], 2 * size[1], 2 * (half if half else size[2]))), pose
        cls = Cylinder if kind == "cylinder" else Capsule
        return cls(size[0], 2 * (half if half else size[1])), pose

    def material(self, a: _Attrs, geom: str) -> Material | None:
        if "material" in a:
            mat = self.r.materials.get(a.get("material"))
            if mat is None:
                a.fail(f"material {a.get('material')!r} is not defined in <asset>")
            return Material(mat.name, mat.rgba)
        if "rgba" in a:
            return Material(f"{geom}_material", tuple(a.floats("rgba", 4)))
        return None

    def muscles(self, read: bool = True) -> list[Muscle]:
        """The muscles (with `read`; else only what the file holds besides them is kept):
        other actuators, tendons no muscle runs along, and sites off every muscle path
        are kept as they are."""
        muscle_els = []
        for el in self.r.root.findall("actuator/*"):
            tag = local(el.tag)
            if tag == "general" and el.get("gaintype") == "muscle" and read:
                self.r.fail(f"{tag} {el.get('name')!r}", "a general actuator with a muscle gain is not supported; "
                                                          "use <muscle>")
            if tag == "muscle":
                muscle_els.append(el)
            elif isinstance(el.tag, str):
                self.r.keep("actuator", el)
        used = {self.r.attrs(el, "muscle", "").get("tendon") for el in muscle_els}
        tendons = {}
        for el in self.r.root.findall("tendon/*"):
            if local(el.tag) != "spatial" or el.get("name") not in used:
                if isinstance(el.tag, str):
                    self.r.keep("tendon", el)
                continue
            label = f"tendon {el.get('name')!r}"
            path = []
            for child in el:
                if local(child.tag) == "site":
                    path.append(child.get("site"))
                elif read:  # else the writer's own wrapping, read from its description
                    self.r.fail(label, f"wraps around a <{local(child.tag)}>; scan2sim muscles are paths through "
                                       "sites only")
            tendons[el.get("name")] = path
        on_paths = {site for path in tendons.values() for site in path}
        for parent, site, off, cc in self.site_els:
            if site.get("name") not in on_paths:
                self.r.keep(parent, site, cc, off)
        out = []
        for el in muscle_els if read else ():
            out.append(self.muscle(self.r.attrs(el, "muscle", f"muscle {el.get('name')!r}"), tendons,
                                   f"muscle{len(out)}"))
        return out

    def muscle(self, a: _Attrs, tendons: dict, fallback: str) -> Muscle:
        name = a.explicit.get("name") or fallback
        tendon = a.get("tendon")
        if tendon is None:
            a.fail("does not act on a tendon; scan2sim muscles run along spatial tendons")
        if tendon not in tendons:
            a.fail(f"tendon {tendon!r} is not a spatial tendon of this file")
        gear = a.floats("gear", (1, 2, 3, 4, 5, 6), (1.0,))
        if gear[0] != 1.0 or any(gear[1:]):
            a.fail("gear other than 1 is not supported; scale force instead")
        force = a.number("force", -1.0)
        if not force > 0:
            a.fail("has no force (MuJoCo's default scales it from the body's inertia); give force= in the file's units")
        r0, r1 = a.floats("range", 2, MUSCLE_RANGE)
        lr0, lr1 = a.floats("lengthrange", 2, (0.0, 0.0))
        if not (r1 > r0 and lr1 > lr0):
            a.fail("needs range and lengthrange, each with max > min (MuJoCo computes a missing lengthrange "
                   "at compile time, which scan2sim cannot); give lengthrange='min max'")
        l0 = (lr1 - lr0) / (r1 - r0)
        lt = lr0 - r0 * l0
        extra = self.r.extra("muscles", name, {})
        try:
            # The writer's exact values, when the file still says the same.
            x0, xt = float(extra["optimal_fiber_length"]), float(extra["tendon_slack_length"])
            if math.isclose(x0, l0, rel_tol=1e-9) and abs(xt - lt) <= 1e-9 * (abs(lt) + l0):
                l0, lt = x0, xt
        except (KeyError, TypeError, ValueError):
            pass
        points = []
        for site in tendons[tendon]:
            if site not in self.sites:
                a.fail(f"its tendon passes site {site!r}, which is not on a body")
            body, pos = self.sites[site]
            points.append(MusclePoint(body, pos))
        return Muscle(name, points, force, l0, lt, float(extra.get("pennation_angle", 0.0)),
                      a.number("vmax", 1.5))


def _expand_includes(root, path: Path, model_dir: Path, allow_outside: bool):
    """`root` with every <include file> replaced by the children of that file's
    <mujoco>, as MuJoCo's parser does: paths relative to the main file's folder and
    confined to the model folder, each file at most once."""
    seen: set[Path] = set()
    while True:
        includes = [el for el in root.iter() if isinstance(el.tag, str) and local(el.tag) == "include"]
        if not includes:
            return root
        for el in includes:
            where = f"include file={el.get('file')!r}"
            if not el.get("file"):
                raise ModelError([(where, "has no file; name the file to include")], source=str(path))
            try:
                target = resolve_inside(path.parent, el.get("file"), allow_outside, where, model_dir, what="file")
            except ModelError as e:
                raise ModelError(e.problems, source=str(path)) from None
            if target in seen or len(seen) >= MAX_INCLUDES:
                raise ModelError([(where, "is included a second time (or one include of too many); include "
                                          "each file once")], source=str(path))
            seen.add(target)
            try:
                sub = parse_xml(target, "MJCF")
            except ModelError as e:
                raise ModelError([(where, str(e))], source=str(path)) from None
            if local(sub.tag) != "mujoco":
                raise ModelError([(where, f"holds <{local(sub.tag)}>, not <mujoco>; an included file's root is "
                                          "<mujoco>")], source=str(path))
            parent, at = el.getparent(), el.getparent().index(el)
            parent.remove(el)
            for k, child in enumerate(list(sub)):
                parent.insert(at + k, child)


def read_mjcf(path: str | Path, units: Units | None = None, allow_outside_paths: bool = False,
              model_dir: str | Path | None = None) -> Model:
    """Read an MJCF file into an SI Model. `units` overrides the unit system the
    file records (MJCF has none: a foreign file in mm and g needs MM_G)."""
    path = Path(path)
    root = _expand_includes(parse_xml(path, "MJCF"), path, Path(model_dir) if model_dir else path.parent,
                            allow_outside_paths)
    r = _Reader(path, root, model_dir, allow_outside_paths)
    tree = _Tree(r)
    tree.run()
    wraps = []
    written = r.extras.get("muscle_model")
    muscles = tree.muscles(read=not written)
    if written:
        # The writer's own description: conditional and moving points, wraps and couplings
        # that MJCF holds only approximately.
        from .model_json import _coupling_from, muscle_from_dict, wrap_from_dict
        try:
            muscles = [muscle_from_dict(mu) for mu in written.get("muscles", [])]
            wraps = [wrap_from_dict(w) for w in written.get("wrap_surfaces", [])]
            couplings = {k: _coupling_from(v) for k, v in written.get("couplings", {}).items()}
            defaults = {k: float(v) for k, v in written.get("defaults", {}).items()}
        except (KeyError, TypeError, ValueError) as e:
            r.fail(f"custom text {EXTRAS_TEXT!r}", f"its muscle model is damaged ({e}); re-export the model")
        for j in tree.joints:
            for d in j.dofs:
                d.coupling = couplings.get(d.name)
                d.default = defaults.get(d.name, 0.0)
    if r.settotalmass > 0:
        # The compiler scales every body's mass and inertia to this total.
        total = sum(lk.inertial.mass for lk in tree.links if lk.inertial is not None)
        if total > 0:
            k = r.settotalmass / total
            for lk in tree.links:
                if lk.inertial is not None:
                    i = lk.inertial
                    lk.inertial = Inertial(i.mass * k, i.com, tuple(v * k for v in i.inertia))
    if r.meta:
        apply_contact_extras(tree.links, r.meta.contacts, r.source)
    file_units = units or (r.meta.units if r.meta else SI)
    meta = dict(r.extras.get("model_meta", {}))
    meta.update(source=str(path), source_units=file_units.name)
    # A material only kept elements use (a floor's) is kept with them; the writer writes the visuals' own.
    wanted = {e.get("material") for _, el in r.kept for e in el.iter() if isinstance(e.tag, str) and e.get("material")}
    wanted -= {v.material.name for lk in tree.links for v in lk.visuals if v.material is not None}
    for el in r.root.findall("asset/material"):
        if el.get("name") in wanted:
            r.keep("asset", el)
    kept.record(meta, meta.get(kept.KEY), "mjcf", r.kept, file_units.name, r.source)
    meta.pop(UNNAMED_KEY, None)
    if tree.unnamed:
        meta[UNNAMED_KEY] = tree.unnamed
    name = r.root.get("model") or (r.meta.model_name if r.meta else None) or path.stem
    return from_units(Model(name, tree.links, tree.joints, muscles, meta, wraps), file_units)
