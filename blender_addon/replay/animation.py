"""Run log (run.h5) -> Blender animation: link poses keyframed on a rig (or on
plain objects) at the output frame rate, the ground or treadmill ball from the
log's scene description, and the overlays of overlays.py. Used by the render
job (headless/render/) and by the add-on's "Load log" operator.

The log layout is docs/log-format.md. This module cannot import scan2sim.headless
(layer rule), so `read_log_file` is a small h5py reader of the same layout;
the render job passes the headless reader's RunLog through `LogData.from_run_log`."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import bpy
import numpy as np

from scan2sim.errors import UserError

from . import overlays
from .muscle_colours import muscle_colours
from ..adapters import muscles as drawing

from ..properties import props
from ..adapters.frames import matrix_np
from .keys import set_vector_keys

COLLECTION_SUFFIX = " replay"
QUAT_TOL = 1e-3
"""A logged quaternion whose norm is off by more than this marks an unwritten step."""


@dataclass
class LogData:
    """The parts of a run log a replay needs, truncated to its valid steps. SI."""

    path: str
    attrs: dict
    times: np.ndarray
    link_names: list[str]
    dof_names: list[str]
    link_pos: np.ndarray
    """(n, L, 3)"""
    link_quat: np.ndarray
    """(n, L, 4) w, x, y, z"""
    normal: np.ndarray
    friction: np.ndarray
    point: np.ndarray
    """(n, L, 3) contact point per link, NaN without contact."""
    com: np.ndarray
    torque: np.ndarray
    ball_rotation: np.ndarray | None = None
    warnings: list[str] = field(default_factory=list)
    muscle_names: list[str] = field(default_factory=list)
    activation: np.ndarray | None = None
    """(n, muscles) Hill muscle activations (the log's muscles/activation), columns as muscle_names."""

    @property
    def n_steps(self) -> int:
        return len(self.times)

    @property
    def scene(self) -> dict:
        return _attr_dict(self.attrs, "scene")

    @property
    def ball(self) -> dict | None:
        return self.attrs.get("ball") or None

    @classmethod
    def from_arrays(cls, path, attrs: dict, data: dict, link_names, dof_names, warnings=()) -> "LogData":
        n_links, n_dofs = len(link_names), len(dof_names)

        def get(name, shape):
            if name in data:
                return np.asarray(data[name], dtype=float)
            return np.full((len(data["times"]), *shape), np.nan)

        out = cls(str(path), dict(attrs), np.asarray(data["times"], dtype=float), list(link_names), list(dof_names),
                  get("links/position", (n_links, 3)), get("links/quaternion", (n_links, 4)),
                  get("contacts/normal_force", (n_links, 3)), get("contacts/friction_force", (n_links, 3)),
                  get("contacts/point", (n_links, 3)), get("com", (3,)), get("joints/torque", (n_dofs,)),
                  np.asarray(data["ball/rotation"], dtype=float) if "ball/rotation" in data else None,
                  list(warnings))
        if "muscles/activation" in data:
            activation = np.asarray(data["muscles/activation"], dtype=float)
            names = list(_attr_dict(attrs, "controller").get("muscles") or [])
            if len(names) == activation.shape[1]:
                out.muscle_names, out.activation = names, activation
        return out.trimmed()

    @classmethod
    def from_run_log(cls, log, warnings=()) -> "LogData":
        """From scan2sim.exporters.runlog.RunLog."""
        return cls.from_arrays(log.path, log.attrs, log.data, log.link_names, log.dof_names, warnings)

    def valid_steps(self) -> int:
        """Leading steps that were fully written: finite times rising, finite link poses, unit quaternions."""
        n = len(self.times)
        if n == 0:
            return 0
        ok = np.isfinite(self.times)
        ok &= np.isfinite(self.link_pos).reshape(n, -1).all(1)
        norms = np.linalg.norm(self.link_quat, axis=2)
        ok &= (np.abs(norms - 1.0) < QUAT_TOL).all(1) if self.link_quat.shape[1] else ok
        rising = np.ones(n, dtype=bool)
        rising[1:] = np.diff(self.times) > 0
        ok &= rising
        bad = np.flatnonzero(~ok)
        return int(bad[0]) if len(bad) else n

    def trimmed(self) -> "LogData":
        n, k = len(self.times), self.valid_steps()
        if k == n:
            return self
        self.warnings.append(f"{self.path}: only the first {k} of {n} logged steps are complete; "
                             f"rendering up to t = {self.times[k - 1]:.6g} s" if k else
                             f"{self.path}: no complete step")
        for name in ("times", "link_pos", "link_quat", "normal", "friction", "point", "com", "torque"):
            setattr(self, name, getattr(self, name)[:k])
        if self.ball_rotation is not None:
            self.ball_rotation = self.ball_rotation[:k]
        if self.activation is not None:
            self.activation = self.activation[:k]
        return self


def _attr_dict(attrs: dict, key: str) -> dict:
    """A log attribute that holds a mapping (JSON text in the file, a dict once read)."""
    value = attrs.get(key) or {}
    return json.loads(value) if isinstance(value, str) else dict(value)


def read_log_file(path: str | Path) -> LogData:
    """Read run.h5 for the add-on, with the reader every layer uses (it needs h5py)."""
    try:
        import h5py  # noqa: F401
    except ImportError:
        raise UserError("reading a run log in Blender needs h5py; install it into Blender's Python "
                        "(python -m pip install h5py)") from None
    from scan2sim.exporters.runlog import read_log
    log = read_log(path)
    note = log.unfinished()
    return LogData.from_run_log(log, [note] if note else [])


# -- time ------------------------------------------------------------------------------------------------


@dataclass
class Timeline:
    """The log resampled at the output frame rate: frame k shows sim time `times[k]`."""

    fps: float
    speed: float
    frames: np.ndarray
    times: np.ndarray
    step: np.ndarray
    """Nearest logged step of each frame (contacts are taken from it, not interpolated)."""
    link_pos: np.ndarray
    link_quat: np.ndarray
    com: np.ndarray

    @property
    def frame_start(self) -> int:
        return int(self.frames[0])

    @property
    def frame_end(self) -> int:
        return int(self.frames[-1])

    def at(self, array: np.ndarray) -> np.ndarray:
        """A per-step log array at the frames (nearest step)."""
        return array[self.step]


def _continuous(q: np.ndarray) -> np.ndarray:
    """Flip quaternion signs along axis 0 so consecutive ones lie in one hemisphere."""
    if len(q) < 2:
        return q
    s = np.sign(np.einsum("i...k,i...k->i...", q[1:], q[:-1]))
    s[s == 0] = 1
    flips = np.concatenate([np.ones((1, *s.shape[1:])), np.cumprod(s, axis=0)])
    return q * flips[..., None]


def timeline(log: LogData, fps: float = 30.0, speed: float = 1.0, frame_start: int = 1,
             t_start: float | None = None, t_end: float | None = None) -> Timeline:
    """Frames at `fps` covering [t_start, t_end] of sim time played at `speed` (0.2: five times slower)."""
    if log.n_steps == 0:
        raise UserError(f"{log.path} holds no complete step to render")
    if not fps > 0 or not speed > 0:
        raise UserError(f"frame rate and speed must be positive (got fps {fps}, speed {speed})")
    t = log.times
    t0 = t[0] if t_start is None else max(float(t_start), t[0])
    t1 = t[-1] if t_end is None else min(float(t_end), t[-1])
    if t1 < t0:
        raise UserError(f"the time range {t_start}..{t_end} s lies outside the log ({t[0]:.6g}..{t[-1]:.6g} s)")
    n = int(np.floor((t1 - t0) * fps / speed + 1e-9)) + 1
    times = t0 + np.arange(n) * speed / fps
    hi = np.clip(np.searchsorted(t, times, side="right"), 1, max(len(t) - 1, 1))
    lo = hi - 1
    if len(t) == 1:
        lo = hi = np.zeros(n, dtype=int)
        a = np.zeros(n)
    else:
        a = np.clip((times - t[lo]) / (t[hi] - t[lo]), 0.0, 1.0)
    step = np.where(a < 0.5, lo, hi)
    pos = log.link_pos[lo] * (1 - a)[:, None, None] + log.link_pos[hi] * a[:, None, None]
    q0 = log.link_quat[lo]
    q1 = log.link_quat[hi] * np.sign(np.sum(log.link_quat[hi] * q0, axis=-1, keepdims=True) + 1e-300)
    q = q0 * (1 - a)[:, None, None] + q1 * a[:, None, None]
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    com = log.com[lo] * (1 - a)[:, None] + log.com[hi] * a[:, None]
    return Timeline(float(fps), float(speed), np.arange(n) + int(frame_start), times, step, pos, q, com)


# -- poses -----------------------------------------------------------------------------------------------


def _matrices(pos: np.ndarray, quat: np.ndarray) -> np.ndarray:
    """(..., 4, 4) from positions (..., 3) and quaternions (..., 4) w, x, y, z."""
    w, x, y, z = np.moveaxis(quat, -1, 0)
    m = np.zeros((*pos.shape[:-1], 4, 4))
    m[..., 0, 0] = 1 - 2 * (y * y + z * z)
    m[..., 0, 1] = 2 * (x * y - w * z)
    m[..., 0, 2] = 2 * (x * z + w * y)
    m[..., 1, 0] = 2 * (x * y + w * z)
    m[..., 1, 1] = 1 - 2 * (x * x + z * z)
    m[..., 1, 2] = 2 * (y * z - w * x)
    m[..., 2, 0] = 2 * (x * z - w * y)
    m[..., 2, 1] = 2 * (y * z + w * x)
    m[..., 2, 2] = 1 - 2 * (x * x + y * y)
    m[..., :3, 3] = pos
    m[..., 3, 3] = 1
    return m


def matrix_quats(r: np.ndarray) -> np.ndarray:
    """(..., 4) w, x, y, z of rotation matrices (..., 3, 3) (Shepperd's method, vectorised)."""
    r = np.asarray(r, dtype=float)
    tr = r[..., 0, 0] + r[..., 1, 1] + r[..., 2, 2]
    cands = np.stack([
        np.stack([1 + tr, r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]], -1),
        np.stack([r[..., 2, 1] - r[..., 1, 2], 1 + 2 * r[..., 0, 0] - tr, r[..., 0, 1] + r[..., 1, 0],
                  r[..., 0, 2] + r[..., 2, 0]], -1),
        np.stack([r[..., 0, 2] - r[..., 2, 0], r[..., 0, 1] + r[..., 1, 0], 1 + 2 * r[..., 1, 1] - tr,
                  r[..., 1, 2] + r[..., 2, 1]], -1),
        np.stack([r[..., 1, 0] - r[..., 0, 1], r[..., 0, 2] + r[..., 2, 0], r[..., 1, 2] + r[..., 2, 1],
                  1 + 2 * r[..., 2, 2] - tr], -1),
    ], -2)
    diag = np.stack([tr, r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]], -1)
    pick = np.argmax(diag, axis=-1)
    q = np.take_along_axis(cands, pick[..., None, None], axis=-2)[..., 0, :]
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return q * np.where(q[..., :1] < 0, -1.0, 1.0)


