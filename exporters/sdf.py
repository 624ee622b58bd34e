"""SDFormat writer and reader.

Writes SDF 1.8 (the first version with capsules; libsdformat 12+ and PyBullet
read it). Reads SDF 1.4 to 1.10 models: link poses in the model frame, joint
poses relative to the child link, axes in the joint frame (or the model frame
with `use_parent_model_frame` / `expressed_in="__model__"`). Multi-DoF joints are
chains of single-DoF joints through dummy links (see chains.py)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from lxml import etree

from scan2sim.inputs import read_input_bytes

from . import kept
from .chains import DOF_TYPES, FlatJoint, FlatLink, expand, fold, mark_dummies, merge_massless_fixed, merged_note
from .files import relative_meshes, resolve_mesh_uri
from .meta import (NAMESPACE, Meta, apply_contact_extras, apply_coupling_extras, contact_extras, coupling_extras,
                   extras_for, joint_groups)
from .model import (WORLD, Box, Capsule, Collision, Contact, Cylinder, Dof, Inertial, Material, Mesh, Model, ModelError,
                    Sphere, Visual)
from .sdf_native import scan
from .sidecar import read_muscles_sidecar
from .transforms import IDENTITY, Pose
from .units import SI, Units, from_units
from .xmlsafe import FileReader, check_xml_bytes, local, parse_numbers, parse_xml_bytes
from .xmlnum import element as _sub, number as _num, vector as _vec
from .xmlwrite import write_xml_model

SDF_VERSION = "1.8"
UNLIMITED = 1e16
"""SDFormat's default joint limit: at or beyond it a DoF is unlimited."""
_EXTRA_DOF_FIELDS = ("armature",)
_READ = {"model": ("link", "joint", "pose", f"{{{NAMESPACE}}}meta"), "link": ("pose", "inertial", "visual", "collision"),
         "joint": ("parent", "child", "pose", "axis")}
"""The children of each element the readers read; the others are kept (kept.py)."""
_INERTIA = (("ixx", 1.0), ("iyy", 1.0), ("izz", 1.0), ("ixy", 0.0), ("ixz", 0.0), ("iyz", 0.0))
_LIMIT = (("lower", -UNLIMITED), ("upper", UNLIMITED), ("effort", -1.0), ("velocity", -1.0))
_DYNAMICS = (("damping", 0.0), ("spring_stiffness", 0.0), ("spring_reference", 0.0), ("friction", 0.0))


def _pose_text(p: Pose) -> str:
    return _vec((*p.xyz, *p.rpy))


def _geometry(parent, g) -> None:
    geo = _sub(parent, "geometry")
    if isinstance(g, Mesh):
        m = _sub(geo, "mesh")
        _sub(m, "uri", g.path)
        _sub(m, "scale", _vec(g.scale))
    elif isinstance(g, Box):
        _sub(_sub(geo, "box"), "size", _vec(g.size))
    elif isinstance(g, Sphere):
        _sub(_sub(geo, "sphere"), "radius", _num(g.radius))
    elif isinstance(g, Cylinder):
        c = _sub(geo, "cylinder")
        _sub(c, "radius", _num(g.radius))
        _sub(c, "length", _num(g.length))
    elif isinstance(g, Capsule):
        c = _sub(geo, "capsule")
        _sub(c, "radius", _num(g.radius))
        _sub(c, "length", _num(g.length))
    else:
        raise TypeError(f"unknown geometry {g!r}")


def _write_link(model_el, lk: FlatLink) -> None:
    el = _sub(model_el, "link", name=lk.name)
    _sub(el, "pose", _pose_text(lk.pose))
    if lk.inertial is not None:
        i = lk.inertial
        ine = _sub(el, "inertial")
        _sub(ine, "pose", _vec((*i.com, 0.0, 0.0, 0.0)))
        _sub(ine, "mass", _num(i.mass))
        t = _sub(ine, "inertia")
        for name, v in zip(("ixx", "iyy", "izz", "ixy", "ixz", "iyz"), i.inertia):
            _sub(t, name, _num(v))
    for c in lk.collisions:
        ce = _sub(el, "collision", name=c.name)
        _sub(ce, "pose", _pose_text(c.pose))
        _geometry(ce, c.geometry)
        _surface(ce, c)
    for v in lk.visuals:
        ve = _sub(el, "visual", name=v.name)
        _sub(ve, "pose", _pose_text(v.pose))
        _geometry(ve, v.geometry)
        if v.material is not None:
            me = _sub(ve, "material")
            _sub(me, "ambient", _vec(v.material.rgba))
            _sub(me, "diffuse", _vec(v.material.rgba))


