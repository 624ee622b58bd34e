"""What a render job is, as plain data: it is written to job.json and read back by
the Blender processes that build the scene and render the frames (no bpy here)."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field


@dataclass
class Job:
    """Everything a render needs, JSON-serialisable. Paths absolute."""

    log: str
    out: str
    model: str | None = None
    model_units: str | None = None
    model_dir: str | None = None
    allow_outside_paths: bool = False
    camera: str = "iso"
    camera_blend: str | None = None
    ortho: bool = False
    zoom: float = 1.0
    fps: float = 30.0
    speed: float = 1.0
    t_start: float | None = None
    t_end: float | None = None
    stride: int = 1
    first_frame: int | None = None
    last_frame: int | None = None
    resolution: tuple[int, int] = (1280, 720)
    engine: str = "workbench"
    samples: int | None = None
    transparent: bool = False
    video: str | None = None
    """MP4 path; None: no video."""
    frames: bool = True
    """Keep the PNG frames in `out` (the video is made from them either way)."""
    workers: int = 1
    executor: str = "local"
    save_blend: str | None = None
    body_alpha: float = 1.0
    overlays: dict = field(default_factory=dict)
    """Overlay style fields by part: {"arrows": {"show": False, "scale": 0.01}, "com": {...}, ...}
    (the dataclasses of scan2sim.blender_addon.replay.overlays)."""
    progress: bool = True

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=1)

    @classmethod
    def from_json(cls, text: str) -> "Job":
        d = json.loads(text)
        d["resolution"] = tuple(d["resolution"])
        return cls(**d)


def overlay_dict(args) -> dict:
    """The overlay switches and styles of the command line, as Job.overlays."""
    def given(**kw):
        return {k: v for k, v in kw.items() if v is not None}

    return {
        "arrows": given(show=not args.no_arrows, split=args.split_forces or None, scale=args.arrow_scale,
                        threshold=args.force_threshold, width=args.arrow_width, color=args.arrow_color,
                        friction_color=args.friction_color),
        "com": given(show=not args.no_com, trail=not args.no_trail, trail_seconds=args.trail_seconds,
                     size=args.com_size, color=args.com_color),
        "support": given(show=not args.no_support, inside=args.stable_color, outside=args.unstable_color),
        "torque": given(show=args.torque, max_torque=args.max_torque),
        "caption": given(show=not args.no_caption),
    }


def model_named_by_log(job: Job, named: str) -> Path:
    """The model a log names (when no --model is given), as an absolute path. It must lie
    in the log's folder or the current one: a log is a file like any other and must not
    lead outside the folders the user gave, unless --allow-outside-paths."""
    from pathlib import Path

    from scan2sim.errors import UserError
    if not named:
        raise UserError(f"{job.log} does not say which model it ran; give --model MODEL")
    p = Path(named)
    if not p.is_absolute() and not p.exists():
        p = Path(job.log).parent / p
    p = p.resolve()
    roots = [Path(job.log).parent.resolve(), Path.cwd().resolve()]
    if not job.allow_outside_paths and not any(r == p or r in p.parents for r in roots):
        raise UserError(f"{job.log} names the model {named}, outside the log's folder and the current folder; "
                        "give --model MODEL (or --allow-outside-paths if you trust the log)")
    if not p.exists():
        raise UserError(f"the model {named} (from the log) does not exist; give --model MODEL")
    return p
