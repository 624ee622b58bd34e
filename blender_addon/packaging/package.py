"""Build the Blender extension zip: blender_manifest.toml, a small top-level
__init__.py (also a legacy add-on: bl_info, wheels unpacked on first enable),
and wheels for scan2sim and its dependencies on Linux, Windows and macOS.
Blender ships numpy, so numpy is not bundled; nothing is pip-installed at run time.
No bpy needed: this runs from `scan2sim addon build`."""

from __future__ import annotations

import base64
import hashlib
import importlib.util
import io
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

from scan2sim import __version__
from scan2sim.errors import UserError
from scan2sim.outputs import check_output, file_mark, output_file

FOLDER = "scan2sim_addon"
"""Top folder in the zip; not `scan2sim`, which a legacy install would make shadow the package."""

DEPENDENCIES = ["lxml==6.2.1", "trimesh==5.2.4", "jsonschema==4.26.0", "jsonschema-specifications==2025.9.1",
                "referencing==0.37.0", "rpds-py==2026.9.1", "attrs==26.1.0", "typing-extensions==4.16.0",
                "pyyaml==6.0.3", "tqdm==4.70.1", "h5py==3.16.0"]
"""Versions tested with bpy 4.2 and 5.0 (Python 3.11, numpy 1.26) and bpy 5.2 (Python 3.13, numpy 2). h5py
reads run logs for "Load log". scipy and scikit-image (the mesh pipeline's) are not bundled: auto-rig and
scan import run in the configured scan2sim Python instead (external.py)."""

PYTHONS = ("3.11", "3.13")
"""Blender's Pythons: 4.2 LTS to 5.0 run 3.11, 5.1 and later (5.2 LTS) 3.13. One zip holds the compiled
wheels of both; Blender installs those of its own Python."""

PLATFORMS = {
    "linux-x64": ["manylinux_2_28_x86_64", "manylinux_2_17_x86_64", "manylinux2014_x86_64"],
    "windows-x64": ["win_amd64"],
    "macos-arm64": ["macosx_11_0_arm64", "macosx_10_9_universal2", "macosx_10_13_universal2"],
    "macos-x64": ["macosx_10_13_x86_64", "macosx_10_9_x86_64", "macosx_10_12_x86_64", "macosx_10_9_universal2",
                  "macosx_10_13_universal2"],
}
PACKAGES = ["scan2sim", "scan2sim.exporters", "scan2sim.mesh_pipeline", "scan2sim.headless", "scan2sim.blender_addon"]

MANIFEST = '''schema_version = "1.0.0"
id = "scan2sim"
version = "{version}"
name = "scan2sim"
tagline = "Rig, check and export animal models for physics engines"
maintainer = "scan2sim developers"
type = "add-on"
website = "https://github.com/scan2sim/scan2sim"
tags = ["Rigging", "Import-Export", "Physics"]
blender_version_min = "4.2.0"
license = ["SPDX:Apache-2.0"]
platforms = [{platforms}]
wheels = [
{wheels}
]

[permissions]
files = "Import and export models and meshes"
'''

INIT = '''"""scan2sim add-on entry point (extension or legacy add-on)."""

bl_info = {{
    "name": "scan2sim",
    "author": "scan2sim developers",
    "version": ({v0}, {v1}, {v2}),
    "blender": (4, 2, 0),
    "location": "3D View > Sidebar > scan2sim",
    "description": "Rig, check and export animal models for physics engines",
    "category": "Rigging",
}}


def _legacy_vendor():
    """A legacy install has its wheels unpacked here (extensions install them instead)."""
    import os
    import sys
    import sysconfig
    import zipfile
    here = os.path.dirname(os.path.abspath(__file__))
    wheels = os.path.join(here, "wheels")
    if not os.path.isdir(wheels) or __name__.startswith("bl_ext."):
        return
    vendor = os.path.join(here, "_vendor")
    stamp = os.path.join(vendor, ".complete")
    if not os.path.exists(stamp):
        plat = sysconfig.get_platform().replace("-", "_").replace(".", "_")
        arch = plat.rsplit("_", 1)[-1] if not plat.startswith("linux") else plat.split("_", 1)[1]
        family = "win" if plat.startswith("win") else "macosx" if plat.startswith("macosx") else "linux"
        cp = "cp%d%d" % sys.version_info[:2]
        for name in sorted(os.listdir(wheels)):
            py_tag, abi_tag, tag = name[:-4].split("-")[-3:]
            ok = tag == "any" or (family in tag or (family == "linux" and "manylinux" in tag)) and (
                tag.endswith(arch) or tag.endswith("universal2") or (family == "win" and tag == "win_amd64"))
            ok = ok and (abi_tag in ("none", "abi3") or abi_tag == cp)
            if ok:
                with zipfile.ZipFile(os.path.join(wheels, name)) as z:
                    z.extractall(vendor)
        open(stamp, "w").close()
    if vendor not in sys.path:
        sys.path.insert(0, vendor)


def register():
    _legacy_vendor()
    from scan2sim.blender_addon import addon
    addon.register(__name__)


def unregister():
    from scan2sim.blender_addon import addon
    addon.unregister()
'''