def sdf_contact(c: Contact) -> tuple[str, ...]:
    """The contact properties SDF holds for `c`: one collide_bitmask stands for equal
    contype and conaffinity (SDF's rule, bitmask & bitmask, is then MuJoCo's)."""
    bitmask = ("contype", "conaffinity") if c.contype == c.conaffinity <= 0xFFFF else ()
    return (*bitmask, "torsional", "rolling", "restitution", "stiffness", "damping")


def _surface(ce, c: Collision) -> None:
    k = c.contact
    if c.friction is None and k.is_default():
        return
    surface = _sub(ce, "surface")
    if k.restitution is not None:
        _sub(_sub(surface, "bounce"), "restitution_coefficient", _num(k.restitution))
    if c.friction is not None or k.torsional is not None or k.rolling is not None:
        fr = _sub(surface, "friction")
        if k.torsional is not None:
            _sub(_sub(fr, "torsional"), "coefficient", _num(k.torsional))
        if c.friction is not None:
            ode = _sub(fr, "ode")
            _sub(ode, "mu", _num(c.friction))
            _sub(ode, "mu2", _num(c.friction))
        if c.friction is not None or k.rolling is not None:
            bullet = _sub(fr, "bullet")
            if c.friction is not None:
                _sub(bullet, "friction", _num(c.friction))
            if k.rolling is not None:
                _sub(bullet, "rolling_friction", _num(k.rolling))
    soft = [(tag, v) for tag, v in (("kp", k.stiffness), ("kd", k.damping)) if v is not None]
    bitmask = "contype" in sdf_contact(k) and k.contype != 1
    if bitmask or soft:
        contact = _sub(surface, "contact")
        if bitmask:
            _sub(contact, "collide_bitmask", str(k.contype))
        for engine in ("ode", "bullet") if soft else ():
            e = _sub(contact, engine)
            for tag, v in soft:
                _sub(e, tag, _num(v))


def _write_joint(model_el, j: FlatJoint) -> None:
    d = j.dof
    el = _sub(model_el, "joint", name=j.name, type=j.kind)
    _sub(el, "parent", j.parent)
    _sub(el, "child", j.child)
    _sub(el, "pose", _pose_text(j.pose))
    if d is None:
        return
    axis = _sub(el, "axis")
    _sub(axis, "xyz", _vec(d.axis))
    limit = _sub(axis, "limit")
    _sub(limit, "lower", _num(d.lower if d.limited else -UNLIMITED))
    _sub(limit, "upper", _num(d.upper if d.limited else UNLIMITED))
    _sub(limit, "effort", _num(-1.0 if d.effort is None else d.effort))
    _sub(limit, "velocity", _num(-1.0 if d.velocity is None else d.velocity))
    dyn = _sub(axis, "dynamics")
    _sub(dyn, "damping", _num(d.damping))
    _sub(dyn, "friction", _num(d.friction))
    _sub(dyn, "spring_reference", _num(d.spring_reference))
    _sub(dyn, "spring_stiffness", _num(d.stiffness))


FLAVORS = ("standard", "pybullet")


def sdf_tree(model: Model, units: Units = SI, flavor: str = "standard") -> etree._ElementTree:
    """The SDF document for a model already expressed in `units` with final mesh URIs.

    A tethered or fixed model's joint to the world names the parent `world`, as
    SDFormat says. PyBullet cannot load that; the "pybullet" flavour adds a massless
    link called world instead (NeuroMechFly's way), which libsdformat refuses."""
    if flavor not in FLAVORS:
        raise ModelError(f"unknown SDF flavour {flavor!r}; use one of {', '.join(FLAVORS)}")
    flat_links, flat_joints = expand(model.links, model.joints)
    meta = Meta(units=units, joint_dofs=joint_groups(model), model_name=model.name,
                dummy_links=[lk.name for lk in flat_links if lk.dummy],
                dof_extras=extras_for(model, _EXTRA_DOF_FIELDS), kept=model.meta.get(kept.KEY, []),
                contacts=contact_extras(model, lambda lk, c: sdf_contact(c)), couplings=coupling_extras(model))
    root = etree.Element("sdf", version=SDF_VERSION, nsmap={"scan2sim": NAMESPACE})
    model_el = _sub(root, "model", name=model.name)
    _sub(model_el, f"{{{NAMESPACE}}}meta", meta.to_json())
    if flavor == "pybullet" and any(j.parent == WORLD for j in model.joints):
        anchor = _sub(model_el, "link", name=WORLD)
        _sub(anchor, "pose", _vec((0.0,) * 6))
    for lk in flat_links:
        _write_link(model_el, lk)
    for j in flat_joints:
        _write_joint(model_el, j)
    kept.write_back(model.meta.get(kept.KEY), "sdf", units.name, kept.flat_places(model_el))
    return etree.ElementTree(root)


