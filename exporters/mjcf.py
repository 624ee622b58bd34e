"""MJCF (MuJoCo XML) writer; the reader is in mjcf_read.py.

One <body> per link, nested as the tree; a multi-DoF joint is several hinge or
slide joints in the child body, in order (MuJoCo applies them like the Model
does: each about the frame the previous ones moved). Inertials are explicit with
inertiafromgeom="false", angles in radians, meshes copied into meshes/ beside the
file. What MJCF cannot hold (joint names, DoF velocity limits, fixed joints,
joint frame orientations, muscle pennation) travels in <custom><text> blocks."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
from lxml import etree

from . import kept
from .checks import principal_moments
from .meta import Meta, contact_extras, extras_for, joint_groups
from .mjcf_read import EXTRAS_TEXT, META_TEXT, MUSCLE_RANGE, REFERENCES, UNNAMED_KEY, read_mjcf
from . import mjcf_muscles
from .xmlnum import element as _sub, number as _num, vector as _vec
from .model import (WORLD, Box, Capsule, Collision, Cylinder, Joint, Link, Material, Mesh, Model, ModelError,
                    Sphere, Visual)
from .kinematics import Kinematics, dof_motion
from .transforms import Pose
from .units import SI, Units, gravity
from .xmlwrite import write_xml_model

__all__ = ["write_mjcf", "read_mjcf", "mjcf_tree"]

MUJOCO_MIN_INERTIA = 1e-14
"""MuJoCo's compiler refuses a fullinertia with a principal moment below mjEPS."""
MUJOCO_MIN_MASS = 1e-15
"""mjMINVAL: MuJoCo refuses moving bodies lighter than this."""
_EXTRA_DOF_FIELDS = ("velocity",)
MAX_BODY_DEPTH = 253
"""Links in the longest chain from the root: <mujoco><worldbody> and a body's own
elements take the rest of libxml2's 256-element depth limit (MuJoCo's is 500)."""
LOCKED_RANGE = 1e-9
"""Half width (relative, in the file's units) of the range written for a locked DoF."""
VISUAL_GROUP = 1
COLLISION_GROUP = 3
WRAP_GROUP = 4
"""Muscle wrapping geoms: no contacts, no mass (inertias are explicit), hidden by default."""
"""Hidden by default in MuJoCo's viewer, so collision shapes do not cover the visual meshes."""
DEFAULT_FRICTION = ("0.005", "0.0001")
"""MuJoCo's torsional and rolling friction defaults, kept when the sliding one is set."""




def _place(el, pose: Pose) -> None:
    """pos and quat attributes, left out where they are MuJoCo's defaults."""
    if any(v != 0.0 for v in pose.xyz):
        el.set("pos", _vec(pose.xyz))
    if pose.quat != (1.0, 0.0, 0.0, 0.0):
        el.set("quat", _vec(pose.quat))


def _too_light(model: Model, units: Units) -> None:
    """MuJoCo refuses bodies below its numerical floors; an SI insect is below them."""
    low = []
    for lk, moments in zip(model.links, principal_moments([lk.inertial for lk in model.links])):
        i = lk.inertial
        smallest = min(moments)
        if smallest < MUJOCO_MIN_INERTIA or i.mass < MUJOCO_MIN_MASS:
            low.append((smallest, i.mass, lk.name))
    if low:
        moment, mass, name = min(low)
        fix = ("write the model in mm-g units (--units mm-g)" if units.length < 1e3
               else "make those links larger or merge them into their parents")
        raise ModelError(f"MuJoCo refuses bodies lighter than {MUJOCO_MIN_MASS:g} or with a principal moment of "
                         f"inertia below {MUJOCO_MIN_INERTIA:g}, and in {units.name} units {len(low)} of "
                         f"{len(model.links)} links are (the smallest, {name!r}, has mass {mass:.3g} and moment "
                         f"{moment:.3g}); {fix}")


