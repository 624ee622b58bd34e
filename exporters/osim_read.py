"""OpenSim model (`.osim`, OpenSimDocument 4.x) reader; the writer is in osim.py.

Bodies become links, joints become the Model's joints: PinJoint (about z), SliderJoint
(along x), WeldJoint, BallJoint and UniversalJoint by their fixed axes, CustomJoint by
its SpatialTransform. OpenSim moves a CustomJoint's child by translations along axes of
the parent frame and then by body-fixed rotations, so its DoFs are the translations
first, then the rotations. An axis that follows its coordinate through a non-identity
function (a knee's translations) becomes a coupled DoF; a constant axis a coupled DoF
without a coordinate; a CoordinateCouplerConstraint couples its dependent coordinate.
Muscles keep their path points of all three kinds, their wraps and Hill parameters;
kinds scan2sim does not model are read as the nearest one, with a note in
`meta["osim_notes"]`."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .curves import value_and_slope
from .files import resolve_mesh_uri
from .model import (MILLARD_CURVES, WORLD, Coupling, Curve, Dof, Inertial, Joint, Link, Mesh, Model, ModelError,
                    Muscle, MusclePoint, PathWrap, Visual, WrapSurface)
from .transforms import Pose
from .xmlsafe import FileReader, local, parse_numbers, parse_xml

MUSCLE_KINDS = {"Millard2012EquilibriumMuscle": "millard2012", "Millard2012AccelerationMuscle": "millard2012",
                "Thelen2003Muscle": "thelen2003", "DeGrooteFregly2016Muscle": "millard2012",
                "Schutte1993Muscle_Deprecated": "thelen2003", "Delp1990Muscle_Deprecated": "thelen2003",
                "RigidTendonMuscle": "millard2012", "McKibbenActuator": None}
THELEN_PARAMETERS = ("FmaxTendonStrain", "FmaxMuscleStrain", "KshapeActive", "KshapePassive", "Af", "Flen",
                     "fv_linear_extrap_threshold", "minimum_activation")
QUADRANTS = {"all": "all", "x": "+x", "+x": "+x", "-x": "-x", "y": "+y", "+y": "+y", "-y": "-y",
             "z": "+z", "+z": "+z", "-z": "-z"}
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
"""OpenSim's ground has y up, scan2sim's model frame z up (gravity along -z): the reader
turns the ground +90 degrees about x, the writer turns it back."""
MASSLESS = 1e-6
"""Mass (relative to the heaviest body) given to OpenSim's massless bodies, which the Model refuses."""


def body_fixed_xyz(angles) -> np.ndarray:
    """OpenSim's orientation: body-fixed rotations about x, then y, then z."""
    a, b, c = angles
    rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    ry = np.array([[math.cos(b), 0, math.sin(b)], [0, 1, 0], [-math.sin(b), 0, math.cos(b)]])
    rz = np.array([[math.cos(c), -math.sin(c), 0], [math.sin(c), math.cos(c), 0], [0, 0, 1]])
    return rx @ ry @ rz


def _frame_pose(translation, orientation) -> Pose:
    m = np.eye(4)
    m[:3, :3] = body_fixed_xyz(orientation)
    m[:3, 3] = translation
    return Pose.from_matrix(m)


def _last(path: str) -> str:
    return path.rstrip("/").split("/")[-1]