def write_sdf(model: Model, path: str | Path, units: Units = SI, flavor: str = "standard", force: bool = False,
              inputs=()) -> Path:
    """Write `model` (SI) as SDF in `units`, meshes copied into meshes/ beside it and
    muscles into NAME.muscles.json; all or nothing."""

    def to_xml(m: Model, mesh_uris: dict[str, str]):
        relative_meshes(m, mesh_uris)
        return sdf_tree(m, units, flavor)

    return write_xml_model(model, path, units, to_xml, muscles_side_file=True, force=force, inputs=inputs)


# --- reading -----------------------------------------------------------------------------------------------


def _kids(el) -> dict:
    """The first child of each tag (what `el.find(tag)` gives), in one pass: lxml's
    find costs as much as listing every child, and a link has dozens of lookups."""
    if el is None:
        return {}
    return {c.tag: c for c in el[::-1]}  # backwards, so that the first of a tag wins


def _text(el) -> str:
    """What `(parent.findtext(tag) or "").strip()` gives for the found element."""
    return (el.text or "").strip() if el is not None else ""


class _Reader(FileReader):

    def __init__(self, *args):
        super().__init__(*args)
        self._meshes: dict[str, str] = {}

    def floats(self, el, n: int | None, where: str) -> list[float]:
        text = el.text if el is not None else None
        if text is not None:
            try:
                vals = [float(t) for t in text.split()]
                if (n is None or len(vals) == n) and all(map(math.isfinite, vals)):
                    return vals
            except ValueError:
                pass
        try:  # not the expected numbers: parse_numbers says why
            return parse_numbers(text, n)
        except ValueError as e:
            self.fail(where, str(e))

    def value(self, kids: dict, tag: str, default: float | None, where: str) -> float | None:
        """The number in child `tag` (of those in `kids`), or `default` where it is
        missing or empty."""
        el = kids.get(tag)
        if el is None:
            return default
        text = el.text
        try:
            v = float(text)
            if v - v == 0.0:  # finite
                return v
        except (TypeError, ValueError):
            if not (text or "").strip():
                return default
        return self.floats(el, 1, f"{where}/{tag}")[0]

    def number(self, parent, tag: str, default: float | None, where: str) -> float | None:
        el = parent.find(tag) if parent is not None else None
        return self.value({tag: el} if el is not None else {}, tag, default, where)

    def pose(self, p, where: str) -> tuple[Pose, str]:
        """Pose element `p` (None: identity) and the frame it is relative to ('' = default)."""
        if p is None:
            return IDENTITY, ""
        attrib = p.attrib
        if not attrib or (len(attrib) == 1 and "relative_to" in attrib):  # most poses: six finite numbers
            try:
                x, y, z, r, q, w = map(float, p.text.split())
                s = x + y + z + r + q + w
                if s - s == 0.0:
                    return Pose.from_rpy((x, y, z), (r, q, w)), attrib.get("relative_to", "")
            except (AttributeError, ValueError):
                pass  # the general path below says what is wrong
        fmt = p.get("rotation_format", "euler_rpy")
        vals = self.floats(p, 7 if fmt == "quat_xyzw" else 6, f"{where}/pose")
        if fmt == "quat_xyzw":
            x, y, z, w = vals[3:]
            if not any((x, y, z, w)):
                self.fail(f"{where}/pose", "the quaternion is zero; give a unit quaternion (x y z w)")
            return Pose(tuple(vals[:3]), (w, x, y, z)), p.get("relative_to", "")
        rpy = np.radians(vals[3:]) if p.get("degrees", "false").lower() in ("true", "1") else vals[3:]
        return Pose.from_rpy(vals[:3], rpy), p.get("relative_to", "")

    def geometry(self, kids: dict, where: str):
        g, kind, w = self.shape(kids.get("geometry"), where, "has no geometry")
        gk = _kids(g)
        if kind == "mesh":
            uri = _text(gk.get("uri"))
            if not uri:
                self.fail(w, "mesh has no <uri>")
            if "submesh" in gk:
                self.fail(w, "submeshes are not supported; split the mesh file")
            scale = self.floats(gk["scale"], 3, f"{w}/scale") if "scale" in gk else [1.0] * 3
            return Mesh(self.mesh_path(uri, f"{w}/uri"), tuple(scale))
        if kind == "box":
            return Box(tuple(self.floats(gk.get("size"), 3, f"{w}/size")))
        if kind == "sphere":
            return Sphere(self.value(gk, "radius", 1.0, w))
        if kind in ("cylinder", "capsule"):
            cls = Cylinder if kind == "cylinder" else Capsule
            return cls(self.value(gk, "radius", 1.0, w), self.value(gk, "length", 1.0, w))
        self.fail(w, f"{kind} geometry is not supported; use a mesh, box, sphere, cylinder or capsule")

    def mesh_path(self, uri: str, where: str) -> str:
        """Resolved once per distinct URI (a big model names the same few files often)."""
        if uri not in self._meshes:
            self._meshes[uri] = resolve_mesh_uri(uri, self.file_dir, self.allow_outside, where, self.model_dir)
        return self._meshes[uri]

    def values(self, el, spec: tuple[tuple[str, float], ...], where: str) -> tuple[float, ...]:
        """The numbers in the children of `el` named in `spec` (tag, default), as
        `value` reads each, in one pass over the children."""
        texts = {c.tag: c.text for c in el[::-1]} if el is not None else {}
        try:
            vals = tuple([float(texts[tag]) if tag in texts else default for tag, default in spec])
            total = sum(vals)
            if total - total == 0.0:  # all finite
                return vals
        except (TypeError, ValueError):
            pass  # an empty or bad number: value says which, or gives the default
        kids = _kids(el)
        return tuple([self.value(kids, tag, default, where) for tag, default in spec])

    def inertial(self, el, where: str) -> Inertial | None:
        if el is None:
            return None
        k = _kids(el)
        pose, rel = self.pose(k.get("pose"), f"{where}/inertial")
        if rel:
            self.fail(f"{where}/inertial/pose", "relative_to is not supported on inertials")
        mass = self.value(k, "mass", 1.0, f"{where}/inertial")
        return _inertial(pose, mass, self.values(k.get("inertia"), _INERTIA, f"{where}/inertial/inertia"))

    def collision_friction(self, el, kids: dict) -> float | None:
        if "surface" not in kids:
            return None
        fr = el.find("surface/friction")
        if fr is None:
            return None
        for tag in ("ode/mu", "bullet/friction"):
            if fr.find(tag) is not None:
                return self.number(fr, tag, None, "surface/friction")
        return None

    def contact(self, el, kids: dict, where: str) -> Contact:
        """The contact properties of a collision's <surface> (the first of ode's and
        bullet's where both give one)."""
        s = kids.get("surface")
        if s is None:
            return Contact()
        w = f"{where}/surface"

        def first(*paths):
            for path in paths:
                if s.find(path) is not None:
                    v = self.number(s, path, None, w)
                    if v is not None and v < 0:
                        self.fail(f"{w}/{path}", f"is {v:g}; it must be >= 0")
                    return v
            return None

        values = {"torsional": first("friction/torsional/coefficient"), "rolling": first("friction/bullet/rolling_friction"),
                  "restitution": first("bounce/restitution_coefficient"),
                  "stiffness": first("contact/ode/kp", "contact/bullet/kp"),
                  "damping": first("contact/ode/kd", "contact/bullet/kd")}
        bitmask = first("contact/collide_bitmask")
        if bitmask is not None:
            if bitmask != int(bitmask) or bitmask > 0xFFFF:
                self.fail(f"{w}/contact/collide_bitmask", f"is {bitmask:g}; give a whole number from 0 to 65535")
            values.update(contype=int(bitmask), conaffinity=int(bitmask))
        return Contact(**values)

    def material(self, m, name: str | None) -> Material | None:
        if m is None:
            return None
        for tag in ("diffuse", "ambient"):
            c = m.find(tag)
            if c is not None and (c.text or "").strip():
                vals = self.floats(c, None, f"material/{tag}")
                if len(vals) in (3, 4):
                    return Material(f"{name}_material", tuple((vals + [1.0])[:4]))
        return None


