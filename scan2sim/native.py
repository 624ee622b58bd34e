"""C helpers built on first use with the system C compiler and cached per source,
Python and what they link against. A helper that cannot be built (no compiler, no
headers, SCAN2SIM_NATIVE=0) is reported as None once per process and remembered
on disk, so every caller keeps a Python path that gives the same results."""

from __future__ import annotations

import hashlib
import importlib.machinery
import importlib.util
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path


def enabled() -> bool:
    return os.environ.get("SCAN2SIM_NATIVE", "1") != "0"


def cache_dir() -> Path:
    root = os.environ.get("SCAN2SIM_CACHE") or os.path.join(os.environ.get("XDG_CACHE_HOME") or
                                                             os.path.expanduser("~/.cache"), "scan2sim")
    return Path(root) / "native"


def compiler() -> str:
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise OSError("no C compiler (cc) found")
    return cc


def compile_shared(source: Path, out: Path, flags: list[str], libs: list[str] = ()) -> Path:
    """`source` compiled to the shared library `out`, atomically: a half-built library
    never has the cached name, and two processes building at once both end with it."""
    if out.exists():
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out.parent) as tmp:
        part = Path(tmp) / out.name
        # No fused multiply-adds: helpers that stand in for Python arithmetic must round as it does.
        subprocess.run([compiler(), "-O2", "-ffp-contract=off", "-shared", "-fPIC", "-std=c11", *flags, str(source),
                        "-o", str(part),
                        *libs], check=True, capture_output=True, text=True)
        os.replace(part, out)
    return out


def _pkg_config(package: str, fallback_cflags: list[str], fallback_libs: list[str]) -> tuple[list[str], list[str]]:
    try:
        cflags = subprocess.run(["pkg-config", "--cflags", package], check=True, capture_output=True, text=True)
        libs = subprocess.run(["pkg-config", "--libs", package], check=True, capture_output=True, text=True)
        return cflags.stdout.split(), libs.stdout.split()
    except (OSError, subprocess.CalledProcessError):
        return fallback_cflags, fallback_libs


_modules: dict[str, object] = {}


def _built(source: Path, name: str, package: str | None, fallback_cflags, fallback_libs, force: bool):
    key = hashlib.sha256(source.read_bytes() + sys.version.encode() + sys.platform.encode()).hexdigest()[:16]
    out = cache_dir() / f"{name}-{key}{importlib.machinery.EXTENSION_SUFFIXES[0]}"
    failed = out.with_suffix(".failed")
    if force:
        failed.unlink(missing_ok=True)
    elif failed.exists():
        return None
    try:
        if not out.exists():
            cflags, libs = _pkg_config(package, list(fallback_cflags), list(fallback_libs)) if package else ([], [])
            compile_shared(source, out, ["-I", sysconfig.get_paths()["include"], *cflags], libs)
        spec = importlib.util.spec_from_file_location(name, out)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module
    except (OSError, ImportError, subprocess.CalledProcessError) as e:
        try:  # not again in every process: `python -m` of the helper's module retries
            failed.parent.mkdir(parents=True, exist_ok=True)
            failed.write_text(getattr(e, "stderr", None) or str(e))
        except OSError:
            pass
        raise


def extension(source: Path, name: str, package: str | None = None, fallback_cflags: list[str] = (),
              fallback_libs: list[str] = (), force: bool = False):
    """The CPython extension module `name` built from `source` (against pkg-config's
    `package`), or None where it cannot be built or loaded."""
    if name in _modules and not force:
        return _modules[name]
    module = None
    if enabled() or force:
        try:
            module = _built(source, name, package, fallback_cflags, fallback_libs, force)
        except (OSError, ImportError, subprocess.CalledProcessError):
            if force:
                raise
    _modules[name] = module
    return module
