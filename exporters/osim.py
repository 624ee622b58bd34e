"""OpenSim model writer (`.osim`, OpenSimDocument 40000); the reader is in osim_read.py.

Lets a user check a scan2sim model in OpenSim. Each link becomes a Body, each joint a
CustomJoint (a WeldJoint when fixed) whose SpatialTransform holds the translations, then
the rotations, of the Model's DoFs; the joint must list its slides before its hinges,
as OpenSim applies them. A DoF coupled to a DoF of another joint gets a coordinate of
its own in its joint, tied to the leading one by a CoordinateCouplerConstraint, since a
transform axis may only use its own joint's coordinates. Meshes are copied into
Geometry/ beside the file (VTK files as STL); muscles keep all three point kinds,
their wraps and Hill parameters."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from lxml import etree

from scan2sim.outputs import check_output, file_mark

from .files import copy_meshes, staged_output
from .xmlnum import element as _sub, number as _num, vector as _vec
from .model import MILLARD_CURVES, WORLD, Coupling, Curve, Dof, Joint, Mesh, Model, ModelError, Muscle
from .transforms import Pose

VERSION = "40000"
MUSCLE_TAGS = {"thelen2003": "Thelen2003Muscle", "millard2012": "Millard2012EquilibriumMuscle",
               "ekeberg": "Millard2012EquilibriumMuscle"}
QUADRANTS = {"all": "all", "+x": "x", "-x": "-x", "+y": "y", "-y": "-y", "+z": "z", "-z": "-z"}
UNLIMITED = {"hinge": (-math.pi, math.pi), "slide": (-10.0, 10.0)}
Z_UP_GRAVITY = (0.0, 0.0, -9.80665)




def xyz_angles(rotation) -> tuple[float, float, float]:
    """Body-fixed x-y-z angles (OpenSim's orientation) of a rotation matrix."""
    r = np.asarray(rotation, dtype=float)
    b = math.asin(max(-1.0, min(1.0, r[0, 2])))
    if abs(r[0, 2]) < 1 - 1e-12:
        a = math.atan2(-r[1, 2], r[2, 2])
        c = math.atan2(-r[0, 1], r[0, 0])
    else:
        a, c = math.atan2(r[2, 1], r[1, 1]), 0.0
    return a, b, c


def _function(parent, curve: Curve, tag_name: str | None = "function") -> None:
    """A Curve as an OpenSim Function (inside a MultiplierFunction when scaled)."""
    attrs = {"name": tag_name} if tag_name else {}
    holder = parent
    if curve.scale != 1.0:
        holder = _sub(parent, "MultiplierFunction", **attrs)
        inner = _sub(holder, "function")
        _function_body(inner, curve, {})
        _sub(holder, "scale", _num(curve.scale))
        return
    _function_body(holder, curve, attrs)


def _function_body(parent, curve: Curve, attrs: dict) -> None:
    k = curve.kind
    if k == "constant":
        _sub(_sub(parent, "Constant", **attrs), "value", _num(curve.coefficients[0]))
    elif k == "linear":
        _sub(_sub(parent, "LinearFunction", **attrs), "coefficients", _vec(curve.coefficients))
    elif k == "polynomial":
        _sub(_sub(parent, "PolynomialFunction", **attrs), "coefficients", _vec(curve.coefficients))
    else:
        el = _sub(parent, "SimmSpline" if k == "spline" else "PiecewiseLinearFunction", **attrs)
        _sub(el, "x", _vec(curve.x))
        _sub(el, "y", _vec(curve.y))


def _frame(parent, name: str, owner: str, pose: Pose) -> None:
    f = _sub(parent, "PhysicalOffsetFrame", name=name)
    _sub(f, "socket_parent", owner)
    _sub(f, "translation", _vec(pose.xyz))
    _sub(f, "orientation", _vec(xyz_angles(pose.rotation)))


def _body_path(link: str) -> str:
    return "/ground" if link == WORLD else f"/bodyset/{link}"


class _Writer:
    def __init__(self, model: Model, meshes: dict[str, str]):
        from .osim_read import Y_UP_TO_Z_UP

        self.model = model
        # A model read from OpenSim goes back with its ground y-up, others as they are.
        back = np.eye(4)
        if model.meta.get("osim_ground"):
            back[:3, :3] = Y_UP_TO_Z_UP.T
        self.down = Pose.from_matrix(back)
        self.meshes = meshes
        self.joint_of = {d.name: j.name for j in model.joints for d in j.dofs}
        self.couplers: list[tuple[str, str]] = []
        """(dependent coordinate, leading DoF) pairs for CoordinateCouplerConstraints."""
        self.local_coordinate: dict[tuple[str, str], str] = {}

    def coordinate_path(self, dof: str) -> str:
        return f"/jointset/{self.joint_of[dof]}/{dof}"

    def document(self) -> etree._Element:
        m = self.model
        doc = etree.Element("OpenSimDocument", Version=VERSION)
        model = _sub(doc, "Model", name=m.name)
        ground = _sub(model, "Ground", name="ground")
        self.wraps(ground, WORLD)
        gravity = m.meta.get("gravity") if m.meta.get("source_format") == "osim" else Z_UP_GRAVITY
        _sub(model, "gravity", _vec(self.down.rotation @ np.asarray(gravity, dtype=float)))
        _sub(model, "credits", "written by scan2sim")
        _sub(model, "length_units", "meters")
        _sub(model, "force_units", "N")
        bodies = _sub(_sub(model, "BodySet", name="bodyset"), "objects")
        for lk in m.links:
            self.body(bodies, lk)
        joints = _sub(_sub(model, "JointSet", name="jointset"), "objects")
        for j in m.joints:
            self.joint(joints, j)
        constraints = _sub(_sub(model, "ConstraintSet", name="constraintset"), "objects")
        for dependent, leading in self.couplers:
            c = _sub(constraints, "CoordinateCouplerConstraint", name=f"{dependent}_coupler")
            _sub(c, "isEnforced", "true")
            fn = _sub(c, "coupled_coordinates_function")
            _sub(_sub(fn, "LinearFunction"), "coefficients", "1 0")
            _sub(c, "independent_coordinate_names", leading)
            _sub(c, "dependent_coordinate_name", dependent)
            _sub(c, "scale_factor", "1")
        forces = _sub(_sub(model, "ForceSet", name="forceset"), "objects")
        for mu in m.muscles:
            self.muscle(forces, mu)
        return doc

    def body(self, parent, lk) -> None:
        b = _sub(parent, "Body", name=lk.name)
        geometry = _sub(b, "attached_geometry")
        for v in lk.visuals:
            if isinstance(v.geometry, Mesh):
                if not v.pose.is_identity(1e-15):
                    raise ModelError(f"link {lk.name!r} visual {v.name!r}: OpenSim attaches meshes at the body frame; "
                                     "bake the visual's pose into the mesh first")
                g = _sub(geometry, "Mesh", name=v.name)
                _sub(g, "scale_factors", _vec(v.geometry.scale))
                _sub(g, "mesh_file", Path(self.meshes[v.geometry.path]).name)
        self.wraps(b, lk.name)
        i = lk.inertial
        _sub(b, "mass", _num(i.mass))
        _sub(b, "mass_center", _vec(i.com))
        _sub(b, "inertia", _vec(i.inertia))

    def wraps(self, body_el, link: str) -> None:
        mine = [w for w in self.model.wrap_surfaces if w.link == link]
        objects = _sub(_sub(body_el, "WrapObjectSet", name="wrapobjectset"), "objects")
        for w in mine:
            tag = {"sphere": "WrapSphere", "cylinder": "WrapCylinder", "ellipsoid": "WrapEllipsoid",
                   "torus": "WrapTorus"}[w.shape]
            el = _sub(objects, tag, name=w.name)
            pose = self.down @ w.pose if link == WORLD else w.pose
            _sub(el, "xyz_body_rotation", _vec(xyz_angles(pose.rotation)))
            _sub(el, "translation", _vec(pose.xyz))
            _sub(el, "quadrant", QUADRANTS[w.quadrant])
            if w.shape == "sphere":
                _sub(el, "radius", _num(w.dimensions[0]))
            elif w.shape == "cylinder":
                _sub(el, "radius", _num(w.dimensions[0]))
                _sub(el, "length", _num(w.dimensions[1]))
            elif w.shape == "ellipsoid":
                _sub(el, "dimensions", _vec(w.dimensions))
            else:
                _sub(el, "inner_radius", _num(w.dimensions[0]))
                _sub(el, "outer_radius", _num(w.dimensions[1]))

    def joint(self, parent, j: Joint) -> None:
        m = self.model
        parent_pose = Pose() if j.parent == WORLD else m.link(j.parent).pose
        child = m.link(j.child)
        in_parent = parent_pose.inverse() @ child.pose @ j.pose
        if j.parent == WORLD:
            in_parent = self.down @ in_parent
        tag = "WeldJoint" if j.is_fixed else "CustomJoint"
        el = _sub(parent, tag, name=j.name)
        _sub(el, "socket_parent_frame", f"{j.parent}_offset" if j.parent != WORLD else "ground_offset")
        _sub(el, "socket_child_frame", f"{j.child}_offset")
        if not j.is_fixed:
            self.coordinates(el, j)
        frames = _sub(el, "frames")
        _frame(frames, f"{j.parent}_offset" if j.parent != WORLD else "ground_offset", _body_path(j.parent), in_parent)
        _frame(frames, f"{j.child}_offset", _body_path(j.child), j.pose)
        if not j.is_fixed:
            self.spatial_transform(el, j)

    def coordinates(self, el, j: Joint) -> None:
        coords = _sub(el, "coordinates")
        own = {d.name for d in j.dofs}
        for d in j.dofs:
            if d.coupling is None:
                self.coordinate(coords, d.name, d)
        for d in j.dofs:
            c = d.coupling
            if c is not None and c.coordinate is not None and c.coordinate not in own:
                key = (j.name, c.coordinate)
                if key not in self.local_coordinate:
                    name = f"{j.name}_{c.coordinate}"
                    self.local_coordinate[key] = name
                    self.couplers.append((name, c.coordinate))
                    self.coordinate(coords, name, self.model.dof(c.coordinate))

    def coordinate(self, parent, name: str, d: Dof) -> None:
        c = _sub(parent, "Coordinate", name=name)
        _sub(c, "default_value", _num(d.default))
        lo, hi = (d.lower, d.upper) if d.limited else UNLIMITED[d.type]
        locked = d.limited and d.lower == d.upper
        _sub(c, "range", _vec((lo, hi) if not locked else (lo - 1e-9, hi + 1e-9)))
        _sub(c, "clamped", "true" if d.limited else "false")
        _sub(c, "locked", "true" if locked else "false")

    def spatial_transform(self, el, j: Joint) -> None:
        kinds = [d.type for d in j.dofs]
        slides, hinges = [d for d in j.dofs if d.type == "slide"], [d for d in j.dofs if d.type == "hinge"]
        if kinds != ["slide"] * len(slides) + ["hinge"] * len(hinges) or len(slides) > 3 or len(hinges) > 3:
            raise ModelError(f"joint {j.name!r}: OpenSim's CustomJoint applies up to 3 translations, then up to 3 "
                             f"rotations; this joint's DoFs are {kinds}; reorder them or split the joint")
        st = _sub(el, "SpatialTransform")
        for prefix, used in (("rotation", hinges), ("translation", slides)):
            axes = _complete_axes([np.asarray(d.axis, dtype=float) for d in used])
            for k in range(3):
                t = _sub(st, "TransformAxis", name=f"{prefix}{k + 1}")
                d = used[k] if k < len(used) else None
                coordinate, curve = self.axis_law(j, d)
                _sub(t, "coordinates", coordinate or "")
                _sub(t, "axis", _vec(axes[k]))
                _function(t, curve)

    def axis_law(self, j: Joint, d: Dof | None) -> tuple[str | None, Curve]:
        if d is None:
            return None, Curve("constant", (0.0,))
        c: Coupling | None = d.coupling
        if c is None:
            return d.name, Curve("linear", (1.0, 0.0))
        if c.coordinate is None:
            return None, c.curve
        own = {x.name for x in j.dofs}
        name = c.coordinate if c.coordinate in own else self.local_coordinate[(j.name, c.coordinate)]
        return name, c.curve

    def muscle(self, parent, mu: Muscle) -> None:
        el = _sub(parent, MUSCLE_TAGS[mu.kind], name=mu.name)
        path = _sub(el, "GeometryPath", name="geometrypath")
        points = _sub(_sub(path, "PathPointSet"), "objects")
        for k, p in enumerate(mu.points):
            name = f"{mu.name}-P{k + 1}"
            frame = _body_path(p.link)
            if p.motion is not None:
                pt = _sub(points, "MovingPathPoint", name=name)
                _sub(pt, "socket_parent_frame", frame)
                lead = next(c.coordinate for c in p.motion if c is not None)
                for axis, c in zip("xyz", p.motion):
                    _sub(pt, f"socket_{axis}_coordinate", self.coordinate_path(c.coordinate if c else lead))
                for axis, c, v in zip("xyz", p.motion, p.position):
                    loc = _sub(pt, f"{axis}_location")
                    _function(loc, c.curve if c is not None else Curve("constant", (v,)), None)
            elif p.active_range is not None:
                pt = _sub(points, "ConditionalPathPoint", name=name)
                _sub(pt, "socket_parent_frame", frame)
                _sub(pt, "location", _vec(self.down.transform_point(p.position) if p.link == WORLD else p.position))
                _sub(pt, "socket_coordinate", self.coordinate_path(p.coordinate))
                _sub(pt, "range", _vec(p.active_range))
            else:
                pt = _sub(points, "PathPoint", name=name)
                _sub(pt, "socket_parent_frame", frame)
                _sub(pt, "location", _vec(self.down.transform_point(p.position) if p.link == WORLD else p.position))
        wraps = _sub(_sub(path, "PathWrapSet"), "objects")
        for k, w in enumerate(mu.wraps):
            pw = _sub(wraps, "PathWrap", name=f"{mu.name}-wrap{k + 1}")
            _sub(pw, "wrap_object", w.surface)
            _sub(pw, "method", "hybrid")
            first, last = (w.points[0] + 1, w.points[1] + 1) if w.points else (-1, -1)
            _sub(pw, "range", f"{first} {last}")
        _sub(el, "max_isometric_force", _num(mu.max_isometric_force))
        _sub(el, "optimal_fiber_length", _num(mu.optimal_fiber_length))
        _sub(el, "tendon_slack_length", _num(mu.tendon_slack_length))
        _sub(el, "pennation_angle_at_optimal", _num(mu.pennation_angle))
        _sub(el, "max_contraction_velocity", _num(mu.max_contraction_velocity))
        _sub(el, "ignore_tendon_compliance", "true" if mu.tendon == "rigid" else "false")
        for key, value in sorted(mu.parameters.items()):
            if key in ("FmaxTendonStrain", "FmaxMuscleStrain", "KshapeActive", "KshapePassive", "Af", "Flen",
                       "fv_linear_extrap_threshold", "default_activation") and mu.kind == "thelen2003":
                _sub(el, key, _num(value))
        if mu.kind == "millard2012":
            for key in ("fiber_damping", "minimum_activation", "default_activation"):
                if key in mu.parameters:
                    _sub(el, key, _num(mu.parameters[key]))
            for curve in MILLARD_CURVES:
                props = {k.split(".", 1)[1]: v for k, v in sorted(mu.parameters.items()) if k.startswith(curve + ".")}
                if props:
                    curve_el = _sub(el, curve, name=curve)
                    for prop, value in props.items():
                        _sub(curve_el, prop, _num(value))
        if mu.kind == "thelen2003":
            _sub(el, "activation_time_constant", _num(mu.activation_time_constant))
            _sub(el, "deactivation_time_constant", _num(mu.deactivation_time_constant))
        else:
            act = _sub(el, "MuscleFirstOrderActivationDynamicModel", name="activation")
            _sub(act, "activation_time_constant", _num(mu.activation_time_constant))
            _sub(act, "deactivation_time_constant", _num(mu.deactivation_time_constant))


def _complete_axes(given: list[np.ndarray]) -> list[np.ndarray]:
    """Three axes starting with `given`, the rest filled in so that no two are parallel
    (OpenSim refuses a SpatialTransform whose axes are dependent)."""
    axes = [a / np.linalg.norm(a) for a in given]
    for candidate in np.eye(3):
        if len(axes) == 3:
            break
        basis = np.array(axes) if axes else np.zeros((0, 3))
        if basis.size and np.linalg.matrix_rank(np.vstack([basis, candidate]), tol=1e-6) <= len(axes):
            continue
        axes.append(candidate)
    return axes


def write_osim(model: Model, path: str | Path, units=None, force: bool = False, inputs=()) -> Path:
    """Write `model` (SI) as an OpenSim 4 model, meshes copied into Geometry/ beside it."""
    from .checks import check_model

    if units is not None and units.name != "si":
        raise ModelError("OpenSim models are in metres and kilograms; write .osim with --units si")
    path = Path(path)
    check_output(path, "model-file", inputs, force, "output")
    check_model(model)
    with staged_output(path, "model-file", force, [*inputs, *model.mesh_paths()]) as stage:
        meshes = copy_meshes(model, stage, "Geometry")
        doc = _Writer(model, meshes).document()
        doc.addprevious(etree.Comment(f" {file_mark('model-file')} "))
        etree.ElementTree(doc).write(str(stage / path.name), xml_declaration=True, encoding="UTF-8",
                                     pretty_print=True)
    return path