class _Reader(FileReader):
    def __init__(self, path: Path, model_dir: Path, allow_outside: bool):
        super().__init__(path, model_dir, allow_outside)
        m = np.eye(4)
        m[:3, :3] = Y_UP_TO_Z_UP
        self.up = Pose.from_matrix(m)
        self.notes: list[str] = []
        self.frames: dict[str, tuple[str, Pose]] = {}
        """Offset frame path -> (body, pose in the body)."""

    def numbers(self, el, tag: str, n, where: str, default=None) -> list[float]:
        child = el.find(tag)
        if child is None or not (child.text or "").strip():
            if default is not None:
                return list(default)
            self.fail(where, f"<{tag}> is missing")
        try:
            return parse_numbers(child.text, n)
        except ValueError as e:
            self.fail(where, f"<{tag}> {e}")

    def text(self, el, tag: str, default: str = "") -> str:
        child = el.find(tag)
        return (child.text or "").strip() if child is not None and child.text else default

    def body_of(self, ref: str, where: str) -> str:
        name = _last(ref)
        if name == "ground":
            return WORLD
        if name not in self.bodies:
            self.fail(where, f"refers to {ref!r}, which names no body")
        return name

    # --- functions -------------------------------------------------------------------
    def curve(self, el, where: str) -> Curve:
        """A Curve from an OpenSim Function element (the element itself)."""
        tag = local(el.tag)
        if tag == "MultiplierFunction":
            inner = next((c for c in el.find("function") if isinstance(c.tag, str)), None) \
                if el.find("function") is not None else None
            if inner is None:
                self.fail(where, "MultiplierFunction without a <function>")
            c = self.curve(inner, where)
            c.scale *= float(self.numbers(el, "scale", 1, where, default=(1.0,))[0])
            return c
        if tag == "Constant":
            return Curve("constant", (self.numbers(el, "value", 1, where)[0],))
        if tag == "LinearFunction":
            return Curve("linear", tuple(self.numbers(el, "coefficients", 2, where)))
        if tag == "PolynomialFunction":
            return Curve("polynomial", tuple(self.numbers(el, "coefficients", None, where)))
        if tag in ("SimmSpline", "NaturalCubicSpline", "PiecewiseLinearFunction", "GCVSpline"):
            x, y = self.numbers(el, "x", None, where), self.numbers(el, "y", None, where)
            if len(x) != len(y) or len(x) < 2:
                self.fail(where, f"{tag} needs as many x as y values, at least two")
            if tag in ("NaturalCubicSpline", "GCVSpline"):
                self.notes.append(f"{where}: {tag} read as a SimmSpline through the same knots")
            return Curve("piecewise_linear" if tag == "PiecewiseLinearFunction" else "spline", (), tuple(x), tuple(y))
        self.fail(where, f"function {tag} is not supported; use Constant, LinearFunction, PolynomialFunction, "
                         "SimmSpline, PiecewiseLinearFunction or MultiplierFunction")

    def function_child(self, el, where: str):
        f = next((c for c in el if isinstance(c.tag, str) and (c.get("name") == "function" or local(c.tag) in (
            "Constant", "LinearFunction", "PolynomialFunction", "SimmSpline", "MultiplierFunction",
            "PiecewiseLinearFunction", "NaturalCubicSpline", "GCVSpline"))), None)
        if f is None:
            self.fail(where, "has no function")
        return self.curve(f, where)

    # --- the document ----------------------------------------------------------------
    def read(self) -> Model:
        root = parse_xml(self.path, "OpenSim")
        if local(root.tag) != "OpenSimDocument":
            self.fail("", f"root element is <{local(root.tag)}>, not <OpenSimDocument>; is this an .osim file?")
        version = int(root.get("Version", "0") or 0)
        if version < 30000:
            self.fail("OpenSimDocument", f"version {version} is older than OpenSim 4 (40000); open and save the "
                                         "model in OpenSim 4 first")
        model_el = root.find("Model")
        if model_el is None:
            self.fail("OpenSimDocument", "has no <Model>")
        self.model_name = model_el.get("name") or self.path.stem
        self.geometry_dirs = [self.file_dir / "Geometry", self.file_dir]
        units = self.text(model_el, "length_units", "meters")
        if units not in ("meters", "m"):
            self.fail("Model/length_units", f"lengths in {units!r}; only meters are read")
        bodies = model_el.findall("BodySet/objects/Body")
        self.bodies = {b.get("name"): b for b in bodies}
        ground = model_el.find("Ground")
        self.ground = ground
        self.collect_frames(ground, WORLD)
        for b in bodies:
            self.collect_frames(b, b.get("name"))
        joints_el = [j for j in _children(model_el.find("JointSet/objects")) if isinstance(j.tag, str)]
        for j in joints_el:
            for f in j.findall("frames/PhysicalOffsetFrame"):
                parent = self.body_of(self.text(f, "socket_parent"), f"{j.get('name')}/frames/{f.get('name')}")
                pose = _frame_pose(self.numbers(f, "translation", 3, f.get("name"), (0, 0, 0)),
                                   self.numbers(f, "orientation", 3, f.get("name"), (0, 0, 0)))
                self.frames[f"{j.get('name')}/{f.get('name')}"] = (parent, pose)
        self.couplers = self.read_couplers(model_el)
        heaviest = max((float(self.text(b, "mass", "0") or 0) for b in bodies), default=1.0) or 1.0
        links = {name: self.link(el, heaviest) for name, el in self.bodies.items()}
        joints, placement = [], {}
        for j in joints_el:
            joint, parent_body, parent_frame, child_frame = self.joint(j)
            joints.append(joint)
            placement[joint.child] = (parent_body, parent_frame, child_frame)
        self.place(links, placement)
        wraps = self.wraps()
        muscles = [m for m in (self.muscle(el) for el in _children(model_el.find("ForceSet/objects"))
                               if isinstance(el.tag, str)) if m is not None]
        meta = {"source": str(self.path), "source_format": "osim", "osim_version": version}
        if self.notes:
            meta["osim_notes"] = self.notes
        gravity = self.numbers(model_el, "gravity", 3, "Model/gravity", (0, -9.80665, 0))
        meta["gravity"] = [float(v) for v in Y_UP_TO_Z_UP @ np.asarray(gravity)]
        meta["osim_ground"] = "y-up, turned z-up"
        return Model(self.model_name, [links[n] for n in self.bodies], joints, muscles, meta, wraps)

    def collect_frames(self, el, body: str) -> None:
        if el is None:
            return
        for f in el.findall("components/PhysicalOffsetFrame"):
            pose = _frame_pose(self.numbers(f, "translation", 3, f.get("name"), (0, 0, 0)),
                               self.numbers(f, "orientation", 3, f.get("name"), (0, 0, 0)))
            owner = "/ground" if body == WORLD else f"/bodyset/{body}"
            self.frames[f"{owner}/{f.get('name')}"] = (body, pose)

    def link(self, el, heaviest: float) -> Link:
        name = el.get("name")
        where = f"BodySet/{name}"
        mass = self.numbers(el, "mass", 1, where, (0.0,))[0]
        com = self.numbers(el, "mass_center", 3, where, (0, 0, 0))
        inertia = self.numbers(el, "inertia", 6, where, (0, 0, 0, 0, 0, 0))
        if mass <= 0:
            mass = MASSLESS * heaviest
            self.notes.append(f"body {name!r} is massless in OpenSim; given {mass:g} kg so engines accept it")
        tensor = Inertial(mass, tuple(com), tuple(inertia)).tensor
        moments = np.linalg.eigvalsh(tensor)
        if moments[0] <= 0 or moments[0] + moments[1] < moments[2]:
            # OpenSim accepts a singular inertia on welded bodies; engines and the Model do not.
            raise_by = max(1.01 * float(moments[2]), 1e-6 * mass * 1e-2)
            tensor = tensor + np.eye(3) * raise_by
            self.notes.append(f"body {name!r} has a singular inertia in OpenSim; its principal moments were raised "
                              f"by {raise_by:.3g} kg m^2")
        visuals = []
        for k, g in enumerate(el.findall("attached_geometry/Mesh")):
            file = self.text(g, "mesh_file")
            path = self.mesh_path(file, f"{where}/attached_geometry/{g.get('name')}")
            if path is None:
                continue
            scale = self.numbers(g, "scale_factors", 3, where, (1, 1, 1))
            visuals.append(Visual(g.get("name") or f"{name}_geom_{k}", Mesh(path, tuple(scale))))
        return Link(name, Pose(), Inertial.from_tensor(mass, com, tensor), visuals)

    def mesh_path(self, file: str, where: str) -> str | None:
        for folder in self.geometry_dirs:
            candidate = folder / file
            if candidate.is_file():
                return resolve_mesh_uri(str(candidate.relative_to(self.file_dir)), self.file_dir, self.allow_outside,
                                        where, self.model_dir)
        self.notes.append(f"{where}: mesh {file!r} not found beside the model or in Geometry/; left out")
        return None

    def frame(self, joint_name: str, ref: str, where: str) -> tuple[str, Pose]:
        """(body, pose in the body) of a joint's socket frame."""
        for key in (f"{joint_name}/{_last(ref)}", ref):
            if key in self.frames:
                return self.frames[key]
        return self.body_of(ref, where), Pose()

    # --- joints ----------------------------------------------------------------------
    def coordinates(self, j) -> dict[str, dict]:
        out = {}
        for c in j.findall("coordinates/Coordinate"):
            name = c.get("name")
            lo, hi = self.numbers(c, "range", 2, f"{j.get('name')}/{name}", (-math.pi, math.pi))
            out[name] = {"default": self.numbers(c, "default_value", 1, name, (0.0,))[0], "range": (lo, hi),
                         "locked": self.text(c, "locked", "false") == "true",
                         "clamped": self.text(c, "clamped", "true") == "true"}
        return out

    def read_couplers(self, model_el) -> dict[str, tuple[str, Curve]]:
        out = {}
        for c in model_el.findall("ConstraintSet/objects/CoordinateCouplerConstraint"):
            where = f"ConstraintSet/{c.get('name')}"
            if self.text(c, "isEnforced", "true") == "false":
                continue
            independent = self.text(c, "independent_coordinate_names").split()
            if len(independent) != 1:
                self.fail(where, f"couples to {len(independent)} coordinates; only one independent coordinate is read")
            fn = c.find("coupled_coordinates_function")
            inner = next((x for x in fn if isinstance(x.tag, str)), None) if fn is not None else None
            if inner is None:
                self.fail(where, "has no coupled_coordinates_function")
            curve = self.curve(inner, where)
            curve.scale *= float(self.numbers(c, "scale_factor", 1, where, (1.0,))[0])
            out[self.text(c, "dependent_coordinate_name")] = (independent[0], curve)
        return out

    def dof(self, name: str, kind: str, axis, coordinate: str | None, curve: Curve | None, coords: dict,
            where: str) -> Dof | None:
        """A DoF for one transform axis, or None for an axis that never moves."""
        axis = np.asarray(axis, dtype=float)
        norm = float(np.linalg.norm(axis))
        if norm == 0:
            self.fail(where, "has a zero axis")
        axis = tuple(float(v) for v in axis / norm)
        if coordinate is None:
            value = curve.coefficients[0] * curve.scale if curve is not None else 0.0
            if value == 0.0:
                return None
            return Dof(name, kind, axis, coupling=Coupling(Curve("constant", (value,))))
        c = coords.get(coordinate)
        identity = curve is None or (curve.kind == "linear" and curve.coefficients == (1.0, 0.0) and curve.scale == 1.0)
        if coordinate in self.couplers:
            independent, outer = self.couplers[coordinate]
            if identity:
                return Dof(name, kind, axis, coupling=Coupling(outer, independent))
            if outer.kind == "linear":
                return Dof(name, kind, axis, coupling=Coupling(_after_affine(curve, outer), independent))
            self.fail(where, f"follows {coordinate!r} through a function, and {coordinate!r} follows {independent!r} "
                             "through another; only one of the two may be nonlinear")
        if identity and coordinate not in self.free_done:
            self.free_done.add(coordinate)
            lo, hi = c["range"]
            if c["locked"]:
                lo = hi = c["default"]
            return Dof(coordinate, kind, axis, lo if c["clamped"] else None, hi if c["clamped"] else None,
                       default=c["default"])
        return Dof(name, kind, axis, coupling=Coupling(curve, coordinate))

    def joint(self, j) -> tuple[Joint, str, Pose, Pose]:
        name, kind = j.get("name"), local(j.tag)
        where = f"JointSet/{name}"
        parent_body, parent_frame = self.frame(name, self.text(j, "socket_parent_frame"), where)
        child_body, child_frame = self.frame(name, self.text(j, "socket_child_frame"), where)
        if child_body == WORLD:
            self.fail(where, "has the ground as its child; reverse the joint")
        coords = self.coordinates(j)
        names = list(coords)
        self.free_done: set[str] = set()
        axes: list[tuple[str, str, tuple, str | None, Curve | None]] = []
        fixed = {"PinJoint": [("hinge", (0, 0, 1))], "SliderJoint": [("slide", (1, 0, 0))], "WeldJoint": [],
                 "BallJoint": [("hinge", (1, 0, 0)), ("hinge", (0, 1, 0)), ("hinge", (0, 0, 1))],
                 "UniversalJoint": [("hinge", (1, 0, 0)), ("hinge", (0, 1, 0))],
                 "FreeJoint": [("hinge", (1, 0, 0)), ("hinge", (0, 1, 0)), ("hinge", (0, 0, 1)),
                               ("slide", (1, 0, 0)), ("slide", (0, 1, 0)), ("slide", (0, 0, 1))]}
        if kind in fixed:
            spec = fixed[kind]
            if kind == "FreeJoint":
                spec = spec[3:] + spec[:3]
                names = names[3:] + names[:3]
            if len(names) != len(spec):
                self.fail(where, f"a {kind} needs {len(spec)} coordinates, has {len(names)}")
            axes = [(f"{name}_{k}", t, a, c, None) for k, ((t, a), c) in enumerate(zip(spec, names))]
        elif kind == "CustomJoint":
            transform = j.find("SpatialTransform")
            if transform is None:
                self.fail(where, "a CustomJoint needs a <SpatialTransform>")
            by_name = {t.get("name"): t for t in transform.findall("TransformAxis")}
            order = ["translation1", "translation2", "translation3", "rotation1", "rotation2", "rotation3"]
            for axis_name in order:
                t = by_name.get(axis_name)
                if t is None:
                    continue
                w = f"{where}/{axis_name}"
                cs = self.text(t, "coordinates").split()
                if len(cs) > 1:
                    self.fail(w, f"depends on {len(cs)} coordinates; one is read")
                if cs and cs[0] not in coords:
                    self.fail(w, f"names coordinate {cs[0]!r}, which is not one of the joint's")
                curve = self.function_child(t, w)
                axes.append((f"{name}_{axis_name}", "slide" if axis_name.startswith("t") else "hinge",
                             tuple(self.numbers(t, "axis", 3, w)), cs[0] if cs else None, curve))
        else:
            self.fail(where, f"joint type {kind} is not supported; use PinJoint, SliderJoint, WeldJoint, BallJoint, "
                             "UniversalJoint, FreeJoint or CustomJoint")
        # The free DoF of a coordinate is the axis it drives through the identity, if any.
        dofs = []
        for axis_name, t, a, c, curve in axes:
            d = self.dof(axis_name, t, a, c, curve, coords, f"{where}/{axis_name}")
            if d is not None:
                dofs.append(d)
        missing = [c for c in names if c not in self.free_done and c not in self.couplers]
        if missing:
            self.fail(where, f"coordinate {missing[0]!r} drives no axis through the identity function "
                             "(coefficients 1 0); scan2sim needs one such axis per coordinate")
        return Joint(name, parent_body, child_body, dofs, child_frame), parent_body, parent_frame, child_frame

    def place(self, links: dict[str, Link], placement: dict) -> None:
        """Each link's pose at the zero pose, from the root down."""
        done: dict[str, Pose] = {WORLD: Pose()}

        def pose_of(name: str, stack=()) -> Pose:
            if name in done:
                return done[name]
            if name not in placement:
                self.fail(f"BodySet/{name}", "no joint connects this body; connect it to the ground or another body")
            if name in stack:
                self.fail(f"BodySet/{name}", "joints form a loop")
            parent, parent_frame, child_frame = placement[name]
            if parent == WORLD:
                parent_frame = self.up @ parent_frame
            done[name] = pose_of(parent, stack + (name,)) @ parent_frame @ child_frame.inverse()
            return done[name]

        for name, lk in links.items():
            lk.pose = pose_of(name)

    # --- wraps and muscles -----------------------------------------------------------
    def wraps(self) -> list[WrapSurface]:
        out = []
        owners = ([(WORLD, self.ground)] if self.ground is not None else []) + list(self.bodies.items())
        for body, el in owners:
            for w in el.findall("WrapObjectSet/objects/*"):
                if not isinstance(w.tag, str):
                    continue
                out.append(self.wrap(w, body))
        return out

    def wrap(self, w, body: str) -> WrapSurface:
        kind, name = local(w.tag), w.get("name")
        where = f"BodySet/{body}/{name}"
        pose = _frame_pose(self.numbers(w, "translation", 3, where, (0, 0, 0)),
                           self.numbers(w, "xyz_body_rotation", 3, where, (0, 0, 0)))
        quadrant = QUADRANTS.get(self.text(w, "quadrant", "all").replace(" ", ""))
        if quadrant is None:
            self.fail(where, f"quadrant {self.text(w, 'quadrant')!r} is not all, x, -x, y, -y, z or -z")
        if kind == "WrapSphere":
            dims = tuple(self.numbers(w, "radius", 1, where))
            shape = "sphere"
        elif kind == "WrapCylinder":
            dims = (self.numbers(w, "radius", 1, where)[0], self.numbers(w, "length", 1, where)[0])
            shape = "cylinder"
        elif kind == "WrapEllipsoid":
            dims = tuple(self.numbers(w, "dimensions", 3, where))
            shape = "ellipsoid"
        elif kind == "WrapTorus":
            dims = (self.numbers(w, "inner_radius", 1, where)[0], self.numbers(w, "outer_radius", 1, where)[0])
            shape = "torus"
        else:
            self.fail(where, f"wrap object {kind} is not supported; use WrapSphere, WrapCylinder, WrapEllipsoid "
                             "or WrapTorus")
        if body == WORLD:
            pose = self.up @ pose
        if self.text(w, "active", "true") == "false":
            self.notes.append(f"{where}: inactive in OpenSim; read, but paths do not wrap over it")
        return WrapSurface(name, body, shape, dims, pose, quadrant)

    def point(self, p, where: str) -> MusclePoint | None:
        kind = local(p.tag)
        body = self.body_of(self.text(p, "socket_parent_frame"), where)
        turn = (lambda v: tuple(float(x) for x in Y_UP_TO_Z_UP @ np.asarray(v))) if body == WORLD else tuple
        if kind == "PathPoint":
            return MusclePoint(body, turn(self.numbers(p, "location", 3, where)))
        if kind == "ConditionalPathPoint":
            coordinate = _last(self.text(p, "socket_coordinate") or self.text(p, "coordinate"))
            return MusclePoint(body, turn(self.numbers(p, "location", 3, where)), coordinate,
                               tuple(self.numbers(p, "range", 2, where)))
        if kind == "MovingPathPoint":
            if body == WORLD:
                self.fail(where, "a moving path point on the ground is not read; attach it to a body")
            motion, position = [], []
            for axis in "xyz":
                loc = p.find(f"{axis}_location")
                coordinate = _last(self.text(p, f"socket_{axis}_coordinate") or self.text(p, f"{axis}_coordinate"))
                fn = next((c for c in loc if isinstance(c.tag, str)), None) if loc is not None else None
                if fn is None:
                    self.fail(where, f"moving point without an {axis}_location function")
                curve = self.curve(fn, f"{where}/{axis}_location")
                if curve.kind == "constant":
                    motion.append(None)
                    position.append(curve.coefficients[0] * curve.scale)
                else:
                    if coordinate in self.couplers:
                        self.fail(where, f"moves with {coordinate!r}, a coupled coordinate; move it with a free one")
                    motion.append(Coupling(curve, coordinate))
                    position.append(value_and_slope(curve, 0.0)[0])
            return MusclePoint(body, tuple(position), motion=tuple(motion))
        self.fail(where, f"path point type {kind} is not supported")

    def muscle(self, el) -> Muscle | None:
        kind, name = local(el.tag), el.get("name")
        where = f"ForceSet/{name}"
        if kind not in MUSCLE_KINDS and not kind.endswith("Muscle"):
            if el.find("GeometryPath") is not None:
                self.notes.append(f"{where}: {kind} is not a muscle scan2sim models; left out")
            return None
        mapped = MUSCLE_KINDS.get(kind)
        if mapped is None:
            self.notes.append(f"{where}: {kind} is not a muscle scan2sim models; left out")
            return None
        if kind not in ("Millard2012EquilibriumMuscle", "Thelen2003Muscle"):
            self.notes.append(f"{where}: {kind} read as {mapped}")
        path_el = el.find("GeometryPath")
        if path_el is None:
            self.fail(where, "has no GeometryPath")
        points = [self.point(p, f"{where}/{p.get('name')}") for p in path_el.findall("PathPointSet/objects/*")
                  if isinstance(p.tag, str)]
        wraps = []
        for w in path_el.findall("PathWrapSet/objects/PathWrap"):
            r = self.numbers(w, "range", 2, where, (-1, -1))
            rng = None if r[0] < 1 or r[1] < 1 else (int(r[0]) - 1, int(r[1]) - 1)
            wraps.append(PathWrap(self.text(w, "wrap_object"), rng))
        num = lambda tag, default: float(self.numbers(el, tag, 1, where, (default,))[0])  # noqa: E731
        rigid = self.text(el, "ignore_tendon_compliance", "false") == "true"
        parameters = {}
        if mapped == "thelen2003":
            for p in THELEN_PARAMETERS:
                if el.find(p) is not None:
                    parameters[p] = num(p, 0.0)
        for tag in ("fiber_damping", "minimum_activation", "default_activation"):
            if el.find(tag) is not None:
                parameters[tag] = num(tag, 0.0)
        if kind == "Millard2012EquilibriumMuscle":
            for curve in MILLARD_CURVES:
                curve_el = el.find(curve)
                for prop in _children(curve_el):
                    if isinstance(prop.tag, str) and (prop.text or "").strip():
                        tag = local(prop.tag)
                        parameters[f"{curve}.{tag}"] = float(self.numbers(curve_el, tag, 1, f"{where}/{curve}")[0])
        act = el.find("MuscleFirstOrderActivationDynamicModel")
        # OpenSim's defaults differ: Thelen2003Muscle 15 / 50 ms, the first-order model 10 / 40 ms.
        tau_a = num("activation_time_constant", 0.015 if mapped == "thelen2003" and kind == "Thelen2003Muscle" else 0.01)
        tau_d = num("deactivation_time_constant", 0.05 if mapped == "thelen2003" and kind == "Thelen2003Muscle" else 0.04)
        if act is not None:
            tau_a = float(self.numbers(act, "activation_time_constant", 1, where, (tau_a,))[0])
            tau_d = float(self.numbers(act, "deactivation_time_constant", 1, where, (tau_d,))[0])
        return Muscle(name, points, num("max_isometric_force", 1000.0), num("optimal_fiber_length", 0.1),
                      num("tendon_slack_length", 0.2), num("pennation_angle_at_optimal", 0.0),
                      num("max_contraction_velocity", 10.0), wraps, mapped, "rigid" if rigid else "elastic",
                      tau_a, tau_d, parameters)