def rig_links(arm) -> dict[str, str]:
    """Link name -> bone name of a scan2sim rig."""
    return {props.link_name(b): b.name for b in arm.data.bones}


def check_links(log_links: list[str], model_links: list[str], where: str) -> list[str]:
    """Raise when a model link is not in the log; return a warning listing log links the model lacks."""
    missing = [n for n in model_links if n not in set(log_links)]
    extra = [n for n in log_links if n not in set(model_links)]
    if missing:
        def short(names):
            return ", ".join(names[:12]) + (f" and {len(names) - 12} more" if len(names) > 12 else "")
        raise UserError(f"{where}: the log's links do not match the model: not in the log: {short(missing)}"
                        + (f"; in the log but not in the model: {short(extra)}" if extra else "")
                        + "; render the log with the model it was simulated with")
    return [f"{where}: log links not in the model are not drawn: {', '.join(extra)}"] if extra else []


def _link_in_bone(bone) -> np.ndarray:
    p = bone.scan2sim
    return _matrices(np.asarray(p.link_offset, dtype=float), np.asarray(p.link_rotation, dtype=float))


LIMIT_CONSTRAINTS = ("LIMIT_ROTATION", "LIMIT_LOCATION")
MUTED_KEY = "scan2sim_replay_muted"


def mute_limits(arm) -> None:
    """The log is the truth: joint-limit constraints (which a simulation may slightly exceed, and
    which act on Euler angles) must not clamp the replayed pose. Muted ones are remembered for
    `clear_replay`."""
    muted = []
    for pb in arm.pose.bones:
        for c in pb.constraints:
            if c.type in LIMIT_CONSTRAINTS and not c.mute:
                c.mute = True
                muted.append([pb.name, c.name])
    if muted or MUTED_KEY not in arm:
        arm[MUTED_KEY] = muted + [list(x) for x in arm.get(MUTED_KEY, [])]


