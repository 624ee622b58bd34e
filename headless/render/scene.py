"""The render job's stage: camera presets fitted to the motion, lights, the
default look (Workbench, true colours) and the output settings."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import bpy
import mathutils
import numpy as np

from scan2sim.blender_addon.replay.keys import set_vector_keys
from scan2sim.blender_addon.replay.animation import Timeline
from scan2sim.errors import UserError

CAMERAS = ("iso", "side", "front", "top", "follow")
VIEW = {
    # Direction from the target to the camera, and the picture's up direction.
    "iso": ((0.55, -1.0, 0.6), (0.0, 0.0, 1.0)),
    "side": ((0.0, -1.0, 0.0), (0.0, 0.0, 1.0)),
    "front": ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "top": ((0.0, 0.0, 1.0), (1.0, 0.0, 0.0)),
    "follow": ((0.55, -1.0, 0.45), (0.0, 0.0, 1.0)),
}
ENGINES = {"workbench": "BLENDER_WORKBENCH", "eevee": "BLENDER_EEVEE", "cycles": "CYCLES"}
LENS = 50.0
SENSOR = 36.0


@dataclass
class Look:
    engine: str = "workbench"
    resolution: tuple[int, int] = (1280, 720)
    samples: int | None = None
    """Workbench anti-aliasing samples (1, 5, 8, 11, 16, 32), or Cycles/EEVEE samples."""
    background: tuple[float, float, float] = (0.93, 0.94, 0.96)
    transparent: bool = False


def look_at(eye: np.ndarray, target: np.ndarray, up) -> mathutils.Matrix:
    forward = np.asarray(target, dtype=float) - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up)
    if np.linalg.norm(right) < 1e-9:
        right = np.cross(forward, (0.0, 1.0, 0.0))
    right /= np.linalg.norm(right)
    true_up = np.cross(right, forward)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = right, true_up, -forward, eye
    return mathutils.Matrix(m.tolist())


def _half_fov(scene) -> float:
    """Half of the smaller field of view of a LENS mm camera at the scene's aspect."""
    w, h = scene.render.resolution_x, scene.render.resolution_y
    half_large = np.arctan(0.5 * SENSOR / LENS)
    return float(half_large if w == h else np.arctan(np.tan(half_large) * min(w, h) / max(w, h)))


def add_camera(scene, preset: str, tl: Timeline, body_length: float, ortho: bool = False,
               margin: float = 1.15, zoom: float = 1.0) -> bpy.types.Object:
    """A camera of `preset` framing the whole motion (or the body, following the CoM); `zoom` > 1 closer."""
    if preset not in VIEW:
        raise UserError(f"unknown camera {preset!r}; use one of {', '.join(CAMERAS)} or --camera-blend FILE")
    direction, up = VIEW[preset]
    direction = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    pts = tl.link_pos.reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(1)]
    if preset == "follow":
        centre = tl.com[0]
        radius = 0.6 * body_length
    else:
        lo, hi = pts.min(0), pts.max(0)
        centre = 0.5 * (lo + hi)
        # Link origins sit inside the body: a little more than them holds wing and leg tips.
        radius = 0.5 * float(np.linalg.norm(hi - lo)) + 0.2 * body_length
    if not zoom > 0:
        raise UserError(f"--zoom must be positive (got {zoom})")
    radius *= margin / zoom
    cam_data = bpy.data.cameras.new(f"camera {preset}")
    cam_data.lens, cam_data.sensor_width, cam_data.sensor_fit = LENS, SENSOR, "AUTO"
    distance = radius / np.sin(_half_fov(scene))
    if ortho:
        cam_data.type = "ORTHO"
        w, h = scene.render.resolution_x, scene.render.resolution_y
        cam_data.ortho_scale = 2 * radius * max(w, h) / min(w, h)
    cam_data.clip_start = max(distance - 2.5 * radius, distance * 1e-3)
    cam_data.clip_end = distance + 4 * radius
    cam = bpy.data.objects.new(f"camera {preset}", cam_data)
    scene.collection.objects.link(cam)
    cam.matrix_world = look_at(centre + direction * distance, centre, up)
    if preset == "follow":
        offset = np.asarray(cam.matrix_world.translation) - centre
        set_vector_keys(cam, "location", tl.frames, _smooth(tl.com, tl.fps) + offset)
    scene.camera = cam
    return cam


def _smooth(x: np.ndarray, fps: float, seconds: float = 0.25) -> np.ndarray:
    """Moving average over about `seconds` of output time, so the follow camera does not shake."""
    k = max(1, int(round(seconds * fps)))
    if k == 1 or len(x) < 3:
        return x
    pad = np.pad(x, ((k, k), (0, 0)), mode="edge")
    kernel = np.ones(2 * k + 1) / (2 * k + 1)
    return np.column_stack([np.convolve(pad[:, i], kernel, mode="valid") for i in range(x.shape[1])])


