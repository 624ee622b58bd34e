"""The render job's steps inside Blender: build the scene from the model and the
log, render a list of frames to PNG, assemble PNG frames into an MP4 with
Blender's own FFmpeg. render/command.py decides where each step runs."""

from __future__ import annotations

import contextlib
import json
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import bpy
from scan2sim.progress import tqdm

from scan2sim.blender_addon.replay import animation as replay, overlays

from scan2sim.blender_addon.properties import props
from scan2sim.blender_addon.adapters.scene import build_scene
from scan2sim.errors import UserError
from scan2sim.exporters.formats import read_model
from scan2sim.exporters.model import Model
from scan2sim.exporters.units import units_named

from . import scene as render_scene
from ..legs import tarsal_links
from .log import load_for_render, warn
from .spec import Job, model_named_by_log

FRAME_NAME = "frame_{:05d}.png"


def _rgba(value) -> tuple:
    return tuple(float(c) for c in value)


def overlay_options(job: Job) -> overlays.OverlayOptions:
    o = overlays.OverlayOptions()
    for part, values in job.overlays.items():
        style = getattr(o, part)
        for k, v in values.items():
            setattr(style, k, _rgba(v) if isinstance(v, (list, tuple)) else v)
    return o


@dataclass
class Prepared:
    frames: list[int]
    fps: float
    warnings: list[str]
    replay: replay.Replay | None = None


@contextlib.contextmanager
def quiet_stdout(enabled: bool = True):
    """Blender prints a line per saved frame on the C-level stdout: keep the progress bar readable."""
    if not enabled:
        yield
        return
    sys.stdout.flush()
    saved = os.dup(1)
    with open(os.devnull, "w") as null:
        os.dup2(null.fileno(), 1)
        try:
            yield
        finally:
            sys.stdout.flush()
            os.dup2(saved, 1)
            os.close(saved)


def fresh_file() -> None:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    if not hasattr(bpy.types.Bone, "scan2sim"):
        props.register()


def _model(job: Job, log: replay.LogData) -> Model:
    if job.model:
        p = Path(job.model)
        if not p.exists():
            raise UserError(f"the model {job.model} (from --model) does not exist; give --model MODEL")
    else:
        p = model_named_by_log(job, str(log.attrs.get("model_file") or ""))
    units = units_named(job.model_units) if job.model_units else None
    return read_model(p, units=units, allow_outside_paths=job.allow_outside_paths, model_dir=job.model_dir)


def _frame_list(job: Job, tl: replay.Timeline) -> list[int]:
    first = tl.frame_start if job.first_frame is None else job.first_frame
    last = tl.frame_end if job.last_frame is None else min(job.last_frame, tl.frame_end)
    frames = list(range(max(first, tl.frame_start), last + 1, max(1, job.stride)))
    if not frames:
        raise UserError(f"the frame range {first}..{last} holds no frame of this log "
                        f"(it has frames {tl.frame_start}..{tl.frame_end} at {tl.fps:g} fps)")
    return frames


def _see_through(arm, alpha: float) -> None:
    """Body materials at `alpha` (meshes without one get a shared grey), to show the CoM inside."""
    plain = None
    for ob in arm.children_recursive:
        if ob.type != "MESH" or ob.hide_render:
            continue
        if not ob.material_slots or ob.material_slots[0].material is None:
            if plain is None:
                plain = bpy.data.materials.new("scan2sim body")
                overlays.set_color(plain, (0.8, 0.8, 0.8, alpha))
            if not ob.material_slots:
                ob.data.materials.append(None)
            ob.material_slots[0].link = "OBJECT"
            ob.material_slots[0].material = plain
    for m in {s.material for ob in arm.children_recursive for s in ob.material_slots if s.material}:
        overlays.set_color(m, (*m.diffuse_color[:3], alpha))


def build(job: Job) -> Prepared:
    """A fresh file holding the rig animated from the log, its overlays, camera and look."""
    log = load_for_render(job.log)
    for w in log.warnings:
        warn(w)
    model = _model(job, log)
    fresh_file()
    scene = bpy.context.scene
    scene.name = "scan2sim"
    with quiet_stdout():
        arm = build_scene(model)
    for ob in arm.children_recursive:
        if ob.scan2sim.role == "COLLISION":
            ob.hide_render = ob.hide_viewport = True
    if job.body_alpha < 1.0:
        _see_through(arm, job.body_alpha)
    groups = tarsal_links(log.link_names) or None
    dof_links = {d.name: j.child for j in model.joints for d in j.dofs}
    opts = replay.ReplayOptions(fps=job.fps, speed=job.speed, t_start=job.t_start, t_end=job.t_end,
                                overlays=overlay_options(job))
    rp = replay.load_log(scene, log, arm, opts, link_groups=groups, dof_links=dof_links)
    for w in rp.warnings[len(log.warnings):]:
        warn(w)
    length = replay.body_length(arm)
    look = render_scene.Look(job.engine, tuple(job.resolution), job.samples, transparent=job.transparent)
    render_scene.set_look(scene, look, length)
    if job.camera_blend:
        render_scene.camera_from_blend(scene, job.camera_blend)
    else:
        render_scene.add_camera(scene, job.camera, rp.timeline, length, ortho=job.ortho, zoom=job.zoom)
    overlays.place_caption(scene)
    render_scene.set_png_output(scene)
    return Prepared(_frame_list(job, rp.timeline), rp.timeline.fps, rp.warnings, rp)