def animate_rig(arm, log: LogData, tl: Timeline) -> list[str]:
    """Keyframe the pose bones of a scan2sim rig so each link follows its logged pose; returns warnings.
    Pose bones switch to quaternion rotation and their limit constraints are muted (see clear_replay)."""
    links = rig_links(arm)
    warnings = check_links(log.link_names, list(links), arm.name)
    mute_limits(arm)
    index = {n: i for i, n in enumerate(log.link_names)}
    inv_arm = np.linalg.inv(matrix_np(arm.matrix_world))
    world = _matrices(tl.link_pos, tl.link_quat)
    posed: dict[str, np.ndarray] = {}
    for bone in _topological(arm.data.bones):
        rest = matrix_np(bone.matrix_local)
        name = props.link_name(bone)
        if name in index:
            posed[bone.name] = inv_arm @ world[:, index[name]] @ np.linalg.inv(_link_in_bone(bone))
        elif bone.parent is not None:
            posed[bone.name] = posed[bone.parent.name] @ (np.linalg.inv(matrix_np(bone.parent.matrix_local)) @ rest)
        else:
            posed[bone.name] = np.broadcast_to(rest, (len(tl.frames), 4, 4)).copy()
        if bone.parent is None:
            basis = np.linalg.inv(rest) @ posed[bone.name]
        else:
            basis = (np.linalg.inv(rest) @ matrix_np(bone.parent.matrix_local)) @ np.linalg.inv(
                posed[bone.parent.name]) @ posed[bone.name]
        pb = arm.pose.bones[bone.name]
        pb.rotation_mode = "QUATERNION"
        path = f'pose.bones["{bpy.utils.escape_identifier(bone.name)}"]'
        set_vector_keys(arm, f"{path}.location", tl.frames, basis[:, :3, 3], group=bone.name)
        set_vector_keys(arm, f"{path}.rotation_quaternion", tl.frames, _continuous(matrix_quats(basis[:, :3, :3])),
                        group=bone.name)
    return warnings


