"""The Model's JSON form: a model directory holding model.json and meshes/.
Loading validates against docs/model.schema.json and then the model checks, and
reports every problem with its path (`links[3].inertial.mass: must be > 0`)."""

from __future__ import annotations

import json
import math
from dataclasses import asdict
from functools import lru_cache
from importlib import resources
from pathlib import Path

from .checks import check_model
from scan2sim.inputs import read_input_bytes
from scan2sim.outputs import output_dir

from .files import copy_meshes, relative_meshes
from .model import (Box, Capsule, Collision, Contact, Coupling, Curve, Cylinder, Dof, Inertial, Joint, Link, Material, Mesh,
                    Model, ModelError, Muscle, MusclePoint, PathWrap, Sphere, Visual, WrapSurface, contact_from_dict, contact_to_dict, resolve_inside)
from .transforms import Pose
from .units import copy_model

FORMAT = "scan2sim.model"
VERSION = 1


@lru_cache(maxsize=1)
def schema() -> dict:
    return json.loads(resources.files("scan2sim.exporters").joinpath("model.schema.json").read_text())


def _pose(p: Pose) -> dict:
    return {"xyz": list(p.xyz), "quat": list(p.quat)}


def _geometry(g) -> dict:
    if isinstance(g, Mesh):
        return {"type": "mesh", "path": g.path, "scale": list(g.scale)}
    if isinstance(g, Box):
        return {"type": "box", "size": list(g.size)}
    if isinstance(g, Sphere):
        return {"type": "sphere", "radius": g.radius}
    if isinstance(g, Cylinder):
        return {"type": "cylinder", "radius": g.radius, "length": g.length}
    if isinstance(g, Capsule):
        return {"type": "capsule", "radius": g.radius, "length": g.length}
    raise TypeError(f"unknown geometry {g!r}")


def _curve(c: Curve) -> dict:
    d = {"kind": c.kind}
    for key in ("coefficients", "x", "y"):
        if getattr(c, key):
            d[key] = list(getattr(c, key))
    if c.scale != 1.0:
        d["scale"] = c.scale
    return d


def _coupling(c: Coupling | None) -> dict | None:
    return None if c is None else {"coordinate": c.coordinate, "curve": _curve(c.curve)}


def _curve_from(d: dict) -> Curve:
    return Curve(d["kind"], tuple(d.get("coefficients", ())), tuple(d.get("x", ())), tuple(d.get("y", ())),
                 d.get("scale", 1.0))


def _coupling_from(d: dict | None) -> Coupling | None:
    return None if d is None else Coupling(_curve_from(d["curve"]), d.get("coordinate"))


def _dof(d: Dof) -> dict:
    out = {**asdict(d), "axis": list(d.axis)}
    out["coupling"] = _coupling(d.coupling)
    return out


def _dof_from(dd: dict) -> Dof:
    return Dof(**{**dd, "axis": tuple(dd.get("axis", (0.0, 0.0, 1.0))), "coupling": _coupling_from(dd.get("coupling"))})


def muscle_to_dict(m: Muscle) -> dict:
    """One muscle's JSON form (model.json and the side files of SDF and URDF)."""
    points = []
    for p in m.points:
        d = {"link": p.link, "position": list(p.position)}
        if p.active_range is not None:
            d["coordinate"], d["active_range"] = p.coordinate, list(p.active_range)
        if p.motion is not None:
            d["motion"] = [_coupling(c) for c in p.motion]
        points.append(d)
    return {"name": m.name, "points": points, "wraps": [{"surface": w.surface, **({"points": list(w.points)} if w.points else {})}
                                                      for w in m.wraps],
            "kind": m.kind, "tendon": m.tendon,
            "max_isometric_force": m.max_isometric_force, "optimal_fiber_length": m.optimal_fiber_length,
            "tendon_slack_length": m.tendon_slack_length, "pennation_angle": m.pennation_angle,
            "max_contraction_velocity": m.max_contraction_velocity,
            "activation_time_constant": m.activation_time_constant,
            "deactivation_time_constant": m.deactivation_time_constant, "parameters": dict(m.parameters)}


def muscle_from_dict(m: dict) -> Muscle:
    points = []
    for p in m["points"]:
        motion = p.get("motion")
        points.append(MusclePoint(p["link"], tuple(p["position"]), p.get("coordinate"),
                                  tuple(p["active_range"]) if "active_range" in p else None,
                                  tuple(_coupling_from(c) for c in motion) if motion is not None else None))
    return Muscle(m["name"], points, m["max_isometric_force"], m["optimal_fiber_length"], m["tendon_slack_length"],
                  m.get("pennation_angle", 0.0), m.get("max_contraction_velocity", 10.0),
                  [PathWrap(w["surface"], tuple(w["points"]) if "points" in w else None) for w in m.get("wraps", [])],
                  m.get("kind", "millard2012"), m.get("tendon", "rigid"), m.get("activation_time_constant", 0.01),
                  m.get("deactivation_time_constant", 0.04), dict(m.get("parameters", {})))


