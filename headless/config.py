"""A run described as a plain dict (from the command line or a sweep's YAML) and
turned into a RunConfig. Keys: model, out, engine, units, allow_outside_paths,
duration, untether, flush_interval, log_beside, scene {...}, physics {...}, controller {kind:
replay|oscillators|user|passive, ...}."""

from __future__ import annotations

import copy

from scan2sim.errors import UserError
from scan2sim.numbers import check_number

from .controllers.base import Passive
from .runner import RunConfig
from .scene import Physics, Scene

RUN_KEYS = {"model", "out", "engine", "units", "allow_outside_paths", "duration", "untether", "flush_interval",
            "scene", "physics", "controller", "progress", "force", "log_beside"}
# The controller settings that name files a run reads (its output may not replace them).
INPUT_KEYS = ("table", "network", "ref", "excitations")


def make_controller(spec: dict):
    spec = dict(spec or {"kind": "passive"})
    kind = spec.pop("kind", "passive")
    try:
        if kind == "replay":
            from .controllers.replay import Replay
            return Replay(spec.pop("table"), **spec)
        if kind == "oscillators":
            from .controllers.oscillators import Oscillators
            return Oscillators(spec.pop("network"), **spec)
        if kind == "muscles":
            from .controllers.muscles import HillMuscles
            return HillMuscles(spec.pop("excitations", None), **spec)
        if kind == "user":
            from .controllers.user import UserController
            return UserController(spec.pop("ref"), **spec)
    except (KeyError, TypeError) as e:
        raise UserError(f"controller {kind!r}: bad or missing setting ({e})") from None
    if kind == "passive":
        return Passive()
    raise UserError(f"unknown controller kind {kind!r}; use replay, oscillators, muscles, user or passive")


def run_config(spec: dict) -> RunConfig:
    spec = copy.deepcopy(spec)
    unknown = set(spec) - RUN_KEYS
    if unknown:
        raise UserError(f"unknown run settings {sorted(unknown)}; use {', '.join(sorted(RUN_KEYS))}")
    for key in ("model", "out"):
        if not spec.get(key):
            raise UserError(f"a run needs {key!r}")
    try:
        scene = Scene(**spec.pop("scene", {}))
        physics = Physics(**spec.pop("physics", {}))
    except TypeError as e:
        raise UserError(f"bad scene or physics setting ({e})") from None
    if spec.get("duration") is not None:
        spec["duration"] = check_number(spec["duration"], "duration", lo=0, hi=1e6, lo_open=True, unit="s")
    if "flush_interval" in spec:
        spec["flush_interval"] = check_number(spec["flush_interval"], "flush interval", lo=0, lo_open=True, unit="s")
    controller_spec = spec.pop("controller", None) or {}
    inputs = tuple(str(controller_spec[k]).split(":")[0] for k in INPUT_KEYS
                   if isinstance(controller_spec.get(k), str) and controller_spec[k] != "tripod")
    controller = make_controller(controller_spec or None)
    return RunConfig(controller=controller, scene=scene, physics=physics, inputs=inputs, **spec)


def set_dotted(spec: dict, key: str, value) -> None:
    """set_dotted(d, 'physics.erp', 0.2): sweep parameters address nested settings."""
    parts = key.split(".")
    node = spec
    for p in parts[:-1]:
        node = node.setdefault(p, {})
        if not isinstance(node, dict):
            raise UserError(f"sweep parameter {key!r}: {p!r} is not a group of settings")
    node[parts[-1]] = value