def _topological(bones):
    out, seen = [], set()
    pending = list(bones)
    while pending:
        rest = []
        for b in pending:
            if b.parent is None or b.parent.name in seen:
                out.append(b)
                seen.add(b.name)
            else:
                rest.append(b)
        pending = rest
    return out


def animate_objects(objects: dict, log: LogData, tl: Timeline) -> list[str]:
    """Keyframe plain objects (link name -> object whose origin is the link frame)."""
    warnings = check_links(log.link_names, list(objects), "objects")
    index = {n: i for i, n in enumerate(log.link_names)}
    for name, ob in objects.items():
        ob.parent = None
        ob.rotation_mode = "QUATERNION"
        k = index[name]
        set_vector_keys(ob, "location", tl.frames, tl.link_pos[:, k])
        set_vector_keys(ob, "rotation_quaternion", tl.frames, _continuous(tl.link_quat[:, k]))
    return warnings


# -- environment -----------------------------------------------------------------------------------------


def ground_height(log: LogData) -> float:
    """The ground plane's height: logged when the log has it, else where the contacts lie, else under the body."""
    for source in (log.attrs, log.scene):
        if source.get("ground_height") is not None:
            return float(source["ground_height"])
    ball = log.ball or {}
    if ball.get("position") is not None and ball.get("radius"):
        # On the treadmill the overlays lie in the plane touching the top of the ball.
        return float(ball["position"][2]) + float(ball["radius"])
    pts = log.point.reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(1)]
    if len(pts):
        return float(np.median(pts[:, 2]))
    return float(np.nanmin(log.link_pos[..., 2])) if log.link_pos.size else 0.0


def _checker_material(name: str, rgba) -> bpy.types.Material:
    m = bpy.data.materials.get(name) or bpy.data.materials.new(name)
    overlays.set_color(m, rgba)
    return m