def _inertial(pose: Pose, mass: float, vals: tuple[float, ...]) -> Inertial:
    if pose.quat == (1.0, 0.0, 0.0, 0.0) and max(map(abs, vals)) < 1e300:
        return Inertial(mass, pose.xyz, vals)  # what the rotation below gives for no rotation
    # The tensor is about the inertial frame's axes: rotate it into the link's.
    r = pose.rotation
    return Inertial.from_tensor(mass, pose.xyz, r @ Inertial(mass, (0, 0, 0), vals).tensor @ r.T)


def _find_model(root, reader: _Reader):
    if local(root.tag) != "sdf":
        reader.fail("", f"the root element is <{local(root.tag)}>, not <sdf>; is this an SDF file?")
    models = root.findall("model") or [m for w in root.findall("world") for m in w.findall("model")]
    if not models:
        reader.fail("sdf", "holds no <model>")
    if len(models) > 1:
        reader.fail("sdf", f"holds {len(models)} models; put one model per file")
    model_el = models[0]
    if model_el.find("model") is not None:
        reader.fail(f"model {model_el.get('name')!r}", "nested models are not supported; flatten the model")
    if model_el.find("include") is not None:
        reader.fail(f"model {model_el.get('name')!r}", "<include> is not supported; inline the included model")
    return model_el