def units_mujoco_takes(model: Model) -> Units:
    """SI, unless MuJoCo would refuse the model in SI (an insect's links fall below its
    floors) and takes it in mm-g: then MM_G."""
    from .units import MM_G, to_units
    for units in (SI, MM_G):
        try:
            _too_light(to_units(model, units), units)
            return units
        except ModelError:
            continue
    return SI  # neither: writing in SI says why


def _mujoco_range(lower: float, upper: float) -> tuple[float, float]:
    """A locked DoF (lower == upper) gets a sliver of range: MuJoCo needs lower < upper."""
    if lower < upper:
        return lower, upper
    w = LOCKED_RANGE * max(1.0, abs(lower))
    return lower - w, upper + w


class _Names:
    """MuJoCo names must be unique per element type; Model geometry names only per link."""

    def __init__(self):
        self.used: dict[str, set[str]] = {}

    def unique(self, kind: str, wanted: str, prefix: str = "") -> str:
        used = self.used.setdefault(kind, set())
        name = wanted if wanted not in used else f"{prefix}/{wanted}" if prefix else wanted
        k = 2
        base = name
        while name in used:
            name, k = f"{base}_{k}", k + 1
        used.add(name)
        return name


MJCF_CONTACT = ("contype", "conaffinity", "torsional", "rolling", "solref", "solimp", "condim", "margin")
"""The contact properties a geom holds; the others travel in the metadata block."""
_NAME = re.compile(r"""\sname=["']([^"']*)["']""")
_JOINT_SIZES = {"hinge": (1, 1), "slide": (1, 1), "ball": (4, 3), "free": (7, 6)}


def _sizes(root) -> dict[str, int]:
    """nq, nv and nu of the written tree, for kept keyframes."""
    nq = nv = 0
    for el in root.iter("joint", "freejoint"):
        if el.getparent() is not None and el.getparent().tag == "body":
            q, v = _JOINT_SIZES.get("free" if el.tag == "freejoint" else el.get("type", "hinge"), (1, 1))
            nq, nv = nq + q, nv + v
    nu = sum(len(a) for a in root.findall("actuator"))
    return {"qpos": nq, "qvel": nv, "ctrl": nu}


def _unresolved(el, names: set[str], sizes: dict[str, int]) -> str | None:
    for e in el.iter():
        for key in REFERENCES:  # a name the output lacks would make MuJoCo refuse the file
            if e.get(key) is not None and e.get(key) not in names:
                return f"it names {key} {e.get(key)!r}, which the output does not hold"
    for key in el.iter("key"):
        for attr, n in sizes.items():
            given = len((key.get(attr) or "").split())
            if given and given != n:
                return f"its {attr} has {given} numbers for the output's {n}"
        if any(key.get(a) for a in ("act", "mpos", "mquat")):
            return "it sets act, mpos or mquat, which scan2sim cannot check against the output"
    return None