def wrap_to_dict(w: WrapSurface) -> dict:
    return {"name": w.name, "link": w.link, "shape": w.shape, "dimensions": list(w.dimensions),
            "pose": _pose(w.pose), "quadrant": w.quadrant}


def wrap_from_dict(w: dict) -> WrapSurface:
    return WrapSurface(w["name"], w["link"], w["shape"], tuple(w["dimensions"]), _pose_from(w.get("pose")),
                       w.get("quadrant", "all"))


def model_to_dict(model: Model) -> dict:
    def inertial(i: Inertial) -> dict:
        ixx, iyy, izz, ixy, ixz, iyz = i.inertia
        return {"mass": i.mass, "com": list(i.com),
                "inertia": {"ixx": ixx, "iyy": iyy, "izz": izz, "ixy": ixy, "ixz": ixz, "iyz": iyz}}

    links = []
    for lk in model.links:
        d = {"name": lk.name, "pose": _pose(lk.pose)}
        if lk.inertial is not None:
            d["inertial"] = inertial(lk.inertial)
        d["visuals"] = [{"name": v.name, "pose": _pose(v.pose), "geometry": _geometry(v.geometry),
                         **({"material": {"name": v.material.name, "rgba": list(v.material.rgba)}} if v.material else {})}
                        for v in lk.visuals]
        d["collisions"] = [{"name": c.name, "pose": _pose(c.pose), "geometry": _geometry(c.geometry),
                            "friction": c.friction, **({"contact": contact_to_dict(c.contact)}
                                                       if not c.contact.is_default() else {})}
                           for c in lk.collisions]
        links.append(d)
    joints = [{"name": j.name, "parent": j.parent, "child": j.child, "pose": _pose(j.pose),
               "dofs": [_dof(d) for d in j.dofs]} for j in model.joints]
    return {"format": FORMAT, "version": VERSION, "name": model.name, "links": links, "joints": joints,
            "muscles": [muscle_to_dict(m) for m in model.muscles],
            "wrap_surfaces": [wrap_to_dict(w) for w in model.wrap_surfaces], "meta": model.meta}


def _path_text(path) -> str:
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out


def _contact_from(d: dict, where: str) -> Contact:
    try:
        return contact_from_dict(d)
    except ValueError as e:
        raise ModelError([(where, str(e))]) from None


def _schema_message(err) -> str:
    """`err`: a jsonschema.ValidationError."""
    v = err.validator
    if v == "exclusiveMinimum":
        return f"must be > {err.validator_value} (is {err.instance})"
    if v == "minimum":
        return f"must be >= {err.validator_value} (is {err.instance})"
    if v == "required":
        return err.message.replace("is a required property", "is missing")
    if v == "additionalProperties":
        return err.message.replace("Additional properties are not allowed", "unknown field(s)")
    if v == "oneOf" and isinstance(err.instance, dict):
        return (f"geometry type {err.instance.get('type')!r} is unknown or its fields are wrong; "
                "use mesh (path, scale), box (size), sphere (radius), cylinder or capsule (radius, length)")
    return err.message


def dict_problems(data) -> list[tuple[str, str]]:
    import jsonschema  # here, not at the top: reading an SDF or URDF imports this module for its muscles

    validator = jsonschema.Draft202012Validator(schema())
    errors = sorted(validator.iter_errors(data), key=lambda e: [str(p) for p in e.absolute_path])
    return [(_path_text(e.absolute_path), _schema_message(e)) for e in errors]


def _pose_from(d: dict | None) -> Pose:
    d = d or {}
    return Pose(tuple(d.get("xyz", (0.0, 0.0, 0.0))), tuple(d.get("quat", (1.0, 0.0, 0.0, 0.0))))


def _geometry_from(d: dict, model_dir: Path, allow_outside: bool, where: str):
    t = d["type"]
    if t == "mesh":
        path = resolve_inside(model_dir, d["path"], allow_outside, f"{where}.path")
        return Mesh(str(path), tuple(d.get("scale", (1.0, 1.0, 1.0))))
    if t == "box":
        return Box(tuple(d["size"]))
    if t == "sphere":
        return Sphere(d["radius"])
    if t == "cylinder":
        return Cylinder(d["radius"], d["length"])
    return Capsule(d["radius"], d["length"])