def read_sdf(path: str | Path, units: Units | None = None, allow_outside_paths: bool = False,
             model_dir: str | Path | None = None) -> Model:
    """Read an SDF model into an SI Model. `units` overrides the file's recorded unit
    system (SDF itself has none: a foreign file in mm and g needs MM_G)."""
    path = Path(path)
    reader = _Reader(path, Path(model_dir) if model_dir else path.parent, allow_outside_paths)
    data = read_input_bytes(path, "SDF file", "model", error=ModelError)
    check_xml_bytes(data, str(path), "SDF")
    scanned = scan(data)
    if scanned is not None:
        try:
            return _read_scanned(scanned, path, reader, units)
        except ModelError:
            pass  # the element reader below says what is wrong, in its words
    root = parse_xml_bytes(data, str(path), "SDF")
    model_el = _find_model(root, reader)
    meta_el = model_el.find(f"{{{NAMESPACE}}}meta")
    meta = Meta.from_json(meta_el.text or "{}", reader.source) if meta_el is not None else None

    # The model's own <pose> places it in a world; the Model keeps model-frame poses.
    unread = [("", el) for el in kept.unread(model_el, _READ["model"])]
    link_els = model_el.findall("link")
    names = [el.get("name") or "" for el in link_els]
    joint_els = model_el.findall("joint")
    joint_kids = [_kids(j) for j in joint_els]
    children = {_text(k.get("child")) for k in joint_kids}
    # A massless, shapeless link called world that no joint moves is the tether's anchor,
    # which libsdformat reserves; read it as the world frame itself.
    world_links = {el.get("name") for el in link_els if el.get("name") == WORLD and el.get("name") not in children
                   and el.find("visual") is None and el.find("collision") is None
                   and (reader.number(el.find("inertial"), "mass", 0.0, "") or 0.0) <= 0.0}

    flat_links: list[FlatLink] = []
    raw_poses: dict[str, tuple[Pose, str]] = {}
    for el, name in zip(link_els, names):
        if not name:
            reader.fail("link", "a link has no name")
        if name in world_links:
            continue
        where = f"link {name!r}"
        first, visual_els, collision_els = {}, [], []
        for c in el:
            tag = c.tag
            if tag not in first:
                first[tag] = c
            if tag == "visual":
                visual_els.append(c)
            elif tag == "collision":
                collision_els.append(c)
        unread.extend((f"link:{name}", c) for c in kept.unread(el, _READ["link"]))
        raw_poses[name] = reader.pose(first.get("pose"), where)
        visuals = []
        for k, v in enumerate(visual_els):
            vk = _kids(v)
            visuals.append(Visual(v.get("name") or f"{name}_visual_{k}", reader.geometry(vk, f"{where}/visual"),
                                  reader.pose(vk.get("pose"), f"{where}/visual")[0],
                                  reader.material(vk.get("material"), v.get("name"))))
        collisions = []
        for k, c in enumerate(collision_els):
            ck = _kids(c)
            collisions.append(Collision(c.get("name") or f"{name}_collision_{k}",
                                        reader.geometry(ck, f"{where}/collision"),
                                        reader.pose(ck.get("pose"), f"{where}/collision")[0],
                                        reader.collision_friction(c, ck), reader.contact(c, ck, f"{where}/collision")))
        flat_links.append(FlatLink(name, IDENTITY, reader.inertial(first.get("inertial"), where), visuals, collisions))

    def joints(link_poses):
        return [_read_joint(el, k, reader, link_poses, world_links) for el, k in zip(joint_els, joint_kids)]

    for el in joint_els:
        unread.extend((f"joint:{el.get('name')}", c) for c in kept.unread(el, _READ["joint"]))
    return _model(path, model_el.get("name"), meta, units, flat_links, raw_poses, joints, reader, unread)