def save_blend(path: str | Path) -> None:
    with quiet_stdout():
        bpy.ops.wm.save_as_mainfile(filepath=str(path), check_existing=False, copy=True, compress=False)


def open_blend(path: str | Path) -> None:
    if not hasattr(bpy.types.Bone, "scan2sim"):
        props.register()
    with quiet_stdout():
        bpy.ops.wm.open_mainfile(filepath=str(path))
    overlays.register_handlers()


def render_frames(frames: list[int], out_dir: str | Path, progress: bool = True, label: str = "render") -> list[Path]:
    """Render `frames` of the current scene to out_dir/frame_NNNNN.png."""
    scene = bpy.context.scene
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for f in tqdm(frames, desc=label, unit="frame", disable=not progress, file=sys.stderr):
        scene.frame_set(f)
        path = out_dir / FRAME_NAME.format(f)
        scene.render.filepath = str(path)
        with quiet_stdout():
            bpy.ops.render.render(write_still=True)
        if not path.is_file():
            raise UserError(f"Blender did not write frame {f} to {path}")
        written.append(path)
    return written


def assemble_video(frame_paths: list[Path], video: str | Path, fps: float, progress: bool = True) -> Path:
    """One MP4 from PNG frames in order, with the sequencer and Blender's bundled FFmpeg."""
    if not frame_paths:
        raise UserError("no frames to assemble into a video")
    video = Path(video)
    scene = bpy.data.scenes.new("scan2sim video")
    first = frame_paths[0]
    w, h = _png_size(first)
    scene.render.resolution_x, scene.render.resolution_y = w - w % 2, h - h % 2
    scene.render.resolution_percentage = 100
    se = scene.sequence_editor_create()
    strips = se.strips if hasattr(se, "strips") else se.sequences
    strip = strips.new_image("frames", str(first), channel=1, frame_start=1)
    for p in frame_paths[1:]:
        if p.parent != first.parent:
            raise UserError("all frames of a video must be in one folder")
        strip.elements.append(p.name)
    scene.frame_start, scene.frame_end = 1, len(frame_paths)
    render_scene.set_video_output(scene, fps)
    scene.view_settings.view_transform = "Standard"
    scene.render.filepath = str(video)
    scene.render.use_file_extension = False
    window_scene = bpy.context.window.scene if bpy.context.window else None
    with quiet_stdout():
        bpy.ops.render.render(animation=True, scene=scene.name)
    if window_scene is not None:
        bpy.context.window.scene = window_scene
    bpy.data.scenes.remove(scene)
    if not video.is_file():
        raise UserError(f"Blender's FFmpeg did not write {video}")
    return video


def _png_size(path: Path) -> tuple[int, int]:
    with open(path, "rb") as f:
        head = f.read(24)
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


def run_stage(job: Job, stage: str, stage_dir: Path, frames: list[int] | None = None, index: int = 0) -> None:
    """One step of a job in this Blender: 'all' (one process does everything), 'prepare' (build and save
    the scene for the workers), 'frames' (render some frames of the saved scene), 'assemble' (the video)."""
    stage_dir = Path(stage_dir)
    frame_dir = stage_dir / "frames"
    blend = stage_dir / "scene.blend"
    if stage in ("all", "prepare"):
        prep = build(job)
        (stage_dir / "frames.json").write_text(json.dumps({"frames": prep.frames, "fps": prep.fps,
                                                           "warnings": prep.warnings}))
        if stage == "prepare" or job.save_blend:
            save_blend(blend)
        if stage == "prepare":
            return
        paths = render_frames(prep.frames, frame_dir, job.progress)
        if job.video:
            assemble_video(paths, stage_dir / "video.mp4", prep.fps / job.stride, job.progress)
    elif stage == "frames":
        open_blend(blend)
        render_frames(frames or [], frame_dir, job.progress, label=f"render worker {index}")
    elif stage == "assemble":
        info = json.loads((stage_dir / "frames.json").read_text())
        fresh_file()
        paths = [frame_dir / FRAME_NAME.format(f) for f in info["frames"]]
        assemble_video(paths, stage_dir / "video.mp4", info["fps"] / job.stride, job.progress)
    else:
        raise UserError(f"unknown render stage {stage!r}")
