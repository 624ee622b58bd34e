"""Check a written file with the reference parsers. Blender's Python has no
simulators, so MuJoCo and PyBullet run in another Python (SCAN2SIM_SIM_PYTHON,
or the add-on preference); check_urdf and the scan2sim reader run directly."""

from __future__ import annotations

import os
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

from scan2sim.exporters.checks import model_problems
from scan2sim.exporters.formats import read_model

_SIM_SNIPPETS = {
    "mjcf": "import mujoco, sys; m = mujoco.MjModel.from_xml_path(sys.argv[1]); print(f'MuJoCo: {m.nbody - 1} bodies, {m.njnt} joints')",
    "sdf": "import pybullet as p, sys; c = p.connect(p.DIRECT); ids = p.loadSDF(sys.argv[1]); "
           "assert len(ids) == 1, ids; print(f'PyBullet: {p.getNumJoints(ids[0])} joints')",
    "urdf": "import pybullet as p, sys; c = p.connect(p.DIRECT); b = p.loadURDF(sys.argv[1], "
            "flags=p.URDF_USE_INERTIA_FROM_FILE); print(f'PyBullet: {p.getNumJoints(b)} joints')",
}


@dataclass
class Result:
    tool: str
    ok: bool | None
    """None: the tool is not available here (skipped)."""
    message: str


def sim_python() -> str | None:
    exe = os.environ.get("SCAN2SIM_SIM_PYTHON")
    if not exe:
        from ..properties.prefs import preference
        exe = preference("sim_python")
    return exe if exe and Path(exe).exists() else None


def _run(tool: str, cmd: list[str]) -> Result:
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    except (OSError, subprocess.TimeoutExpired) as e:
        return Result(tool, False, str(e))
    text = (r.stdout.strip() or r.stderr.strip()) if r.returncode == 0 else (r.stderr.strip() or r.stdout.strip())
    lines = text.splitlines()
    return Result(tool, r.returncode == 0, lines[-1] if lines else f"exit {r.returncode}")


def validate_file(path: Path, fmt: str) -> list[Result]:
    path = Path(path)
    out = []
    try:
        problems = model_problems(read_model(path, fmt))
        out.append(Result("scan2sim reader", not problems,
                          "reads back clean" if not problems else "; ".join(f"{w}: {m}" for w, m in problems[:3])))
    except Exception as e:  # a reader failure is a validation result, not a crash
        out.append(Result("scan2sim reader", False, str(e)))
    if fmt == "urdf":
        exe = shutil.which("check_urdf")
        out.append(_run("check_urdf", [exe, str(path)]) if exe else Result("check_urdf", None, "not installed"))
    if fmt in _SIM_SNIPPETS:
        py = sim_python()
        tool = "MuJoCo" if fmt == "mjcf" else "PyBullet"
        out.append(_run(tool, [py, "-c", _SIM_SNIPPETS[fmt], str(path)]) if py
                   else Result(tool, None, "set SCAN2SIM_SIM_PYTHON to a Python with mujoco/pybullet"))
    return out