class _Writer:
    def __init__(self, model: Model, units: Units, mesh_files: dict[str, str]):
        self.model = model
        self.units = units
        self.mesh_files = mesh_files
        self.names = _Names()
        self.meshes: dict[tuple, str] = {}
        self.materials: dict[tuple, str] = {}
        self.extras: dict = {"version": 1}
        self.plan = mjcf_muscles.plan(model)
        self.sites = self.plan.sites
        self.wrap_names: dict[str, str] = {}
        self.body_els: dict[str, etree._Element] = {}
        # Starting values as MuJoCo refs, where the Model has them and no coupling or
        # muscle (whose equalities and moving points MuJoCo relates to qpos0) needs q0 = 0.
        self.refs: dict[str, float] = {}
        if any(d.default for d in model.dofs) and not model.muscles and not any(d.coupling for d in model.dofs):
            kin = Kinematics(model)
            self.refs, self.start = kin.values(), kin.transforms()

    def record(self, section: str, key: str, value) -> None:
        self.extras.setdefault(section, {})[key] = value

    def tree(self) -> etree._Element:
        m = self.model
        root = etree.Element("mujoco", model=m.name)
        _sub(root, "compiler", angle="radian", inertiafromgeom="false", autolimits="true")
        _sub(root, "option", gravity=_vec(gravity(self.units)))
        custom = _sub(root, "custom")
        self.asset = _sub(root, "asset")
        world = _sub(root, "worldbody")
        for name, pos in self.sites.get(WORLD, []):
            _sub(world, "site", name=name, pos=_vec(pos))
        for g in self.plan.geoms.get(WORLD, []):
            self.wrap_geom(world, g)
        self.bodies(world)
        if m.muscles:
            self.muscles(_sub(root, "tendon"), _sub(root, "actuator"))
        self.extras["own_sections"] = {"option": 1}
        if self.plan.equalities:
            eq = _sub(root, "equality")
            self.extras["own_sections"]["equality"] = 1
            for joint1, joint2, coef in self.plan.equalities:
                _sub(eq, "joint", joint1=joint1, joint2=joint2, polycoef=_vec(coef))
        self.restore_kept(root, custom, world)
        self.record_muscle_model()
        if m.meta:
            self.extras["model_meta"] = json.loads(json.dumps(m.meta, default=str))
        extras = extras_for(m, _EXTRA_DOF_FIELDS)
        for d in m.dofs:
            # MuJoCo refuses empty ranges; the exact values travel here.
            if d.effort == 0.0:
                extras.setdefault(d.name, {})["effort"] = 0.0
            if d.limited and d.lower == d.upper:
                extras.setdefault(d.name, {}).update(lower=d.lower, upper=d.upper)
        meta = Meta(units=self.units, joint_dofs=joint_groups(m), model_name=m.name, dof_extras=extras,
                    contacts=contact_extras(m, MJCF_CONTACT))
        _sub(custom, "text", name=META_TEXT, data=meta.to_json())
        _sub(custom, "text", name=EXTRAS_TEXT, data=json.dumps(self.extras, sort_keys=True, separators=(",", ":")))
        if len(self.asset) == 0:
            root.remove(self.asset)
        return root

    def placed(self, link: Link) -> Pose:
        """Where MuJoCo's qpos0 puts the link: its pose at the DoFs' starting values
        (written as each joint's ref), else the Model's zero pose."""
        return Pose.from_matrix(self.start[link.name]) if self.refs else link.pose

    def joint_frames(self, j: Joint) -> list[tuple[tuple, np.ndarray]]:
        """Per DoF, its joint's pos and the rotation of its axis in the body frame at
        qpos0. MuJoCo applies a body's joints in order, each by (q - ref) in the body
        frame at qpos0; the Model applies them by q from its zero pose. With refs the
        frame of DoF k is the joint frame moved back by the later DoFs' refs."""
        frame = j.pose.matrix
        out = []
        later = np.eye(4)
        for d in reversed(j.dofs):
            g = frame @ np.linalg.inv(later)
            out.append((tuple(g[:3, 3]), g[:3, :3]))
            if self.refs:
                later = dof_motion(d.type, d.axis, self.refs[d.name]) @ later
        return list(reversed(out))

    def restore_kept(self, root, custom, world) -> None:
        """What a foreign MJCF file held that the Model cannot (kept.py), back in place."""
        entries = [e for e in kept.checked(self.model.meta.get(kept.KEY)) if e["format"] == "mjcf"]
        if not entries:
            return
        sections = {"": root, "custom": custom, "asset": self.asset, "worldbody": world}

        def place(parent: str):
            if parent in sections:
                return sections[parent]
            if parent in ("tendon", "actuator"):
                sections[parent] = root.find(parent)
                if sections[parent] is None:
                    sections[parent] = _sub(root, parent)
                return sections[parent]
            return self.body_els.get(parent[len("body:"):]) if parent.startswith("body:") else None

        names = {el.get("name") for el in root.iter() if el.get("name")}
        for e in entries:
            names.update(m.group(1) for m in _NAME.finditer(e["xml"]))
        sizes = _sizes(root)
        sizes["ctrl"] += sum(e["parent"] == "actuator" for e in entries)
        kept.write_back(entries, "mjcf", self.units.name, place, lambda el: _unresolved(el, names, sizes))

    def bodies(self, world_el) -> None:
        """Every link as a body nested in its parent's, depth first in joint order (a
        stack, not recursion: a long chain must not exhaust Python's)."""
        m = self.model
        links = {lk.name: lk for lk in m.links}
        children: dict[str, list[Joint]] = {}
        for j in m.joints:
            children.setdefault(j.parent, []).append(j)
        from_world = {j.child: j for j in m.joints if j.parent == WORLD}
        roots = m.roots
        stack: list[tuple] = [(world_el, r, None, from_world.get(r.name)) for r in reversed(roots)]
        depth = {r.name: 1 for r in roots}
        while stack:
            parent_el, link, parent_pose, joint = stack.pop()
            el = self.body(parent_el, link, parent_pose, joint)
            kids = children.get(link.name, [])
            for cj in kids:
                depth[cj.child] = depth[link.name] + 1
                if depth[cj.child] > MAX_BODY_DEPTH:
                    raise ModelError(f"MJCF nests each body inside its parent's, and link {cj.child!r} is "
                                     f"{depth[cj.child]} links below the root; XML readers refuse deeper "
                                     f"nesting than this ({MAX_BODY_DEPTH} links: 256 elements in all), so "
                                     "write this model as SDF or URDF, which list links flat")
            stack.extend((el, links[cj.child], self.placed(link), cj) for cj in reversed(kids))

    def body(self, parent_el, link: Link, parent_pose: Pose | None, joint: Joint | None):
        """`joint` is the link's parent joint (None: the root of a free model)."""
        el = _sub(parent_el, "body", name=link.name)
        if link.name in self.model.meta.get(UNNAMED_KEY, ()):
            del el.attrib["name"]  # as the file had it
        self.body_els[link.name] = el
        # The root keeps its pose exactly; the others are relative to their parent body.
        pose = self.placed(link)
        _place(el, pose if parent_pose is None else parent_pose.inverse() @ pose)
        i = link.inertial
        _sub(el, "inertial", pos=_vec(i.com), mass=_num(i.mass), fullinertia=_vec(i.inertia))
        if joint is None:
            _sub(el, "freejoint")
        else:
            self.joint(el, joint)
        for v in link.visuals:
            self.geom(el, link, v, visual=True)
        for c in link.collisions:
            self.geom(el, link, c, visual=False)
        for name, pos in self.sites.get(link.name, []):
            _sub(el, "site", name=name, pos=_vec(pos))
        for g in self.plan.geoms.get(link.name, []):
            self.wrap_geom(el, g)
        for mb in self.plan.moving.get(link.name, []):
            self.moving_body(el, link, mb)
        return el

    def joint(self, body_el, j: Joint) -> None:
        if j.is_fixed:
            if j.name != f"{j.child}_fixed" or not j.pose.is_identity(0.0):
                self.record("fixed_joints", j.child, {"name": j.name, "xyz": list(j.pose.xyz),
                                                      "quat": list(j.pose.quat)})
            return
        if j.pose.quat != (1.0, 0.0, 0.0, 0.0):
            self.record("joint_frames", j.name, list(j.pose.quat))
        frames = self.joint_frames(j)
        for d, (pos, rot) in zip(j.dofs, frames):
            el = _sub(body_el, "joint", name=d.name, type=d.type)
            if any(v != 0.0 for v in pos):
                el.set("pos", _vec(pos))
            el.set("axis", _vec(rot @ np.asarray(d.axis, dtype=float)))
            if self.refs and self.refs[d.name] != 0.0:
                el.set("ref", _num(self.refs[d.name]))
            if d.limited:
                el.set("limited", "true")
                el.set("range", _vec(_mujoco_range(d.lower, d.upper)))
            if d.effort:
                el.set("actuatorfrclimited", "true")
                el.set("actuatorfrcrange", _vec((-d.effort, d.effort)))
            for attr, value in (("damping", d.damping), ("stiffness", d.stiffness), ("springref", d.spring_reference),
                                ("armature", d.armature), ("frictionloss", d.friction)):
                if value != 0.0:
                    el.set(attr, _num(value))

    def geom(self, body_el, link: Link, g: Visual | Collision, visual: bool) -> None:
        name = self.names.unique("geom", g.name, link.name)
        if name != g.name:
            self.record("geom_names", name, g.name)
        el = _sub(body_el, "geom", name=name)
        shape = g.geometry
        if isinstance(shape, Mesh):
            el.set("type", "mesh")
            el.set("mesh", self.mesh_asset(shape))
        elif isinstance(shape, Box):
            el.set("type", "box")
            el.set("size", _vec(np.asarray(shape.size, dtype=float) / 2))
        elif isinstance(shape, Sphere):
            el.set("type", "sphere")
            el.set("size", _num(shape.radius))
        elif isinstance(shape, (Cylinder, Capsule)):
            el.set("type", "cylinder" if isinstance(shape, Cylinder) else "capsule")
            el.set("size", _vec((shape.radius, shape.length / 2)))
        else:
            raise ModelError(f"link {link.name!r} {g.name!r}: unknown geometry {shape!r}")
        _place(el, g.pose)
        if visual:
            el.set("contype", "0")
            el.set("conaffinity", "0")
            el.set("group", str(VISUAL_GROUP))
            if g.material is not None:
                el.set("material", self.material_asset(g.material))
        else:
            el.set("group", str(COLLISION_GROUP))
            c = g.contact
            if (c.contype, c.conaffinity) != (1, 1):
                el.set("contype", str(c.contype))
                el.set("conaffinity", str(c.conaffinity))
            given = [g.friction, c.torsional, c.rolling]
            while given and given[-1] is None:
                given.pop()
            if given:  # as many numbers as set: MuJoCo's defaults stand for the rest
                el.set("friction", " ".join(_num(v) if v is not None else d for v, d in
                                            zip(given, ("1", *DEFAULT_FRICTION))))
            for attr in ("solref", "solimp"):
                if getattr(c, attr) is not None:
                    el.set(attr, _vec(getattr(c, attr)))
            if c.condim is not None:
                el.set("condim", str(c.condim))
            if c.margin is not None:
                el.set("margin", _num(c.margin))

    def mesh_asset(self, shape: Mesh) -> str:
        key = (self.mesh_files[shape.path], tuple(shape.scale))
        if key not in self.meshes:
            name = self.names.unique("mesh", Path(key[0]).stem)
            self.meshes[key] = name
            # inertia="shell": MuJoCo computes a mesh's volume even when inertiafromgeom is
            # false and refuses tiny ones; the shell mode does not, and its result is unused.
            _sub(self.asset, "mesh", name=name, file=key[0], scale=_vec(shape.scale), inertia="shell")
        return self.meshes[key]

    def material_asset(self, mat: Material) -> str:
        key = (mat.name, tuple(mat.rgba))
        if key not in self.materials:
            name = self.names.unique("material", mat.name)
            if name != mat.name:
                self.record("material_names", name, mat.name)
            self.materials[key] = name
            _sub(self.asset, "material", name=name, rgba=_vec(mat.rgba))
        return self.materials[key]

    def wrap_geom(self, body_el, g) -> None:
        name = self.names.unique("geom", g.name)
        self.wrap_names[g.name] = name
        el = _sub(body_el, "geom", name=name, type=g.shape, size=_vec(g.size), contype="0", conaffinity="0",
                  group=str(WRAP_GROUP))
        _place(el, g.pose)
        if g.side_site is not None:
            _sub(body_el, "site", name=g.side_site[0], pos=_vec(g.side_site[1]))

    def moving_body(self, body_el, link: Link, mb) -> None:
        """A moving path point: a light body sliding along x, y, z (each coupled to its DoF)."""
        el = _sub(body_el, "body", name=mb.name)
        _place(el, Pose(mb.position))
        i = link.inertial
        mass = max(mjcf_muscles.MOVING_MASS * i.mass, MUJOCO_MIN_MASS * 10)
        inertia = max(mass * 1e-6 * self.model.extent() ** 2, MUJOCO_MIN_INERTIA * 10)
        _sub(el, "inertial", pos="0 0 0", mass=_num(mass), diaginertia=_vec((inertia,) * 3))
        for name, axis, _ in mb.slides:
            _sub(el, "joint", name=name, type="slide", axis=_vec(axis))
        _sub(el, "site", name=mb.site)

    def record_muscle_model(self) -> None:
        """What MJCF cannot say about muscles, for scan2sim's own reader."""
        if not (self.model.muscles or self.plan.equalities):
            return
        from .model_json import _coupling, muscle_to_dict, wrap_to_dict
        self.extras["muscle_model"] = {
            "muscles": [muscle_to_dict(mu) for mu in self.model.muscles],
            "wrap_surfaces": [wrap_to_dict(w) for w in self.model.wrap_surfaces],
            "couplings": {d.name: _coupling(d.coupling) for d in self.model.dofs if d.coupling is not None},
            "defaults": {d.name: d.default for d in self.model.dofs if d.default != 0.0},
            "moving_bodies": [mb.name for bodies in self.plan.moving.values() for mb in bodies],
            "wrap_geoms": [g.name for geoms in self.plan.geoms.values() for g in geoms],
            "notes": self.plan.notes}

    def muscles(self, tendon_el, actuator_el) -> None:
        r0, r1 = MUSCLE_RANGE
        for mu in self.model.muscles:
            spatial = _sub(tendon_el, "spatial", name=mu.name)
            for item in self.plan.tendons[mu.name]:
                if item[0] == "site":
                    _sub(spatial, "site", site=item[1])
                else:
                    _sub(spatial, "geom", geom=self.wrap_names[item[1]], sidesite=item[2])
            # MuJoCo derives L0 = (lr1 - lr0) / (r1 - r0) and LT = lr0 - r0 * L0 from these.
            l0, lt = mu.optimal_fiber_length, mu.tendon_slack_length
            _sub(actuator_el, "muscle", name=mu.name, tendon=mu.name, force=_num(mu.max_isometric_force),
                 vmax=_num(mu.max_contraction_velocity), range=_vec(MUSCLE_RANGE),
                 lengthrange=_vec((lt + r0 * l0, lt + r1 * l0)))
            self.record("muscles", mu.name, {"pennation_angle": mu.pennation_angle, "optimal_fiber_length": l0,
                                             "tendon_slack_length": lt})


def mjcf_tree(model: Model, units: Units, mesh_files: dict[str, str]) -> etree._Element:
    """The <mujoco> element for a model already in `units`; `mesh_files` maps each
    mesh path to the file name written in the XML."""
    return _Writer(model, units, mesh_files).tree()


def write_mjcf(model: Model, path: str | Path, units: Units = SI, force: bool = False, inputs=()) -> Path:
    """Write `model` (SI) as MJCF in `units`, meshes copied into meshes/ beside it."""
    return write_xml_model(model, path, units, lambda m, mesh_uris: mjcf_tree(m, units, mesh_uris),
                           checks=[lambda m: _too_light(m, units)], force=force, inputs=inputs)
