"""The C loops (mujoco_loop.c: the planned step loop, the kinematics of recorded states,
the fork advice on an mjData's buffers), built on
first use with the system C compiler against the headers of the installed MuJoCo, and
cached per MuJoCo version and source. Without a compiler (or with SCAN2SIM_NATIVE=0)
the engine runs the same loops in Python.

    python -m scan2sim.headless.engines.mujoco_native    # build now, print where
"""

from __future__ import annotations

import ctypes
import hashlib
import subprocess
import sys
from pathlib import Path

import mujoco

from scan2sim import native

SOURCE = Path(__file__).with_name("mujoco_loop.c")
_loaded: dict[str, object] = {}


def _mujoco_dir() -> Path:
    return Path(mujoco.__file__).parent


def _library_path() -> Path:
    key = hashlib.sha256(SOURCE.read_bytes() + mujoco.__version__.encode() + sys.platform.encode()).hexdigest()[:16]
    return native.cache_dir() / f"mujoco_loop-{mujoco.__version__}-{key}.so"


def build() -> Path:
    """Compile the loop (atomically: a half-built library never has the cached name)."""
    return native.compile_shared(SOURCE, _library_path(), ["-I", str(_mujoco_dir() / "include")])


def _address(fn) -> int:
    return ctypes.cast(fn, ctypes.c_void_p).value


def _functions():
    if "fns" in _loaded:
        return _loaded["fns"]
    fns = None
    if native.enabled():
        try:
            lib = ctypes.CDLL(str(build()))
            # The MuJoCo that Python loaded (same file: dlopen returns the loaded copy).
            mj = ctypes.CDLL(str(next(_mujoco_dir().glob("libmujoco.so*"))))
            P, N, D = ctypes.c_void_p, ctypes.c_int, ctypes.c_double
            plan, kin = lib.scan2sim_plan, lib.scan2sim_kinematics
            plan.argtypes = [P, P, P, P, N, N, N, N, P, N, P, D, D, P, P, P, P, P, P, P, P, P, N, P]
            plan.restype = N
            kin.argtypes = [P, P, P, N, P, P, P, P, P, N, P]
            kin.restype = None
            advice = lib.scan2sim_fork_advice
            advice.argtypes = [P, N]
            advice.restype = ctypes.c_long
            step, kinematics = _address(mj.mj_step), _address(mj.mj_kinematics)
            fns = {"plan": (plan, step, kinematics), "kinematics": (kin, kinematics), "fork_advice": advice}
        except (OSError, subprocess.CalledProcessError, StopIteration, AttributeError):
            fns = None
    _loaded["fns"] = fns
    return fns


def step_loop():
    """The C step loop and the addresses of mj_step and mj_kinematics to hand it, or None:
    the Python loop runs."""
    fns = _functions()
    return fns["plan"] if fns else None


def kinematics_loop():
    """The C kinematics loop and mj_kinematics' address, or None."""
    fns = _functions()
    return fns["kinematics"] if fns else None


def fork_advice():
    """The C function that keeps an mjData's buffers out of a fork (and lets them back), or None."""
    fns = _functions()
    return fns["fork_advice"] if fns else None


if __name__ == "__main__":
    print(build())