def model_from_dict(data: dict, model_dir: Path, allow_outside: bool = False, source: str | None = None) -> Model:
    problems = dict_problems(data)
    if problems:
        raise ModelError(problems, source=source)
    links = []
    for i, d in enumerate(data["links"]):
        inertial = None
        if "inertial" in d:
            di = d["inertial"]
            t = di.get("inertia", {})
            inertial = Inertial(di["mass"], tuple(di.get("com", (0.0, 0.0, 0.0))),
                                (t.get("ixx", 0.0), t.get("iyy", 0.0), t.get("izz", 0.0),
                                 t.get("ixy", 0.0), t.get("ixz", 0.0), t.get("iyz", 0.0)))
        visuals = [Visual(v["name"], _geometry_from(v["geometry"], model_dir, allow_outside, f"links[{i}].visuals[{k}].geometry"),
                          _pose_from(v.get("pose")),
                          Material(v["material"].get("name", "default"), tuple(v["material"].get("rgba", (0.8, 0.8, 0.8, 1.0))))
                          if "material" in v else None)
                   for k, v in enumerate(d.get("visuals", []))]
        collisions = [Collision(c["name"], _geometry_from(c["geometry"], model_dir, allow_outside, f"links[{i}].collisions[{k}].geometry"),
                                _pose_from(c.get("pose")), c.get("friction"),
                                _contact_from(c.get("contact", {}), f"links[{i}].collisions[{k}].contact"))
                      for k, c in enumerate(d.get("collisions", []))]
        links.append(Link(d["name"], _pose_from(d.get("pose")), inertial, visuals, collisions))
    joints = [Joint(j["name"], j["parent"], j["child"],
                    [_dof_from(dd) for dd in j.get("dofs", [])],
                    _pose_from(j.get("pose"))) for j in data["joints"]]
    muscles = [muscle_from_dict(m) for m in data.get("muscles", [])]
    wraps = [wrap_from_dict(w) for w in data.get("wrap_surfaces", [])]
    return Model(data["name"], links, joints, muscles, dict(data.get("meta", {})), wraps)


def read_model_json(path: str | Path, allow_outside_paths: bool = False, check: bool = True) -> Model:
    """Load model.json (or a folder holding it); mesh paths resolve against its folder."""
    path = Path(path)
    if path.is_dir():
        path = path / "model.json"
    raw = read_input_bytes(path, "model file", "model", error=ModelError)

    def no_constants(name):
        raise ValueError(f"{name} is not a number JSON allows")

    try:
        data = json.loads(raw, parse_constant=no_constants)
    except (ValueError, UnicodeDecodeError) as e:
        raise ModelError(f"{path}: not valid JSON ({e}); fix the file or re-export it") from None
    model = model_from_dict(data, path.parent, allow_outside_paths, source=str(path))
    return check_model(model, source=str(path)) if check else model


def write_model_json(model: Model, out: str | Path, check: bool = True, force: bool = False, inputs=()) -> Path:
    """Write a model directory: `out` is the folder (or its model.json). Meshes are
    copied into meshes/ and referenced relatively. All or nothing; an existing
    folder is replaced only with `force` and only if scan2sim wrote it."""
    out = Path(out)
    folder = out.parent if out.name == "model.json" else out
    if out.suffix == ".json" and out.name != "model.json":
        raise ModelError(f"{out}: a model is written as a folder holding model.json; give the folder "
                         "(or FOLDER/model.json)")
    target = folder / "model.json"
    if check:
        check_model(model)
    m = copy_model(model)
    with output_dir(folder, "model", inputs=[*inputs, *m.mesh_paths()], force=force, option="output") as stage:
        mapping = copy_meshes(m, stage)
        relative_meshes(m, mapping)
        data = model_to_dict(m)
        for value in _numbers(data):
            if not math.isfinite(value):
                raise ModelError(f"model {model.name!r} holds a non-finite number ({value}); fix it before writing")
        (stage / target.name).write_text(json.dumps(data, indent=1) + "\n")
    return target


def _numbers(obj):
    if isinstance(obj, bool):
        return
    if isinstance(obj, (int, float)):
        yield float(obj)
    elif isinstance(obj, dict):
        for v in obj.values():
            yield from _numbers(v)
    elif isinstance(obj, (list, tuple)):
        for v in obj:
            yield from _numbers(v)


def read_as_format(path: str | Path, units=None, allow_outside_paths: bool = False, model_dir=None) -> Model:
    """The registry's reader (exporters.formats): unchecked, since the caller reports
    every problem at once; model.json is SI and sits in its own folder, so `units`
    and `model_dir` do not apply."""
    return read_model_json(path, allow_outside_paths=allow_outside_paths, check=False)


def write_as_format(model: Model, out: str | Path, units=None, force: bool = False, inputs=()) -> Path:
    """The registry's writer (exporters.formats refuses units other than SI first)."""
    return write_model_json(model, out, force=force, inputs=inputs)
