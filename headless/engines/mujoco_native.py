"""The C step loop (mujoco_loop.c), built on first use with the system C compiler against
the headers of the installed MuJoCo, and cached per MuJoCo version and source. Without
a compiler (or with SCAN2SIM_NATIVE=0) the engine runs the same loop in Python.

    python -m scan2sim.headless.engines.mujoco_native    # build now, print where
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import mujoco

SOURCE = Path(__file__).with_name("mujoco_loop.c")
_loaded: dict[str, object] = {}


def cache_dir() -> Path:
    root = os.environ.get("SCAN2SIM_CACHE") or os.path.join(os.environ.get("XDG_CACHE_HOME") or
                                                             os.path.expanduser("~/.cache"), "scan2sim")
    return Path(root) / "native"


def _mujoco_dir() -> Path:
    return Path(mujoco.__file__).parent


def _library_path() -> Path:
    key = hashlib.sha256(SOURCE.read_bytes() + mujoco.__version__.encode() + sys.platform.encode()).hexdigest()[:16]
    return cache_dir() / f"mujoco_loop-{mujoco.__version__}-{key}.so"


def build() -> Path:
    """Compile the loop (atomically: a half-built library never has the cached name)."""
    out = _library_path()
    if out.exists():
        return out
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise OSError("no C compiler (cc) found")
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out.parent) as tmp:
        part = Path(tmp) / out.name
        subprocess.run([cc, "-O2", "-shared", "-fPIC", "-std=c11", "-I", str(_mujoco_dir() / "include"), str(SOURCE),
                        "-o", str(part)], check=True, capture_output=True, text=True)
        os.replace(part, out)
    return out


def step_loop():
    """The loaded C function (and mj_step's address to hand it), or None: Python loop."""
    if "loop" in _loaded:
        return _loaded["loop"]
    loop = None
    if os.environ.get("SCAN2SIM_NATIVE", "1") != "0":
        try:
            lib = ctypes.CDLL(str(build()))
            # The MuJoCo that Python loaded (same file: dlopen returns the loaded copy).
            mj = ctypes.CDLL(str(next(_mujoco_dir().glob("libmujoco.so*"))))
            fn = lib.scan2sim_plan
            P, I, D = ctypes.c_void_p, ctypes.c_int, ctypes.c_double
            fn.argtypes = [P, P, P, I, I, I, I, P, P, I, I, P, D, D, P, P, P, P, P, P, P]
            fn.restype = I
            loop = (fn, ctypes.cast(mj.mj_step, ctypes.c_void_p).value)
        except (OSError, subprocess.CalledProcessError, StopIteration, AttributeError):
            loop = None
    _loaded["loop"] = loop
    return loop


if __name__ == "__main__":
    print(build())
