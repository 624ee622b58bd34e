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
    (the dataclasses of scan2sim.blender_addon.overlays)."""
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
