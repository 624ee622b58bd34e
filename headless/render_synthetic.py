"""A tiny model and a hand-made run log with known poses, contacts and centre of
mass, written with the real LogWriter: what the render tests and the render
benchmark draw, so a picture can be checked against where things must be."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from scan2sim.exporters.model import Box, Collision, Dof, Inertial, Joint, Link, Material, Model, Visual
from scan2sim.exporters.model_json import write_model_json
from scan2sim.exporters.transforms import Pose

from .engines.base import Observation
from .log import Header, LogWriter

BODY = (0.02, 0.01, 0.006)
LEG = (0.002, 0.002, 0.012)
BODY_COLOR = (0.30, 0.45, 0.85, 1.0)
LEG_COLOR = (0.35, 0.35, 0.35, 1.0)


def _box_inertial(mass, size):
    x, y, z = size
    return Inertial(mass, (0, 0, 0), (mass * (y * y + z * z) / 12, mass * (x * x + z * z) / 12,
                                      mass * (x * x + y * y) / 12, 0, 0, 0))


def two_box_model() -> Model:
    """A body box and one leg box below it on a hinge: links 'body' and 'leg', free base."""
    leg_pose = Pose((0.006, -0.008, -0.009))
    body = Link("body", Pose((0, 0, 0)), _box_inertial(1e-3, BODY),
                [Visual("body_visual", Box(BODY), material=Material("body", BODY_COLOR))],
                [Collision("body_collision", Box(BODY))])
    leg = Link("leg", leg_pose, _box_inertial(1e-4, LEG),
               [Visual("leg_visual", Box(LEG), material=Material("leg", LEG_COLOR))],
               [Collision("leg_collision", Box(LEG))])
    hinge = Joint("leg_joint", "body", "leg", [Dof("leg_joint", "hinge", (0, 1, 0), -1.0, 1.0, effort=1.0)],
                  Pose((0, 0, LEG[2] / 2)))
    return Model("two_boxes", [body, leg], [hinge])


@dataclass
class Step:
    time: float
    poses: dict[str, tuple]
    """link -> (xyz, quat wxyz) in the world."""
    contacts: dict[str, tuple] = field(default_factory=dict)
    """link -> (point, normal force, friction force)."""
    com: tuple = (0.0, 0.0, 0.0)
    torque: float = 0.0


def write_log(path: str | Path, model: Model, steps: list[Step], model_file: str = "", flush_every: int = 1,
              close: bool = True, scene: dict | None = None) -> LogWriter:
    """Write `steps` with the real LogWriter; `close=False` leaves the file as a killed run would."""
    links = [lk.name for lk in model.links]
    dofs = [d.name for d in model.dofs]
    header = Header("synthetic", 1e-3, model.name, dofs, links, {"kind": "synthetic"},
                    scene or {"kind": "flat", "ground_height": 0.0}, {"gravity": 9.81}, model_file,
                    model.total_mass())
    w = LogWriter(path, header, flush_every=flush_every)
    for s in steps:
        n = len(links)
        normal, friction = np.zeros((n, 3)), np.zeros((n, 3))
        point = np.full((n, 3), np.nan)
        for name, (p, fn, ff) in s.contacts.items():
            k = links.index(name)
            point[k], normal[k], friction[k] = p, fn, ff
        w.append(Observation(
            s.time, np.zeros(len(dofs)), np.zeros(len(dofs)), np.full(len(dofs), s.torque),
            np.array([s.poses[n][0] for n in links], dtype=float), np.array([s.poses[n][1] for n in links], dtype=float),
            normal, friction, point, np.asarray(s.com, dtype=float)))
    if close:
        w.close()
    else:
        w.flush()
    return w


@dataclass
class Scenario:
    """The known truth of the synthetic log: where the contact is, how big, where the CoM is."""

    model_dir: Path
    log: Path
    contact_link: str = "leg"
    contact_point: tuple = (0.006, -0.0095, 0.0)
    big_force: tuple = (0.0, 0.0, 0.5)
    small_force: tuple = (0.0, 0.0, 1e-6)
    com: tuple = (-0.004, -0.012, 0.014)
    body_start: tuple = (0.0, 0.0, 0.015)
    body_shift: float = 0.006
    fps: float = 30.0
    steps_per_frame: int = 10
    frames: int = 2

    def body_position(self, t: float) -> np.ndarray:
        """The body moves along +x by body_shift per output frame."""
        return np.asarray(self.body_start) + np.array([self.body_shift * t * self.fps, 0, 0])

    def force(self, frame: int) -> tuple:
        """Frame 1 (index 0) pushes hard; every later frame stays below any threshold."""
        return self.big_force if frame == 0 else self.small_force


def write_scenario(folder: str | Path, frames: int = 2) -> Scenario:
    """model.json of two_box_model() and run.h5 with `frames` output frames at 30 fps."""
    folder = Path(folder)
    model = two_box_model()
    model_dir = folder / "model"
    write_model_json(model, model_dir)
    sc = Scenario(model_dir, folder / "run.h5", frames=frames)
    leg_offset = np.asarray(model.link("leg").pose.xyz)
    steps = []
    n = (frames - 1) * sc.steps_per_frame + 1
    for i in range(n):
        t = i / (sc.fps * sc.steps_per_frame)
        frame = int(round(t * sc.fps))
        body = sc.body_position(t)
        shift = body - np.asarray(sc.body_start)
        point = np.asarray(sc.contact_point) + shift
        steps.append(Step(t, {"body": (body, (1, 0, 0, 0)), "leg": (body + leg_offset, (1, 0, 0, 0))},
                          {sc.contact_link: (point, sc.force(frame), (0.0, 0.0, 0.0))},
                          tuple(np.asarray(sc.com) + shift)))
    write_log(sc.log, model, steps, model_file=str(model_dir))
    return sc