def _model(path: Path, name: str | None, meta: Meta | None, units: Units | None, flat_links: list[FlatLink],
           raw_poses: dict[str, tuple[Pose, str]], joints, reader: _Reader, unread=()) -> Model:
    """The Model from the links read, their poses as written, and `joints(link_poses)`,
    whichever reader read them; `unread`: (parent, element) of what the Model cannot hold."""
    file_units = units or (meta.units if meta else SI)
    link_poses = _resolve_link_poses(raw_poses, reader)
    for lk in flat_links:
        lk.pose = link_poses[lk.name]
    flat_joints = joints(link_poses)
    _unlimit_tether(flat_joints, flat_links, reader)
    merged = {} if meta else merge_massless_fixed(flat_links, flat_joints)
    mark_dummies(flat_links, flat_joints, set(meta.dummy_links) if meta else None)
    links, model_joints = fold(flat_links, flat_joints, meta.joint_dofs if meta else None, source=reader.source)
    if meta:
        apply_contact_extras(links, meta.contacts, reader.source)
        apply_coupling_extras(model_joints, meta.couplings, reader.source)
        for j in model_joints:
            for i, d in enumerate(j.dofs):
                for key, value in meta.dof_extras.get(d.name, {}).items():
                    if key in _EXTRA_DOF_FIELDS:
                        setattr(j.dofs[i], key, float(value))
    muscles, wraps = read_muscles_sidecar(path)
    info = {"source": str(path), "source_units": file_units.name, **merged_note(merged)}
    kept.record(info, meta.kept if meta else None, "sdf", unread, file_units.name, reader.source)
    return from_units(Model(name or path.stem, links, model_joints, muscles, info, wraps), file_units)


def _scanned_geometry(g: tuple, reader: _Reader, link: str, role: str):
    kind = g[0]
    if kind == "mesh":
        where = f"link {link!r}/{role}/geometry/mesh"
        if not g[1]:
            reader.fail(where, "mesh has no <uri>")
        return Mesh(reader.mesh_path(g[1], f"{where}/uri"), tuple(g[2]) if g[2] is not None else (1.0, 1.0, 1.0))
    if kind == "box":
        return Box(g[1])
    if kind == "sphere":
        return Sphere(g[1])
    return (Cylinder if kind == "cylinder" else Capsule)(g[1], g[2])


def _scanned_material(colours: tuple | None, name: str | None) -> Material | None:
    """As _Reader.material: the first of diffuse and ambient with 3 or 4 numbers."""
    for vals in colours or ():
        if vals is not None and len(vals) in (3, 4):
            return Material(f"{name}_material", tuple((list(vals) + [1.0])[:4]))
    return None


def _read_scanned(scanned: tuple, path: Path, reader: _Reader, units: Units | None) -> Model:
    """The Model from what sdf_scan.c read (see its header for the tuples), built as
    the element reader builds it. Any ModelError sends the file to that reader."""
    model_name, meta_text, links, joint_recs = scanned
    meta = Meta.from_json(meta_text or "{}", reader.source) if meta_text is not None else None
    children = {j[3] for j in joint_recs}
    world_links = {lk[0] for lk in links if lk[0] == WORLD and lk[0] not in children and not lk[4] and not lk[5]
                   and (lk[3][1] if lk[3] is not None and lk[3][1] is not None else 0.0) <= 0.0}
    flat_links: list[FlatLink] = []
    raw_poses: dict[str, tuple[Pose, str]] = {}
    for name, pose, rel, inertial, visual_recs, collision_recs in links:
        if name in world_links:
            continue
        raw_poses[name] = (pose, rel)
        visuals = [Visual(vname or f"{name}_visual_{k}", _scanned_geometry(g, reader, name, "visual"),
                          vpose, _scanned_material(colours, vname))
                   for k, (vname, vpose, g, colours) in enumerate(visual_recs)]
        collisions = [Collision(cname or f"{name}_collision_{k}",
                                _scanned_geometry(g, reader, name, "collision"), cpose, friction)
                      for k, (cname, cpose, g, friction) in enumerate(collision_recs)]
        if inertial is not None:
            ipose, mass, vals = inertial
            inertial = _inertial(ipose, 1.0 if mass is None else mass, vals)
        flat_links.append(FlatLink(name, IDENTITY, inertial, visuals, collisions))

    def joints(link_poses):
        return [_scanned_joint(rec, reader, link_poses, world_links) for rec in joint_recs]

    return _model(path, model_name, meta, units, flat_links, raw_poses, joints, reader)


