"""The reference parsers every exported file must pass: libsdformat (a small
checker built here against Debian's libsdformat-dev), check_urdf (liburdfdom-tools),
MuJoCo's compiler and PyBullet's loaders."""

from __future__ import annotations

import os
import shutil
import subprocess
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

TOOLS = Path(__file__).parent / "tools"
BUILD = Path(__file__).parent / "_build"


def _missing(what: str):
    # On CI the tools are installed by .ci/run: a missing one is a failure, not a skip.
    if os.environ.get("CI"):
        pytest.fail(f"{what} is not installed; .ci/run must install it")
    pytest.skip(f"{what} is not installed")


@lru_cache(maxsize=1)
def _sdf_checker() -> Path | None:
    exe = BUILD / "sdf_check"
    src = TOOLS / "sdf_check.cc"
    if exe.exists() and exe.stat().st_mtime >= src.stat().st_mtime:
        return exe
    if not shutil.which("g++") or not shutil.which("pkg-config"):
        return None
    pkgs = subprocess.run(["pkg-config", "--list-all"], capture_output=True, text=True).stdout.split()
    names = sorted(p for p in pkgs if p.startswith("sdformat"))
    if not names:
        return None
    flags = subprocess.run(["pkg-config", "--cflags", "--libs", names[-1]], capture_output=True, text=True,
                           check=True).stdout.split()
    BUILD.mkdir(exist_ok=True)
    subprocess.run(["g++", "-O1", "-std=c++17", str(src), "-o", str(exe), *flags], check=True)
    return exe


def libsdformat_check(path: Path) -> str:
    """Load with libsdformat; fail the test on any error. Returns its summary line."""
    exe = _sdf_checker()
    if exe is None:
        _missing("libsdformat (Debian libsdformat-dev) or g++")
    r = subprocess.run([str(exe), str(path)], capture_output=True, text=True)
    assert r.returncode == 0, f"libsdformat rejects {path}:\n{r.stdout}{r.stderr}"
    assert "Error" not in r.stderr, f"libsdformat reports errors for {path}:\n{r.stderr}"
    return r.stdout.strip()


def check_urdf(path: Path) -> str:
    exe = shutil.which("check_urdf")
    if exe is None:
        _missing("check_urdf (Debian liburdfdom-tools)")
    r = subprocess.run([exe, str(path)], capture_output=True, text=True)
    assert r.returncode == 0, f"check_urdf rejects {path}:\n{r.stdout}{r.stderr}"
    return r.stdout


def mujoco_compile_and_step(path: Path, steps: int = 1000):
    """Compile with MuJoCo, step `steps` times; fail on NaN or any MuJoCo warning."""
    import mujoco
    model = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(model)
    for _ in range(steps):
        mujoco.mj_step(model, data)
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel)), f"{path}: NaN after {steps} steps"
    warnings = {mujoco.mjtWarning(i).name: int(w.number) for i, w in enumerate(data.warning) if w.number}
    assert not warnings, f"{path}: MuJoCo warnings {warnings}"
    return model, data


def mujoco_zero_pose_positions(path: Path) -> dict[str, np.ndarray]:
    import mujoco
    model = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return {model.body(i).name: data.xpos[i].copy() for i in range(1, model.nbody)}


def pybullet_load_and_step(path: Path, steps: int = 200):
    """Load an SDF or URDF in PyBullet (DIRECT), step it; return link world positions
    (link frames, not centres of mass) at the zero pose keyed by link name."""
    import pybullet as p
    client = p.connect(p.DIRECT)
    try:
        if str(path).endswith(".sdf"):
            ids = p.loadSDF(str(path), physicsClientId=client)
            assert len(ids) == 1, f"PyBullet loaded {len(ids)} bodies from {path}"
            body = ids[0]
        else:
            body = p.loadURDF(str(path), flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=client)
        positions = {p.getBodyInfo(body, physicsClientId=client)[0].decode():
                     np.array(p.getBasePositionAndOrientation(body, physicsClientId=client)[0])}
        # getBasePosition is the base's inertial frame; recover the link frame from dynamics info.
        info = p.getDynamicsInfo(body, -1, physicsClientId=client)
        base_pos, base_orn = p.getBasePositionAndOrientation(body, physicsClientId=client)
        inv_pos, inv_orn = p.invertTransform(info[3], info[4])
        frame_pos, _ = p.multiplyTransforms(base_pos, base_orn, inv_pos, inv_orn)
        positions[p.getBodyInfo(body, physicsClientId=client)[0].decode()] = np.array(frame_pos)
        for j in range(p.getNumJoints(body, physicsClientId=client)):
            name = p.getJointInfo(body, j, physicsClientId=client)[12].decode()
            state = p.getLinkState(body, j, computeForwardKinematics=True, physicsClientId=client)
            positions[name] = np.array(state[4])
        p.setGravity(0, 0, -9.81, physicsClientId=client)
        for _ in range(steps):
            p.stepSimulation(physicsClientId=client)
        for j in range(p.getNumJoints(body, physicsClientId=client)):
            pos = p.getLinkState(body, j, physicsClientId=client)[0]
            assert np.all(np.isfinite(pos)), f"{path}: NaN in PyBullet after {steps} steps"
        return positions
    finally:
        p.disconnect(client)