def _children(el) -> list:
    return [] if el is None else list(el)


def _after_affine(curve: Curve, affine: Curve) -> Curve:
    """g(x) = curve(a x + b) for a linear `affine` (a, b) with its scale."""
    a, b = affine.coefficients[0] * affine.scale, affine.coefficients[1] * affine.scale
    if a == 0:
        raise ModelError("a coordinate coupler with slope zero makes its coordinate a constant")
    k = curve.kind
    if k == "constant":
        return curve
    if k == "linear":
        m, c = curve.coefficients
        return Curve("linear", (m * a, m * b + c), scale=curve.scale)
    if k == "polynomial":
        p = np.poly1d([0.0])
        for coef in curve.coefficients:
            p = p * np.poly1d([a, b]) + coef
        return Curve("polynomial", tuple(float(v) for v in p.coeffs), scale=curve.scale)
    xs, ys = np.asarray(curve.x), np.asarray(curve.y)
    knots = (xs - b) / a
    if a < 0:
        knots, ys = knots[::-1], ys[::-1]
    return Curve(k, (), tuple(float(v) for v in knots), tuple(float(v) for v in ys), curve.scale)


def read_osim(path: str | Path, allow_outside_paths: bool = False, model_dir: str | Path | None = None,
              units=None) -> Model:
    """Read an OpenSim 4 `.osim` file into an SI Model (OpenSim works in metres and kg)."""
    path = Path(path)
    if units is not None and units.name != "si":
        raise ModelError(f"{path}: OpenSim models are in metres; --input-units does not apply")
    return _Reader(path, Path(model_dir) if model_dir else path.parent, allow_outside_paths).read()
