"""`scan2sim muscles MODEL --out DIR`: for every muscle and every free DoF it crosses,
over that DoF's range with the others at their defaults: muscle-tendon length, moment
arm r = -dl/dq (OpenSim's sign), normalised fibre length and the maximum isometric
moment (rigid tendon, full activation); plus how much that moment changes for a 10 %
change of each Hill parameter.

Outputs: moment_arms.csv (muscle, coordinate, value, length_m, moment_arm_m; value in
rad or m), muscle_moments.csv (the same rows with normalised fibre length and moment),
sensitivity.csv, and one PNG per DoF."""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scan2sim.progress import tqdm

from scan2sim.errors import UserError
from scan2sim.outputs import check_output, output_dir
from scan2sim.exporters.model import Dof, Model, Muscle
from scan2sim.exporters.muscle_path import MusclePaths

from . import hill

SAMPLES = 41
STEP = {"hinge": 1e-6, "slide": 1e-7}
"""Central-difference steps for dl/dq, rad and m."""
CROSSES = 1e-7
"""m: a muscle crosses a DoF when its moment arm somewhere on the range exceeds this."""
UNLIMITED_RANGE = {"hinge": (-math.pi, math.pi), "slide": (-0.1, 0.1)}
SENSITIVITY = ("max_isometric_force", "optimal_fiber_length", "tendon_slack_length", "pennation_angle")


@dataclass
class Curve:
    """One muscle over one DoF's range."""

    muscle: str
    coordinate: str
    values: np.ndarray
    lengths: np.ndarray
    moment_arms: np.ndarray


def dof_range(d: Dof) -> tuple[float, float]:
    if d.limited and d.lower < d.upper:
        return d.lower, d.upper
    return UNLIMITED_RANGE[d.type]


def _poses(paths: MusclePaths, coordinate: Dof, values: dict[str, float]):
    """The pose at `values` and one step either side along `coordinate`."""
    h = STEP[coordinate.type]
    up, down = dict(values), dict(values)
    up[coordinate.name] += h
    down[coordinate.name] -= h
    return h, paths.pose(values), paths.pose(up), paths.pose(down)


def _arm(paths: MusclePaths, muscle: Muscle, h: float, here, up, down) -> tuple[float, float]:
    """(length, r = -dl/dq). Where a conditional point enters or leaves the path within
    the step, the difference is taken on the side that keeps the path's points."""
    s0, s_up, s_down = (paths.state(muscle, pose=p) for p in (here, up, down))
    if s_up.active == s0.active and s_down.active == s0.active:
        return s0.length, -(s_up.length - s_down.length) / (2 * h)
    if s_up.active == s0.active:
        return s0.length, -(s_up.length - s0.length) / h
    if s_down.active == s0.active:
        return s0.length, -(s0.length - s_down.length) / h
    return s0.length, -(s_up.length - s_down.length) / (2 * h)


def moment_arm(paths: MusclePaths, muscle: Muscle, coordinate: Dof, values: dict[str, float]) -> float:
    """r = -dl/dq at `values` (the other DoFs where `values` puts them, couplings followed)."""
    return _arm(paths, muscle, *_poses(paths, coordinate, values))[1]


def curves(model: Model, samples: int = SAMPLES, progress: bool = False) -> list[Curve]:
    """Every (muscle, DoF) pair whose moment arm is not zero over the DoF's range."""
    if not model.muscles:
        raise UserError(f"model {model.name!r} has no muscles; add some (or read an OpenSim model) first")
    paths = MusclePaths(model)
    defaults = {d.name: d.default for d in model.coordinates}
    out = []
    for d in tqdm(model.coordinates, desc="DoFs", unit="DoF", disable=not progress, leave=False):
        lo, hi = dof_range(d)
        qs = np.linspace(lo, hi, samples)
        lengths = np.empty((len(model.muscles), samples))
        arms = np.empty((len(model.muscles), samples))
        for k, q in enumerate(qs):
            poses = _poses(paths, d, {**defaults, d.name: float(q)})
            for i, mu in enumerate(model.muscles):
                lengths[i, k], arms[i, k] = _arm(paths, mu, *poses)
        for i, mu in enumerate(model.muscles):
            if np.abs(arms[i]).max() > CROSSES:
                out.append(Curve(mu.name, d.name, qs, lengths[i], arms[i]))
    order = {m.name: i for i, m in enumerate(model.muscles)}
    return sorted(out, key=lambda c: order[c.muscle])


def _moment(m: Muscle, c: Curve) -> np.ndarray:
    return c.moment_arms * hill.max_isometric_force_along_tendon(m, c.lengths)