def _package_dirs() -> dict[str, Path]:
    out = {}
    for name in PACKAGES:
        spec = importlib.util.find_spec(name)
        if spec is None or not spec.submodule_search_locations:
            raise UserError(f"cannot find the {name} package to bundle; install scan2sim (pip install -e .)")
        out[name] = Path(list(spec.submodule_search_locations)[0])
    return out


def _record_line(arcname: str, data: bytes) -> str:
    digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
    return f"{arcname},sha256={digest},{len(data)}"


def build_scan2sim_wheel(out_dir: Path) -> Path:
    """A py3-none-any wheel of the installed scan2sim sources (the folders of every layer)."""
    name = f"scan2sim-{__version__}-py3-none-any.whl"
    path = Path(out_dir) / name
    dist = f"scan2sim-{__version__}.dist-info"
    records = []
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        def add(arcname: str, data: bytes):
            info = zipfile.ZipInfo(arcname, date_time=(2024, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            z.writestr(info, data)
            records.append(_record_line(arcname, data))

        for pkg, folder in sorted(_package_dirs().items()):
            base = pkg.replace(".", "/")
            for f in sorted(folder.iterdir()):
                if f.is_file() and f.suffix in (".py", ".json"):
                    add(f"{base}/{f.name}", f.read_bytes())
            for sub in sorted(p for p in folder.iterdir() if p.is_dir() and (p / "__init__.py").exists()
                              and f"{pkg}.{p.name}" not in PACKAGES):
                for f in sorted(sub.rglob("*")):
                    if f.is_file() and f.suffix in (".py", ".json") and "__pycache__" not in f.parts:
                        add(f"{base}/{f.relative_to(folder).as_posix()}", f.read_bytes())
        add(f"{dist}/METADATA", (f"Metadata-Version: 2.1\nName: scan2sim\nVersion: {__version__}\n"
                                 "Requires-Python: >=3.11\n").encode())
        add(f"{dist}/WHEEL", b"Wheel-Version: 1.0\nGenerator: scan2sim.blender_addon.packaging.package\n"
                             b"Root-Is-Purelib: true\nTag: py3-none-any\n")
        record = "\n".join(records + [f"{dist}/RECORD,,"]) + "\n"
        z.writestr(zipfile.ZipInfo(f"{dist}/RECORD", date_time=(2024, 1, 1, 0, 0, 0)), record)
    return path


def _pip_download(cache: Path, platform_tags: list[str] | None, python: str) -> None:
    cmd = [sys.executable, "-m", "pip", "download", "--quiet", "--no-deps", "--only-binary=:all:",
           "--python-version", python, "--implementation", "cp", "-d", str(cache)]
    if platform_tags:
        for tag in platform_tags:
            cmd += ["--platform", tag]
    r = subprocess.run(cmd + DEPENDENCIES, capture_output=True, text=True)
    if r.returncode != 0:
        raise UserError(f"pip download failed for {platform_tags or 'this platform'}: "
                        f"{(r.stderr.strip().splitlines() or ['no output'])[-1]}; "
                        f"put the wheels in {cache} or pass --offline with a filled cache")


def _wheel_platform(name: str) -> str:
    return name[:-4].split("-")[-1]


def _blender_platforms(tag: str) -> set[str]:
    if tag == "any":
        return set(PLATFORMS)
    return {bp for bp, tags in PLATFORMS.items() if any(t in tag.split(".") for t in tags)}


def wheel_runs_on(name: str, python: str) -> bool:
    """Whether the wheel file `name` installs on CPython `python` ("3.13")."""
    py_tag, abi_tag = name[:-4].split("-")[-3:-1]
    tags = py_tag.split(".")
    cp = "cp" + python.replace(".", "")
    if abi_tag == "none":
        return "py3" in tags or cp in tags
    if abi_tag == "abi3":
        return any(t.startswith("cp3") and int(t[3:]) <= int(cp[3:]) for t in tags)
    return abi_tag == cp


def collect_wheels(cache: Path, platforms: list[str], offline: bool) -> dict[str, list[Path]]:
    """Wheels per Blender platform from `cache` (for each of PYTHONS), downloading the
    missing ones unless offline."""
    cache.mkdir(parents=True, exist_ok=True)
    out = {}
    for bp in platforms:
        chosen_all: list[Path] = []
        for python in PYTHONS:
            def have():
                chosen = []
                for dep in DEPENDENCIES:
                    dist, version = dep.split("==")
                    stem = dist.replace("-", "_").lower() + "-" + version + "-"
                    hits = sorted(p for p in cache.glob("*.whl") if p.name.lower().startswith(stem)
                                  and bp in _blender_platforms(_wheel_platform(p.name))
                                  and wheel_runs_on(p.name, python))
                    if not hits:
                        return None, dep
                    chosen.append(hits[0])
                return chosen, None

            chosen, missing = have()
            if chosen is None and not offline:
                _pip_download(cache, PLATFORMS[bp], python)
                chosen, missing = have()
            if chosen is None:
                raise UserError(f"no wheel of {missing} for {bp} and Python {python} in {cache}; run without "
                                "--offline (needs PyPI) or leave out that platform with --platform")
            chosen_all += [w for w in chosen if w not in chosen_all]
        out[bp] = chosen_all
    return out


def build_extension(out_dir: str | Path, cache: str | Path, platforms: list[str] | None = None,
                    offline: bool = False, force: bool = False) -> Path:
    """Write scan2sim-VERSION.zip into out_dir; returns its path. All or nothing."""
    platforms = platforms or list(PLATFORMS)
    unknown = [p for p in platforms if p not in PLATFORMS]
    if unknown:
        raise UserError(f"unknown platform(s) {', '.join(unknown)}; use {', '.join(PLATFORMS)}")
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise UserError(f"--out {out_dir} is a file; give the folder for the zip")
    target = check_output(out_dir / f"scan2sim-{__version__}.zip", "addon-zip", force=force)
    wheels = collect_wheels(Path(cache), platforms, offline)
    with tempfile.TemporaryDirectory(prefix="scan2sim_wheel_") as tmpdir:
        return _write_zip(target, platforms, wheels, build_scan2sim_wheel(Path(tmpdir)), force)


def _write_zip(target: Path, platforms: list[str], wheels: dict, own: Path, force: bool) -> Path:
    files = sorted({w for ws in wheels.values() for w in ws} | {own}, key=lambda p: p.name)
    major, minor, patch = (__version__.split(".") + ["0", "0"])[:3]
    manifest = MANIFEST.format(version=__version__, platforms=", ".join(f'"{p}"' for p in platforms),
                               wheels=",\n".join(f'  "./wheels/{w.name}"' for w in files))
    with output_file(target, "addon-zip", force=force) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        z.comment = file_mark("addon-zip").encode()
        z.writestr(f"{FOLDER}/blender_manifest.toml", manifest)
        z.writestr(f"{FOLDER}/__init__.py", INIT.format(v0=int(major), v1=int(minor), v2=int(patch)))
        for w in files:
            z.write(w, f"{FOLDER}/wheels/{w.name}", compress_type=zipfile.ZIP_STORED)
    return target


def zip_listing(path: Path) -> list[str]:
    with zipfile.ZipFile(path) as z:
        return z.namelist()


def manifest_text(path: Path) -> str:
    with zipfile.ZipFile(path) as z:
        return io.TextIOWrapper(z.open(f"{FOLDER}/blender_manifest.toml"), encoding="utf-8").read()
