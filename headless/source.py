"""From the MODEL argument to the file an engine loads: the format decides the
engine unless one is given; a model directory (model.json), or a file in a
format the engine does not read, is exported into a temporary folder first."""

from __future__ import annotations

import copy
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from scan2sim.errors import UserError
from scan2sim.exporters import kept
from scan2sim.exporters.formats import format_of, read_model, write_model
from scan2sim.exporters.mjcf_read import UNNAMED_KEY
from scan2sim.exporters.model import Model, ModelError
from scan2sim.exporters.units import MM_G, SI, Units, units_named

ENGINES = ("pybullet", "mujoco")
NATIVE = {"pybullet": ("sdf", "urdf"), "mujoco": ("mjcf",)}
DEFAULT_ENGINE = {"sdf": "pybullet", "urdf": "pybullet", "mjcf": "mujoco", "json": "pybullet"}
"""Formats not named here (OpenSim) are converted for MuJoCo."""
SMALL_BODY = 0.02
"""Bodies smaller than this (m) are exported in mm-g for the engine (contact tolerances)."""


@dataclass
class ModelSource:
    path: Path
    """The file the engine loads."""
    fmt: str
    engine: str
    units: Units
    """Units the loaded file is written in."""
    model: Model | None
    """The SI Model when a reader for the format is available."""
    given: Path
    _tmp: tempfile.TemporaryDirectory | None = field(default=None, repr=False)

    @property
    def name(self) -> str:
        return self.model.name if self.model else self.path.stem

    def close(self):
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None


def _file_units(model: Model | None, given: Units | None) -> Units:
    if given is not None:
        return given
    if model is not None:
        u = model.meta.get("source_units") or model.meta.get("units")
        if isinstance(u, Units):
            return u
        if isinstance(u, str):
            return units_named(u)
    return SI


def _read(path: Path, units: Units | None, allow_outside: bool) -> Model | None:
    try:
        return read_model(path, units=units, allow_outside_paths=allow_outside)
    except ModuleNotFoundError as e:
        if e.name and e.name.startswith("scan2sim.exporters"):
            return None  # reader not available: the engine reads the file itself
        raise


def open_source(path: str | Path, engine: str | None = None, units: str | Units | None = None,
                allow_outside_paths: bool = False, strip_tether: bool = False) -> ModelSource:
    """`units`: the unit system of a foreign file that carries no scan2sim block (e.g.
    'mm-g' for NeuroMechFly's SDF). `strip_tether` removes the joint to the world
    (needs the Model), for free-standing runs of a tethered model."""
    given = Path(path)
    if not given.exists():
        raise UserError(f"model {given} does not exist; give an SDF, MJCF (.xml), URDF, OpenSim (.osim) or model "
                        "directory")
    if isinstance(units, str):
        try:
            units = units_named(units)
        except ValueError as e:
            raise UserError(str(e)) from None
    fmt = format_of(given)
    engine = engine or DEFAULT_ENGINE.get(fmt, "mujoco")
    if engine not in ENGINES:
        raise UserError(f"unknown engine {engine!r}; use one of {', '.join(ENGINES)}")
    try:
        model = _read(given, units, allow_outside_paths)
    except ModelError as e:
        raise ModelError(e.problems, source=f"cannot load model {given}") from None
    if engine == "pybullet" and model is not None and len(model.roots) > 1:
        raise UserError(f"{given} holds {len(model.roots)} top-level bodies "
                        f"({', '.join(r.name for r in model.roots[:4])}); the PyBullet engine runs one body: "
                        "use --engine mujoco")
    file_units = _file_units(model, units) if fmt != "json" else SI
    if fmt in NATIVE[engine] and not (strip_tether and model is not None and model.world_joint is not None):
        return ModelSource(given, fmt, engine, file_units, model, given)
    if model is None:
        raise UserError(f"{engine} cannot load {given} directly and the reader for {fmt.upper()} files is not "
                        "available in this scan2sim; convert it first with 'scan2sim convert'")
    if strip_tether and model.world_joint is not None:
        model = copy.deepcopy(model)
        model.joints = [j for j in model.joints if j.parent != "world"]
    if kept.KEY in model.meta or UNNAMED_KEY in model.meta:
        # A foreign file's floor, keyframes or sensors would clash with the scene the engine
        # builds, and the engine finds every body by its name.
        model = copy.copy(model)
        model.meta = {k: v for k, v in model.meta.items() if k not in (kept.KEY, UNNAMED_KEY)}
    out_fmt = NATIVE[engine][0]
    out_units = MM_G if model.extent() < SMALL_BODY else SI
    tmp = tempfile.TemporaryDirectory(prefix="scan2sim-sim-")
    target = Path(tmp.name) / f"{model.name}.{'xml' if out_fmt == 'mjcf' else out_fmt}"
    try:
        if out_fmt == "sdf" and model.world_joint is not None:
            # PyBullet loads a joint to the world only through a link named world.
            from scan2sim.exporters.sdf import write_sdf
            written = write_sdf(model, target, units=out_units, flavor="pybullet")
        else:
            written = write_model(model, target, fmt=out_fmt, units=out_units)
    except ModuleNotFoundError:
        tmp.cleanup()
        raise UserError(f"the {out_fmt.upper()} writer is not available in this scan2sim, so {engine} cannot "
                        f"run {given}; use --engine {DEFAULT_ENGINE.get(fmt, 'pybullet')}") from None
    except Exception:
        tmp.cleanup()
        raise
    return ModelSource(Path(written), out_fmt, engine, out_units, model, given, tmp)