def camera_from_blend(scene, spec: str) -> bpy.types.Object:
    """The camera object NAME (or the first camera) of FILE.blend, given as FILE[:NAME]."""
    path, _, name = spec.partition(":") if not Path(spec).is_file() else (spec, "", "")
    if not Path(path).is_file():
        raise UserError(f"--camera-blend {spec}: {path} does not exist; give FILE.blend or FILE.blend:CAMERA")
    with bpy.data.libraries.load(path, link=False) as (src, dst):
        if name and name not in src.objects:
            raise UserError(f"--camera-blend {spec}: no object {name!r} in {path} (it has {', '.join(src.objects)})")
        dst.objects = [name] if name else list(src.objects)
    cams = [o for o in dst.objects if o is not None and o.type == "CAMERA"]
    for o in dst.objects:
        if o is not None and o not in cams[:1]:
            bpy.data.objects.remove(o)
    if not cams:
        raise UserError(f"--camera-blend {spec}: {path} holds no camera object")
    cam = cams[0]
    scene.collection.objects.link(cam)
    scene.camera = cam
    return cam


def set_look(scene, look: Look, body_length: float) -> None:
    if look.engine not in ENGINES:
        raise UserError(f"unknown render engine {look.engine!r}; use one of {', '.join(ENGINES)}")
    r = scene.render
    try:
        r.engine = ENGINES[look.engine]
    except TypeError:
        # Blender 4.2-4.4 call the new EEVEE "BLENDER_EEVEE_NEXT".
        r.engine = f"{ENGINES[look.engine]}_NEXT"
    r.resolution_x, r.resolution_y = look.resolution
    r.resolution_percentage = 100
    r.film_transparent = look.transparent
    # Frames rendered by different processes or on different days must be byte-identical.
    for stamp in ("date", "time", "render_time", "memory", "hostname", "frame_range", "lens", "filename"):
        setattr(r, f"use_stamp_{stamp}", False)
    # True colours: the overlay colours in the picture are the ones asked for.
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    world = scene.world or bpy.data.worlds.new("scan2sim world")
    scene.world = world
    world.color = look.background
    if look.engine == "workbench":
        sh = scene.display.shading
        sh.light = "STUDIO"
        sh.color_type = "MATERIAL"
        sh.show_object_outline = True
        sh.object_outline_color = (0.15, 0.15, 0.15)
        sh.show_shadows = False
        sh.show_cavity = False
        sh.background_type = "WORLD"
        scene.display.render_aa = workbench_aa(look.samples)
        return
    _lights(scene, body_length)
    _world_nodes(world, look.background)
    if look.engine == "cycles":
        scene.cycles.samples = look.samples or 64
        scene.cycles.device = "CPU"
    else:
        scene.eevee.taa_render_samples = look.samples or 32


def workbench_aa(samples: int | None) -> str:
    """Workbench anti-aliasing for a sample count: 1 is none, otherwise the next level it offers."""
    if samples is None:
        return "8"
    if samples <= 1:
        return "OFF"
    return next((str(k) for k in (5, 8, 11, 16, 32) if samples <= k), "32")


def _world_nodes(world, rgb):
    tree = world.node_tree
    if tree is None:
        world.use_nodes = True
        tree = world.node_tree
    bg = next((n for n in tree.nodes if n.type == "BACKGROUND"), None)
    if bg is not None:
        bg.inputs["Color"].default_value = (*rgb, 1.0)
        bg.inputs["Strength"].default_value = 1.0


def _lights(scene, body_length: float) -> None:
    for name, rot, energy in (("key", (0.7, 0.2, 0.6), 4.0), ("fill", (1.0, -0.3, -2.4), 1.5)):
        light = bpy.data.lights.new(f"scan2sim {name}", "SUN")
        light.energy = energy
        light.angle = 0.2
        ob = bpy.data.objects.new(f"scan2sim {name} light", light)
        ob.rotation_euler = rot
        scene.collection.objects.link(ob)


def set_png_output(scene) -> None:
    s = scene.render.image_settings
    if hasattr(s, "media_type"):
        s.media_type = "IMAGE"
    s.file_format = "PNG"
    s.color_mode = "RGBA" if scene.render.film_transparent else "RGB"
    s.color_depth = "8"
    s.compression = 15


def set_video_output(scene, fps: float) -> None:
    s = scene.render.image_settings
    if hasattr(s, "media_type"):
        s.media_type = "VIDEO"
    s.file_format = "FFMPEG"
    ff = scene.render.ffmpeg
    ff.format, ff.codec = "MPEG4", "H264"
    ff.constant_rate_factor = "HIGH"
    ff.ffmpeg_preset = "GOOD"
    scene.render.fps = max(1, int(round(fps)))
    scene.render.fps_base = scene.render.fps / fps