def sensitivity(model: Model, table: list[Curve]) -> list[dict]:
    """Per pair and Hill parameter: the change (percent) of the peak |max isometric moment|
    over the range when that parameter grows by 10 %."""
    rows = []
    for c in table:
        m = next(x for x in model.muscles if x.name == c.muscle)
        base = float(np.abs(_moment(m, c)).max())
        for p in SENSITIVITY:
            value = getattr(m, p)
            changed = replace(m, **{p: value * 1.1 if value else 0.1 * m.pennation_angle})
            peak = float(np.abs(_moment(changed, c)).max())
            rows.append({"muscle": c.muscle, "coordinate": c.coordinate, "parameter": p,
                         "moment_change_percent": 100.0 * (peak - base) / base if base else 0.0})
    return rows


def write_tables(model: Model, out: str | Path, samples: int = SAMPLES, plots: bool = True,
                 progress: bool = False, force: bool = False, inputs=()) -> list[Curve]:
    """The tables and plots in the folder `out`, all or nothing (scan2sim.outputs)."""
    out = check_output(out, "muscle-tables", inputs, force)
    table = curves(model, samples, progress)
    with output_dir(out, "muscle-tables", inputs, force) as stage:
        with open(stage / "moment_arms.csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["muscle", "coordinate", "value", "length_m", "moment_arm_m"])
            for c in table:
                for q, length, r in zip(c.values, c.lengths, c.moment_arms):
                    w.writerow([c.muscle, c.coordinate, repr(float(q)), repr(float(length)), repr(float(r))])
        muscles = {m.name: m for m in model.muscles}
        with open(stage / "muscle_moments.csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["muscle", "coordinate", "value", "normalized_fiber_length", "max_isometric_moment"])
            for c in table:
                m = muscles[c.muscle]
                fiber, _ = hill.rigid_tendon_fiber(m, c.lengths)
                for q, lf, mom in zip(c.values, fiber / m.optimal_fiber_length, _moment(m, c)):
                    w.writerow([c.muscle, c.coordinate, repr(float(q)), repr(float(lf)), repr(float(mom))])
        with open(stage / "sensitivity.csv", "w", newline="") as f:
            rows = sensitivity(model, table)
            w = csv.DictWriter(f, fieldnames=["muscle", "coordinate", "parameter", "moment_change_percent"])
            w.writeheader()
            w.writerows(rows)
        if plots:
            _plots(model, table, stage)
    return table


def _plots(model: Model, table: list[Curve], stage: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    muscles = {m.name: m for m in model.muscles}
    for coordinate in dict.fromkeys(c.coordinate for c in table):
        rows = [c for c in table if c.coordinate == coordinate]
        hinge = model.dof(coordinate).type == "hinge"
        x_label = f"{coordinate} ({'deg' if hinge else 'm'})"
        scale = 180 / math.pi if hinge else 1.0
        fig, axes = plt.subplots(3, 1, figsize=(7, 9), sharex=True)
        for c in rows:
            m = muscles[c.muscle]
            fiber, _ = hill.rigid_tendon_fiber(m, c.lengths)
            axes[0].plot(c.values * scale, c.moment_arms * 1e3, label=c.muscle)
            axes[1].plot(c.values * scale, fiber / m.optimal_fiber_length)
            axes[2].plot(c.values * scale, _moment(m, c))
        axes[0].set_ylabel("moment arm (mm)")
        axes[1].set_ylabel("fibre length / optimal")
        axes[2].set_ylabel("max isometric moment (N m)" if hinge else "max isometric force (N)")
        axes[2].set_xlabel(x_label)
        axes[0].legend(fontsize=7, ncol=2)
        for ax in axes:
            ax.grid(alpha=0.3)
        fig.suptitle(f"{model.name}: muscles crossing {coordinate}")
        fig.tight_layout()
        fig.savefig(stage / f"moment_arms_{coordinate}.png", dpi=110)
        plt.close(fig)


def _args(p) -> None:
    p.add_argument("model", help="model.json (or its folder), .osim, .sdf, .xml (MJCF) or .urdf")
    p.add_argument("--out", required=True, help="folder for moment_arms.csv, muscle_moments.csv, sensitivity.csv "
                                                "and the plots")
    p.add_argument("--samples", type=int, default=SAMPLES, help=f"values per DoF range (default {SAMPLES})")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--force", action="store_true", help="replace tables already in --out")
    p.add_argument("--allow-outside-paths", action="store_true", help="allow mesh paths outside the model folder")


def _run(a) -> int:
    from scan2sim.exporters.checks import check_model
    from scan2sim.exporters.formats import read_model

    if a.samples < 2:
        raise UserError(f"--samples {a.samples}: give at least 2 values per range")
    check_output(a.out, "muscle-tables", [a.model], a.force)
    model = check_model(read_model(a.model, allow_outside_paths=a.allow_outside_paths), source=str(a.model))
    table = write_tables(model, a.out, a.samples, plots=not a.no_plots, progress=not a.no_progress, force=a.force,
                         inputs=[a.model])
    print(f"{a.out}/moment_arms.csv: {len(table)} muscle-DoF pairs, {len(model.muscles)} muscles, "
          f"{a.samples} values each")
    return 0


COMMANDS = {"muscles": (_args, _run)}