def _scanned_joint(rec: tuple, reader: _Reader, link_poses: dict[str, Pose], world_links: set[str]) -> FlatJoint:
    name, kind, parent, child, pose, rel, axis = rec
    dof_type = DOF_TYPES.get(kind, False)
    if dof_type is False:
        reader.fail(f"joint {name!r}", f"type {kind!r} is not supported")
    if parent in world_links:
        parent = WORLD
    if not ((parent == WORLD or parent in link_poses) and (child == WORLD or child in link_poses)):
        _check_ends(parent, child, link_poses, reader, f"joint {name!r}")
    if rel and rel != child:
        pose = _joint_pose(pose, rel, child, link_poses, reader, f"joint {name!r}")
    if dof_type is None:
        return FlatJoint(name, parent, child, pose, None)
    if axis is None or axis[0] is None:
        reader.fail(f"joint {name!r}", "has no <axis><xyz>")
    xyz, expressed, use_parent_model, limit, dynamics = axis
    use_parent_model = bool(use_parent_model) and use_parent_model.lower() in ("true", "1")
    if expressed or use_parent_model:
        xyz = _joint_axis(xyz, expressed, use_parent_model, name, child, pose, link_poses, reader, f"joint {name!r}")
    return FlatJoint(name, parent, child, pose, _dof(name, kind, dof_type, xyz, limit, dynamics))


def _resolve_link_poses(raw: dict[str, tuple[Pose, str]], reader: _Reader) -> dict[str, Pose]:
    """Model-frame link poses; `relative_to` chains are followed without recursion (a
    long chain of links each relative to the last must not exhaust the stack)."""
    out: dict[str, Pose] = {}
    for start in raw:
        pose, rel = raw[start]
        if rel in ("", "__model__") or (rel in out and start not in out):  # written in a frame already placed
            out[start] = pose if rel in ("", "__model__") else out[rel] @ pose
            continue
        path, on_path, name = [], set(), start
        while name not in out:
            pose, rel = raw[name]
            if rel in ("", "__model__"):
                out[name] = pose
                break
            if rel not in raw:
                reader.fail(f"link {name!r}/pose", f"relative_to names {rel!r}, which is not a link of this model")
            if rel in on_path or rel == name:
                reader.fail(f"link {name!r}/pose", f"relative_to forms a cycle through {rel!r}")
            path.append(name)
            on_path.add(name)
            name = rel
        for name in reversed(path):
            pose, rel = raw[name]
            out[name] = out[rel] @ pose
    return out


def _check_ends(parent: str, child: str, link_poses: dict[str, Pose], reader: _Reader, where: str) -> None:
    if (parent != WORLD and parent not in link_poses) or (child != WORLD and child not in link_poses):
        for role, link in (("parent", parent), ("child", child)):
            if link != WORLD and link not in link_poses:
                reader.fail(f"{where}/{role}", f"names link {link!r}, which does not exist in this model")


def _joint_pose(pose: Pose, rel: str, child: str, link_poses: dict[str, Pose], reader: _Reader, where: str) -> Pose:
    """A joint's pose relative to its child link, from the pose written relative to `rel`."""
    if rel in ("", child):
        return pose
    if rel in link_poses:
        return link_poses[child].inverse() @ link_poses[rel] @ pose
    if rel == "__model__":
        return link_poses[child].inverse() @ pose
    reader.fail(f"{where}/pose", f"relative_to names {rel!r}, which is not a link of this model")