def _checker_plane(name: str, centre, half: float, tile: float, z: float, collection):
    n = max(2, min(200, int(np.ceil(2 * half / tile))))
    tile = 2 * half / n
    xs = centre[0] - half + tile * np.arange(n + 1)
    ys = centre[1] - half + tile * np.arange(n + 1)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    verts = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, z)])
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    a = (i * (n + 1) + j).ravel()
    quads = np.column_stack([a, a + n + 1, a + n + 2, a + 1])
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts.tolist(), [], quads.tolist())
    me.materials.append(_checker_material("scan2sim ground light", (0.82, 0.82, 0.80, 1.0)))
    me.materials.append(_checker_material("scan2sim ground dark", (0.62, 0.62, 0.60, 1.0)))
    me.polygons.foreach_set("material_index", ((i + j) % 2).ravel().astype(np.int32))
    me.update()
    ob = bpy.data.objects.new(name, me)
    collection.objects.link(ob)
    return ob


def _ball(log: LogData, tl: Timeline, collection):
    ball = log.ball or {}
    radius = float(ball.get("radius") or (log.scene.get("ball") or {}).get("radius") or 0)
    centre = ball.get("position") or (log.scene.get("ball") or {}).get("position")
    if not radius or centre is None:
        return None
    me = bpy.data.meshes.new("scan2sim ball")
    import bmesh
    bm = bmesh.new()
    bmesh.ops.create_uvsphere(bm, u_segments=64, v_segments=32, radius=radius)
    bm.to_mesh(me)
    bm.free()
    me.materials.append(_checker_material("scan2sim ball light", (0.85, 0.80, 0.65, 1.0)))
    me.materials.append(_checker_material("scan2sim ball dark", (0.45, 0.40, 0.30, 1.0)))
    centres = np.array([p.center for p in me.polygons])
    lon = np.floor((np.arctan2(centres[:, 1], centres[:, 0]) + np.pi) / (np.pi / 8)).astype(int)
    lat = np.floor((np.arcsin(np.clip(centres[:, 2] / radius, -1, 1)) + np.pi / 2) / (np.pi / 8)).astype(int)
    me.polygons.foreach_set("material_index", ((lon + lat) % 2).astype(np.int32))
    for p in me.polygons:
        p.use_smooth = True
    ob = bpy.data.objects.new("scan2sim ball", me)
    collection.objects.link(ob)
    ob.location = centre
    if log.ball_rotation is not None and len(log.ball_rotation):
        # Three hinges x, then y, then z (parent first): R = Rx Ry Rz, Blender's 'ZYX' order.
        ob.rotation_mode = "ZYX"
        set_vector_keys(ob, "rotation_euler", tl.frames, tl.at(log.ball_rotation))
    return ob


def build_environment(log: LogData, tl: Timeline, collection, body_length: float) -> list:
    """The ground (flat scenes) or the treadmill ball (from the log's scene description)."""
    kind = log.scene.get("kind", "flat")
    if kind == "treadmill" or log.ball:
        ob = _ball(log, tl, collection)
        return [ob] if ob is not None else []
    if kind == "tethered":
        return []
    xy = tl.link_pos[..., :2].reshape(-1, 2)
    lo, hi = xy.min(0), xy.max(0)
    half = 0.5 * float(max(hi - lo)) + 2.0 * body_length
    return [_checker_plane("scan2sim ground", 0.5 * (lo + hi), half, body_length / 4, ground_height(log), collection)]


# -- the operator's entry point --------------------------------------------------------------------------


@dataclass
class ReplayOptions:
    fps: float = 30.0
    speed: float = 1.0
    frame_start: int = 1
    t_start: float | None = None
    t_end: float | None = None
    environment: bool = True
    overlays: overlays.OverlayOptions = field(default_factory=overlays.OverlayOptions)


@dataclass
class Replay:
    timeline: Timeline
    log: LogData
    collection: object
    """Everything the replay added: the ground or ball, and the overlays collection."""
    overlays: object
    """The overlays' own collection (hide it to switch them all off at once)."""
    objects: dict
    warnings: list[str]


def replay_collection(scene, name: str):
    """A fresh collection for the replay's own objects (a reload replaces the previous one)."""
    full = f"{name}{COLLECTION_SUFFIX}"
    _remove_collection(bpy.data.collections.get(full))
    coll = bpy.data.collections.new(full)
    scene.collection.children.link(coll)
    return coll


def body_length(target) -> float:
    """Diagonal of the box around the rig's meshes, the length scale of the overlays."""
    obs = [o for o in (target.children_recursive if hasattr(target, "children_recursive") else target.values())
           if o.type == "MESH" and len(o.data.vertices)]
    if not obs:
        return 1.0
    bpy.context.view_layer.update()
    pts = []
    for o in obs:
        co = np.empty(3 * len(o.data.vertices))
        o.data.vertices.foreach_get("co", co)
        m = matrix_np(o.matrix_world)
        pts.append(co.reshape(-1, 3) @ m[:3, :3].T + m[:3, 3])
    pts = np.concatenate(pts)
    return float(np.linalg.norm(pts.max(0) - pts.min(0))) or 1.0


