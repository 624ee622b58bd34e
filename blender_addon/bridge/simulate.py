"""`scan2sim simulate` from Blender: the rig is exported next to the log and the
simulation runs in a subprocess of the configured scan2sim Python (Blender's
Python has no MuJoCo or PyBullet). A reader thread collects its stderr, where
the runner's progress bar reports simulated seconds, so a modal timer can poll
`SimRun.progress` without blocking the UI; `replay_on` loads the finished log
back onto the rig."""

from __future__ import annotations

import re
import subprocess
import threading
from dataclasses import dataclass, field
from pathlib import Path

import bpy

from scan2sim.errors import UserError

from ..properties import props

from ..replay import animation as replay
from ..adapters.export import export_rig
from .external import python_command
from .validate import sim_python

PROGRESS = re.compile(r"([0-9.]+)/([0-9.]+) sim s")
MODEL_FILE = {"mujoco": ("model.xml", "mjcf"), "pybullet": ("model.sdf", "sdf")}


@dataclass
class SimSettings:
    out: Path
    """The log to write (run.h5); the model is exported beside it."""
    engine: str = "mujoco"
    duration: float = 0.1
    timestep: float = 5e-4
    scene: str = "flat"
    units: str = "mm-g"
    replay_table: str = ""
    extra: list[str] = field(default_factory=list)


@dataclass
class SimRun:
    """A running `scan2sim simulate`."""

    process: subprocess.Popen
    out: Path
    model_file: Path
    duration: float
    stderr: list[str] = field(default_factory=list)
    _reader: threading.Thread | None = None

    def _read(self) -> None:
        for chunk in iter(lambda: self.process.stderr.read(256), ""):
            self.stderr.append(chunk)

    @property
    def progress(self) -> float:
        """Fraction of the simulated time done, from the last progress bar update."""
        hits = PROGRESS.findall("".join(self.stderr[-8:]))
        if not hits:
            return 1.0 if self.process.poll() == 0 else 0.0
        n, total = (float(v) for v in hits[-1])
        return min(1.0, n / total) if total > 0 else 0.0

    def poll(self) -> int | None:
        return self.process.poll()

    def wait(self, timeout: float | None = None) -> int:
        rc = self.process.wait(timeout)
        if self._reader is not None:
            self._reader.join()
        return rc

    def cancel(self) -> None:
        if self.process.poll() is None:
            self.process.terminate()
            self.wait()

    def error(self) -> str:
        text = "".join(self.stderr).replace("\r", "\n")
        lines = [ln for ln in text.splitlines() if ln.strip() and not PROGRESS.search(ln)]
        return lines[-1] if lines else f"exit status {self.process.returncode}"

    def check(self) -> Path:
        """The log, once the run ended well; else one sentence on what went wrong."""
        rc = self.wait()
        if rc != 0:
            raise UserError(f"simulate failed: {self.error().removeprefix('scan2sim simulate: error: ')}")
        return self.out


def start(arm, settings: SimSettings) -> SimRun:
    """Export the rig beside settings.out and launch the simulation; returns at once."""
    py = sim_python()
    if py is None:
        raise UserError("simulate needs a Python with scan2sim, MuJoCo and PyBullet (pip install "
                        "'scan2sim[sim]'); set it as 'scan2sim Python' in the add-on's preferences "
                        "(or $SCAN2SIM_SIM_PYTHON)")
    if settings.engine not in MODEL_FILE:
        raise UserError(f"simulate: engine {settings.engine!r} is not one of {', '.join(MODEL_FILE)}")
    if not settings.duration > 0:
        raise UserError("simulate: the duration must be > 0 s")
    out = Path(bpy.path.abspath(str(settings.out)))
    if out.suffix != ".h5":
        raise UserError(f"simulate: the log {out} must end in .h5")
    name, fmt = MODEL_FILE[settings.engine]
    model_file = out.parent / f"{out.stem}_model" / name
    export_rig(arm, model_file, fmt, settings.units)
    cmd = python_command(py) + ["-m", "scan2sim.cli", "simulate", str(model_file), "--out", str(out),
                                "--engine", settings.engine, "--duration", repr(float(settings.duration)),
                                "--timestep", repr(float(settings.timestep)), "--scene", settings.scene]
    if settings.replay_table:
        cmd += ["--replay", bpy.path.abspath(settings.replay_table)]
    cmd += list(settings.extra)
    process = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                               cwd=str(out.parent))
    run = SimRun(process, out, model_file, settings.duration)
    run._reader = threading.Thread(target=run._read, daemon=True)
    run._reader.start()
    return run


def dof_links(arm) -> dict[str, str]:
    """DoF name -> link name of a rig (the torque colouring's map)."""
    return {d.name: props.link_name(b) for b in arm.data.bones for d in b.scan2sim.dofs if d.name}


def replay_on(context, arm, path, fps: float = 30.0, speed: float = 1.0) -> replay.Replay:
    """Keyframe the rig from a run log with overlays; the scene's timeline then scrubs the run."""
    if arm is None or arm.type != "ARMATURE":
        raise UserError("load log: select the rig (an armature) the log was simulated with")
    return replay.load_log(context.scene, str(bpy.path.abspath(str(path))), arm,
                           replay.ReplayOptions(fps=fps, speed=speed), dof_links=dof_links(arm))