def _joint_axis(axis, expressed: str, use_parent_model: bool, name: str, child: str, pose: Pose,
                link_poses: dict[str, Pose], reader: _Reader, where: str):
    """The axis in the joint frame, from the axis written in the frame `expressed` names."""
    if expressed == "__model__" or use_parent_model:
        return (link_poses[child] @ pose).rotation.T @ np.array(axis)
    if expressed and expressed not in ("", name):
        if expressed not in link_poses:
            reader.fail(f"{where}/axis/xyz", f"expressed_in names {expressed!r}, which is not a link of this model")
        return (link_poses[child] @ pose).rotation.T @ link_poses[expressed].rotation @ np.array(axis)
    return axis


def _dof(name: str, kind: str, dof_type: str, axis, limit: tuple[float, ...], dynamics: tuple[float, ...]) -> Dof:
    lower, upper, effort, velocity = limit
    limited = kind != "continuous" and abs(lower) < UNLIMITED and abs(upper) < UNLIMITED
    damping, stiffness, reference, friction = dynamics
    return Dof(name, dof_type, (float(axis[0]), float(axis[1]), float(axis[2])),
               lower if limited else None, upper if limited else None,
               None if effort < 0 else effort, None if velocity < 0 else velocity,
               damping=damping, stiffness=stiffness, spring_reference=reference, friction=friction)


def _read_joint(el, kids: dict, reader: _Reader, link_poses: dict[str, Pose], world_links: set[str]) -> FlatJoint:
    name = el.get("name") or ""
    where = f"joint {name!r}"
    if not name:
        reader.fail("joint", "a joint has no name")
    kind = el.get("type", "")
    if kind not in DOF_TYPES:
        reader.fail(where, f"type {kind!r} is not supported; use revolute, continuous, prismatic or fixed "
                           "(model universal or ball joints as chains of revolute joints)")
    parent = _text(kids.get("parent"))
    child = _text(kids.get("child"))
    if parent in world_links:
        parent = WORLD
    _check_ends(parent, child, link_poses, reader, where)
    pose, rel = reader.pose(kids.get("pose"), where)
    pose = _joint_pose(pose, rel, child, link_poses, reader, where)
    dof_type = DOF_TYPES[kind]
    if dof_type is None:
        return FlatJoint(name, parent, child, pose, None)
    axis_el = kids.get("axis")
    ak = _kids(axis_el)
    if axis_el is None or "xyz" not in ak:
        reader.fail(where, "has no <axis><xyz>; give the axis it moves about")
    xyz_el = ak["xyz"]
    axis = reader.floats(xyz_el, 3, f"{where}/axis/xyz")
    axis = _joint_axis(axis, xyz_el.get("expressed_in", ""),
                       _text(ak.get("use_parent_model_frame")).lower() in ("true", "1"), name, child, pose,
                       link_poses, reader, where)
    limit = reader.values(ak.get("limit"), _LIMIT, f"{where}/axis/limit")
    dynamics = reader.values(ak.get("dynamics"), _DYNAMICS, f"{where}/axis/dynamics")
    return FlatJoint(name, parent, child, pose, _dof(name, kind, dof_type, axis, limit, dynamics))


def _unlimit_tether(flat_joints: list[FlatJoint], flat_links: list[FlatLink], reader: _Reader) -> None:
    """PyBullet reads lower > upper as 'no limit', and NeuroMechFly's tether (world ->
    prismatic -> prismatic -> hinge) relies on it. Accept that on the tether chain from
    the world through massless links only; anywhere else it is an error."""
    if not any(j.dof is not None and j.dof.limited and j.dof.lower > j.dof.upper for j in flat_joints):
        return
    by_child = {j.child: j for j in flat_joints}
    massless = {lk.name for lk in flat_links if lk.inertial is None or lk.inertial.mass <= 0}
    top: dict[str, str] = {}
    # joint name -> the parent where its walk up through massless links ends
    for j in flat_joints:
        chain, cur = [j], j
        while cur.name not in top and cur.parent in massless and cur.parent in by_child and len(chain) <= len(by_child):
            cur = by_child[cur.parent]
            chain.append(cur)
        end = top.get(cur.name, cur.parent)
        for c in chain:
            top[c.name] = end
    tether = {name for name, end in top.items() if end == WORLD}
    for j in flat_joints:
        d = j.dof
        if d is None or not d.limited or d.lower <= d.upper:
            continue
        if j.name in tether:
            d.lower = d.upper = None
        else:
            reader.fail(f"joint {j.name!r}/axis/limit",
                        f"lower limit {d.lower} is above upper limit {d.upper}; swap them "
                        "(or remove both for an unlimited joint)")
