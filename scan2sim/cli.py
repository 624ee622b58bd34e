"""`scan2sim <verb>`: every command line entry point. Verbs live with their layer
(module.COMMANDS) and are imported only when used, so `--help` stays fast and a
verb whose optional dependencies are missing does not break the others."""

from __future__ import annotations

import argparse
import importlib
import re
import sys

from . import __version__
from .errors import UserError
from .processes import Terminated, acknowledge, install_handlers, interrupts_deferred

VERBS: dict[str, tuple[str, str]] = {
    "convert": ("scan2sim.exporters.cli", "convert a model between model.json, SDF, MJCF, URDF and OpenSim (.osim, read)"),
    "validate": ("scan2sim.exporters.cli", "check a model (tree, names, masses, inertia, limits, meshes)"),
    "sample": ("scan2sim.mesh_pipeline.cli", "write the embedded synthetic insect scan, labels and rig spec"),
    "mesh": ("scan2sim.mesh_pipeline.cli", "turn a scan or label volume into watertight part meshes"),
    "build": ("scan2sim.mesh_pipeline.cli", "rig part meshes into a model directory with SDF and MJCF"),
    "simulate": ("scan2sim.headless.cli", "simulate a model in PyBullet or MuJoCo and log to HDF5"),
    "analyze": ("scan2sim.headless.cli", "gait diagram, torques, forces and stability plots from a log"),
    "muscles": ("scan2sim.headless.moment_arms", "muscle lengths, moment arms and isometric moments over each DoF's range"),
    "sweep": ("scan2sim.headless.cli", "run a grid of simulations on local processes or Dask"),
    "optimize": ("scan2sim.headless.cli", "NSGA-II over an oscillator network, evaluations on local processes or Dask"),
    "render": ("scan2sim.headless.render", "render a log in Blender with force arrows and centre of mass"),
    "demo": ("scan2sim.demo", "run the whole chain on the embedded synthetic scan"),
    "addon": ("scan2sim.blender_addon.packaging.cli", "build the Blender extension zip"),
}


# The optional extra each verb's layer needs (pyproject.toml).
EXTRAS = {"sample": "mesh", "mesh": "mesh", "build": "mesh", "simulate": "sim", "analyze": "sim", "sweep": "sim",
          "render": "sim", "optimize": "sim", "demo": "mesh,sim"}


# Imported before a verb runs, with Ctrl-C held (processes.interrupts_deferred): their
# import-time guards would otherwise swallow it. convert and validate never mesh, so
# they skip trimesh's import (a second or more).
HEAVY = {verb: ("trimesh", "scipy.ndimage") for verb in ("sample", "mesh", "build", "simulate", "sweep", "demo")}
HEAVY["mesh"] += ("skimage.measure", "numba", "pymeshfix", "fast_simplification")


def _module_commands(verb: str):
    module_name = VERBS[verb][0]
    try:
        module = importlib.import_module(module_name)
    except ImportError as e:
        raise _missing(verb, e) from None
    if verb not in getattr(module, "COMMANDS", {}):
        raise UserError(f"'scan2sim {verb}' is not available in this version")
    return module.COMMANDS[verb]


def _missing(verb: str, e: ImportError) -> Exception:
    """The install line for a package of an optional extra that is not installed; our
    own modules failing to import is a bug, not a missing extra, and is raised as is."""
    if (e.name or "").split(".")[0] == "scan2sim":
        return e
    extra = EXTRAS.get(verb, "mesh,sim")
    return UserError(f"'scan2sim {verb}' needs {e.name or 'a package'}, which is not installed; "
                     f"install scan2sim[{extra}] (pip install 'scan2sim[{extra}]')")


class VerbParser(argparse.ArgumentParser):
    """A verb's parser: a bad option is one sentence (and exit 2), not a usage block."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        # argparse takes "-7.1e-05" for an option; a negative number in any notation is a value.
        self._negative_number_matcher = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|nan)$")

    def error(self, message: str):
        raise UserError(f"{message}; see '{self.prog} --help'")


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    install_handlers()
    if argv and argv[0] in VERBS:
        return _run_verb(argv[0], argv)
    try:
        parser = argparse.ArgumentParser(prog="scan2sim", description="From a microCT scan to a rigged, simulated, "
                                         "rendered body. Run 'scan2sim VERB --help' for a verb's options.")
        parser.add_argument("--version", action="version", version=f"scan2sim {__version__}")
        sub = parser.add_subparsers(dest="verb", metavar="VERB")
        for verb, (_, text) in VERBS.items():
            sub.add_parser(verb, help=text, add_help=False)
        parser.parse_args(argv)
        parser.print_help()
    except KeyboardInterrupt:
        acknowledge()
        print("scan2sim: interrupted", file=sys.stderr)
        return 130
    return 0 if not argv else 2


def _close_progress() -> None:
    """Close progress bars an error left open, so that the message below them starts a
    line of its own and no bar redraws after it."""
    try:
        from scan2sim.progress import tqdm
    except ImportError:
        return
    for bar in list(getattr(tqdm, "_instances", ())):
        bar.close()


def _run_verb(verb: str, argv: list[str]) -> int:
    try:
        with interrupts_deferred():
            add_arguments, run = _module_commands(verb)
        vp = VerbParser(prog=f"scan2sim {verb}", description=VERBS[verb][1])
        add_arguments(vp)
        args = vp.parse_args(argv[1:])
        try:
            with interrupts_deferred():
                for name in HEAVY.get(verb, ()):
                    importlib.import_module(name)
            return int(run(args) or 0)
        except ModuleNotFoundError as e:  # an extra's package, imported where the verb needs it
            raise _missing(verb, e) from None
    except UserError as e:
        _close_progress()
        print(f"scan2sim {verb}: error: {e}", file=sys.stderr)
        return 2
    except Terminated:
        acknowledge()
        _close_progress()
        print(f"scan2sim {verb}: terminated; nothing half-written was left", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        acknowledge()
        _close_progress()
        print(f"scan2sim {verb}: interrupted; nothing half-written was left", file=sys.stderr)
        return 130
    except MemoryError:
        _close_progress()
        print(f"scan2sim {verb}: error: out of memory; use a smaller input (crop or bin the scan)", file=sys.stderr)
        return 2
    except OSError as e:
        _close_progress()
        # The disk, not the input: full, read-only, or a permission.
        where = f" ({e.filename})" if e.filename else ""
        print(f"scan2sim {verb}: error: {e.strerror or e}{where}; free space or check permissions and retry",
              file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
