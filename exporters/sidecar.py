"""Muscles beside an SDF or URDF file, which have no element for them:
NAME.muscles.json next to NAME.sdf / NAME.urdf, in the file's units."""

from __future__ import annotations

import json
from pathlib import Path

from .model import Model, ModelError, Muscle, MusclePoint


def sidecar_path(model_file: Path) -> Path:
    model_file = Path(model_file)
    return model_file.with_name(model_file.stem + ".muscles.json")


def write_muscles_sidecar(model: Model, stage: Path, model_file_name: str) -> None:
    """`model` already in the file's units; nothing is written when it has no muscles."""
    if not model.muscles:
        return
    data = {"format": "scan2sim.muscles", "version": 1, "model": model.name, "muscles": [
        {"name": m.name, "points": [{"link": p.link, "position": list(p.position)} for p in m.points],
         "max_isometric_force": m.max_isometric_force, "optimal_fiber_length": m.optimal_fiber_length,
         "tendon_slack_length": m.tendon_slack_length, "pennation_angle": m.pennation_angle,
         "max_contraction_velocity": m.max_contraction_velocity} for m in model.muscles]}
    sidecar_path(stage / model_file_name).write_text(json.dumps(data, indent=1) + "\n")


def read_muscles_sidecar(model_file: Path) -> list[Muscle]:
    """Muscles from the side file, in the file's units; [] when there is none."""
    path = sidecar_path(model_file)
    if not path.is_file():
        return []
    try:
        data = json.loads(path.read_text())
        return [Muscle(m["name"], [MusclePoint(p["link"], tuple(float(v) for v in p["position"])) for p in m["points"]],
                       float(m["max_isometric_force"]), float(m["optimal_fiber_length"]),
                       float(m["tendon_slack_length"]), float(m.get("pennation_angle", 0.0)),
                       float(m.get("max_contraction_velocity", 10.0))) for m in data["muscles"]]
    except (ValueError, KeyError, TypeError) as e:
        raise ModelError(f"{path}: damaged muscle file ({e}); re-export the model") from None