def load_log(context_or_scene, path_or_log, target, options: ReplayOptions | None = None,
             link_groups: dict[str, list[str]] | None = None, dof_links: dict[str, str] | None = None) -> Replay:
    """Replay a run log on `target` (a scan2sim rig armature, or {link name: object}) in a scene.

    `path_or_log` is a run.h5 path or a LogData. `link_groups` (e.g. leg -> tarsal links) decides
    which contacts make up one foot of the support polygon; `dof_links` (DoF -> link) the torque
    colouring. Sets the scene's frame range and rate so the timeline scrubs the run."""
    scene = getattr(context_or_scene, "scene", context_or_scene)
    options = options or ReplayOptions()
    log = path_or_log if isinstance(path_or_log, LogData) else read_log_file(path_or_log)
    tl = timeline(log, options.fps, options.speed, options.frame_start, options.t_start, options.t_end)
    is_rig = isinstance(target, bpy.types.Object) and target.type == "ARMATURE"
    warnings = list(log.warnings)
    warnings += animate_rig(target, log, tl) if is_rig else animate_objects(target, log, tl)
    name = target.name if is_rig else "scan2sim"
    coll = replay_collection(scene, name)
    length = body_length(target)
    objects = {"environment": build_environment(log, tl, coll, length) if options.environment else []}
    meshes = _link_meshes(target) if is_rig else {n: [o] for n, o in target.items()}
    layer = bpy.data.collections.new(f"{name} overlays")
    coll.children.link(layer)
    objects.update(overlays.build(scene, log, tl, layer, options.overlays, length, ground_height(log),
                                  link_groups=link_groups, link_meshes=meshes, dof_links=dof_links))
    if is_rig and options.overlays.muscles.show:
        objects["muscles"] = muscle_colours(target, log, tl, options.overlays.muscles)
    fps = float(options.fps)
    scene.render.fps = max(1, int(round(fps)))
    scene.render.fps_base = scene.render.fps / fps
    scene.frame_start, scene.frame_end = tl.frame_start, tl.frame_end
    scene.frame_set(tl.frame_start)
    return Replay(tl, log, coll, layer, objects, warnings)


def clear_replay(scene, target) -> None:
    """Undo load_log on a rig: its animation, the replay collection, muted limits back on."""
    is_rig = isinstance(target, bpy.types.Object) and target.type == "ARMATURE"
    obs = [target] if is_rig else list(target.values())
    for ob in obs:
        if ob.animation_data is not None and ob.animation_data.action is not None:
            action = ob.animation_data.action
            ob.animation_data.action = None
            if action.users == 0:
                bpy.data.actions.remove(action)
    if is_rig:
        for bone_name, constraint in target.get(MUTED_KEY, []):
            pb = target.pose.bones.get(bone_name)
            c = pb.constraints.get(constraint) if pb is not None else None
            if c is not None:
                c.mute = False
        if MUTED_KEY in target:
            del target[MUTED_KEY]
        for pb in target.pose.bones:
            pb.matrix_basis.identity()
    _remove_collection(bpy.data.collections.get(f"{target.name if is_rig else 'scan2sim'}{COLLECTION_SUFFIX}"))
    if is_rig:
        drawing.clear(target)  # the muscles the replay drew and coloured


def _remove_collection(coll) -> None:
    if coll is None:
        return
    for child in list(coll.children):
        _remove_collection(child)
    for ob in list(coll.objects):
        bpy.data.objects.remove(ob, do_unlink=True)
    bpy.data.collections.remove(coll)


def _link_meshes(arm) -> dict[str, list]:
    out: dict[str, list] = {}
    links = {b.name: props.link_name(b) for b in arm.data.bones}
    for ob in arm.children_recursive:
        if ob.type == "MESH" and ob.parent_type == "BONE" and ob.parent_bone in links:
            if getattr(ob, "scan2sim", None) is not None and ob.scan2sim.role in ("COLLISION", "IGNORE"):
                continue
            out.setdefault(links[ob.parent_bone], []).append(ob)
    return out
