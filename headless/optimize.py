"""`scan2sim optimize`: NSGA-II (pymoo) over an oscillator network's parameters, each
evaluation a simulation run on the sweep's executors (local processes or Dask).

Objectives (body lengths, so that one reference point suits any body): forward speed
and static stability, maximised; optionally mechanical energy per body weight and
length, minimised. Constraints (pymoo's constraint domination: an infeasible solution
ranks after every feasible one): the largest joint-limit excursion and the body's share
of the ground contact, each below an allowed value; a run that fails or diverges is
infeasible by FAILED. Generation 0 holds the network at the space's defaults (the fitted
tripod for the default space), so the search starts from it.

DIR/checkpoints/gen_NNNN.pkl after every generation (the algorithm with its random
generator, and every evaluation so far), so `--resume` continues a killed run exactly."""

from __future__ import annotations

import json
import math
import pickle
import shutil
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import yaml
from scan2sim.progress import tqdm

from scan2sim.errors import UserError
from scan2sim.outputs import MARKER, check_output, writer_lock, written_by_scan2sim

from .executors import make_executor
from .optimize_space import Space, base_network, check_against, defaults, network_for
from .sweep import PRELOAD, write_csv

FAILED = 1e3
"""Constraint value of a run that failed or diverged."""
CHECKPOINT_FORMAT = 1
OUTPUTS = ("checkpoints", "runs", "solutions", "plots", "evaluations.csv", "history.csv", "pareto.csv",
           "summary.json")
SCORE_COLUMNS = {"speed": "speed_m_s", "stability": "stability_m", "energy": "energy_J"}


@dataclass
class Settings:
    model: str
    out: str
    generations: int = 10
    """Generations after the initial population (generation 0)."""
    population: int = 16
    duration: float = 0.5
    scene: str = "flat"
    engine: str | None = None
    units: str | None = None
    allow_outside_paths: bool = False
    timestep: float = 5e-4
    seed: int = 0
    executor: str | None = None
    workers: int | None = None
    keep_logs: bool = False
    progress: bool = True

    def check(self) -> None:
        if self.population < 4:
            raise UserError(f"--population {self.population} is too small for NSGA-II; give at least 4")
        if self.generations < 0:
            raise UserError(f"--generations {self.generations} is negative; give 0 or more")
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise UserError(f"--duration {self.duration} must be a positive number of simulated seconds")
        if not (math.isfinite(self.timestep) and self.timestep > 0):
            raise UserError(f"--timestep {self.timestep} must be a positive number of seconds")

    def fingerprint(self) -> dict:
        """What a resumed run must share with the run it continues."""
        d = asdict(self)
        for k in ("out", "generations", "executor", "workers", "keep_logs", "progress"):
            d.pop(k)
        return d


@dataclass
class Body:
    """What the parent reads once from the model for every evaluation."""

    model: object
    extent: float
    mass: float
    limits: dict[str, tuple[float, float]]


def _body(s: Settings) -> Body:
    from .source import open_source
    src = open_source(s.model, s.engine, s.units, allow_outside_paths=s.allow_outside_paths)
    try:
        model = src.model
    finally:
        src.close()
    if model is None:
        raise UserError(f"{s.model} could not be read as a Model, which the optimisation needs for its legs and "
                        "limits; convert it first with 'scan2sim convert'")
    limits = {d.name: (float(d.lower), float(d.upper)) for d in model.dofs if d.limited}
    return Body(model, model.extent(), model.total_mass(), limits)


def evaluate(job: dict) -> dict:
    """One evaluation in a worker: run, score, remove the log unless kept; never raises
    (a failure is a row with its message)."""
    from .config import run_config
    from .engines.base import DivergenceError
    from scan2sim.exporters.runlog import read_log
    from .objectives import scores
    from .runner import simulate
    out = Path(job["run"]["out"])
    # The run's own folder in DIR/runs: what a killed run left there (a finished log not yet
    # scored, a partial one) is this evaluation's, redone now.
    shutil.rmtree(out.parent, ignore_errors=True)
    out.parent.mkdir(parents=True)
    t0 = time.perf_counter()
    row = {"status": "finished", "message": ""}
    try:
        simulate(run_config(job["run"]))
        row.update(scores(read_log(out), job["limits"], driven=job["driven"]).to_dict())
        if not all(math.isfinite(row[k]) for k in ("speed", "stability", "energy")):
            row.update(status="error", message="an objective is not finite")
    except DivergenceError as e:
        row.update(status="diverged", message=str(e))
    except Exception as e:  # noqa: BLE001 - a failed evaluation is penalised, it must not stop the search
        row.update(status="error", message=f"{type(e).__name__}: {e}")
    row["wall_s"] = round(time.perf_counter() - t0, 3)
    if not job["keep_log"]:
        shutil.rmtree(out.parent, ignore_errors=True)
    return row


def _objectives(space: Space, row: dict, body: Body) -> tuple[np.ndarray, np.ndarray]:
    """pymoo's F (minimised) and G (≤ 0 feasible) for one evaluation."""
    ref = _reference(space, None)
    if row["status"] != "finished":
        return ref.copy(), np.full(2, FAILED)
    weight_length = body.mass * 9.81 * body.extent
    value = {"speed": -row["speed"] / body.extent, "stability": -row["stability"] / body.extent,
             "energy": row["energy"] / weight_length}
    f = np.array([value[o] for o in space.objectives])
    g = np.array([row["joint_limit_violation"] - space.constraints["joint_limit_violation"],
                  row["body_contact"] - space.constraints["body_contact"]])
    return f, g


def _reference(space: Space, energy: float | None) -> np.ndarray:
    ref = {"speed": -space.reference["speed"], "stability": -space.reference["stability"],
           "energy": space.reference.get("energy", energy if energy is not None else 0.0)}
    return np.array([ref[o] for o in space.objectives], dtype=float)


def hypervolume(f: np.ndarray, ref: np.ndarray) -> float:
    """Hypervolume (pymoo) of the points of `f` that dominate `ref`."""
    from pymoo.indicators.hv import HV
    f = np.asarray(f, float).reshape(-1, len(ref))
    f = f[(f < ref).all(1)]
    return float(HV(ref_point=ref)(f)) if len(f) else 0.0


def _front(f: np.ndarray) -> np.ndarray:
    from pymoo.util.nds.non_dominated_sorting import find_non_dominated
    return find_non_dominated(f) if len(f) else np.array([], dtype=int)


class _State:
    """Everything a checkpoint holds."""

    def __init__(self, algorithm, fingerprint: dict, space: dict):
        self.format = CHECKPOINT_FORMAT
        self.algorithm = algorithm
        self.fingerprint, self.space = fingerprint, space
        self.evaluations: list[dict] = []
        self.F: list[np.ndarray] = []
        self.G: list[np.ndarray] = []
        self.history: list[dict] = []
        self.energy_reference: float | None = None
        self.baseline = False
        """Whether evaluation 0 is the network at the space's defaults."""

    @property
    def generation(self) -> int:
        """The next generation to evaluate."""
        return len(self.history)


def _checkpoint(state: _State, out: Path) -> None:
    folder = out / "checkpoints"
    folder.mkdir(exist_ok=True)
    path = folder / f"gen_{state.generation - 1:04d}.pkl"
    tmp = path.with_suffix(".partial")
    with open(tmp, "wb") as f:
        pickle.dump(state, f)
    tmp.replace(path)


def _latest_checkpoint(out: Path) -> Path | None:
    found = sorted((out / "checkpoints").glob("gen_*.pkl"))
    return found[-1] if found else None


def _load(path: Path) -> _State:
    try:
        with open(path, "rb") as f:
            state = pickle.load(f)
    except Exception as e:  # noqa: BLE001 - any unreadable pickle gets the same sentence
        raise UserError(f"checkpoint {path} cannot be read ({type(e).__name__}); remove it to resume from the one "
                        "before, or start over with --force") from None
    if getattr(state, "format", None) != CHECKPOINT_FORMAT:
        raise UserError(f"checkpoint {path} was written by another version of scan2sim; start over with --force")
    return state


def _prepare_out(out: Path, resume: bool, force: bool, inputs) -> None:
    """The output policy (scan2sim.outputs) for a folder that is resumed in place: only
    a folder scan2sim made for an optimisation is continued or, with --force, started over."""
    if resume:
        if not written_by_scan2sim(out, "optimize") or _latest_checkpoint(out) is None:
            raise UserError(f"{out} holds no checkpoint of a scan2sim optimisation to resume; "
                            "run without --resume to start")
        return
    existing = [n for n in OUTPUTS if (out / n).exists()]
    if existing and not force and written_by_scan2sim(out, "optimize"):
        raise UserError(f"{out} already holds an optimisation ({', '.join(existing)}); pass --resume to continue it "
                        "or --force to start over")
    check_output(out, "optimize", inputs, force)
    for n in existing:
        p = out / n
        shutil.rmtree(p) if p.is_dir() else p.unlink()
    out.mkdir(parents=True, exist_ok=True)
    (out / MARKER).write_text(json.dumps({"kind": "optimize", "written_by": "scan2sim"}) + "\n")


def _new_state(s: Settings, space: Space, x0: np.ndarray | None) -> _State:
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.core.problem import Problem
    from pymoo.operators.sampling.lhs import sampling_lhs_unit
    from pymoo.termination.max_gen import MaximumGenerationTermination
    rng = np.random.default_rng(s.seed)
    lo, hi = space.lower, space.upper
    first = lo + (hi - lo) * sampling_lhs_unit(s.population, len(lo), random_state=rng)
    if x0 is not None:
        first[0] = x0
    problem = Problem(n_var=len(lo), n_obj=len(space.objectives), n_ieq_constr=2, xl=lo, xu=hi)
    algorithm = NSGA2(pop_size=s.population, sampling=first)
    algorithm.setup(problem, termination=MaximumGenerationTermination(s.generations + 1), seed=s.seed, verbose=False)
    state = _State(algorithm, s.fingerprint(), space.to_dict())
    state.baseline = x0 is not None
    return state


def _resumed_state(s: Settings, space: Space, out: Path) -> _State:
    from pymoo.termination.max_gen import MaximumGenerationTermination
    path = _latest_checkpoint(out)
    state = _load(path)
    if state.fingerprint != s.fingerprint() or state.space != space.to_dict():
        changed = sorted(k for k in state.fingerprint if state.fingerprint[k] != s.fingerprint().get(k))
        what = ", ".join(f"--{k.replace('_', '-')}" for k in changed) if changed else "the space"
        raise UserError(f"--resume: {what} differs from the run in {out}; resume with the same settings, or start "
                        "over with --force")
    state.algorithm.termination = MaximumGenerationTermination(s.generations + 1)
    return state


def _job(s: Settings, space: Space, body: Body, network: dict, out: Path, gen: int, k: int) -> dict:
    run = {"model": s.model, "out": str(out / "runs" / f"gen{gen:04d}_{k:03d}" / "run.h5"), "engine": s.engine,
           "units": s.units, "allow_outside_paths": s.allow_outside_paths, "duration": s.duration,
           "scene": {"kind": s.scene}, "physics": {"timestep": s.timestep},
           "controller": {"kind": "oscillators", "network": network}, "progress": False,
           # Evaluations fill every core already: a log writer process each would compete with them.
           "log_beside": False}
    return {"run": run, "limits": body.limits, "driven": list(dict.fromkeys(m["dof"] for m in network["muscles"])),
            "keep_log": s.keep_logs}


def _evaluate_generation(ex, s, space, body, X, state, out, bar) -> list[dict]:
    gen = state.generation
    rows: list[dict | None] = [None] * len(X)
    jobs, where = [], []
    for k, x in enumerate(X):
        try:
            net = network_for(space, x, body.model)
        except UserError as e:
            rows[k] = {"status": "error", "message": str(e), "wall_s": 0.0}
            continue
        jobs.append(_job(s, space, body, net, out, gen, k))
        where.append(k)
    for i, row in ex.run_all(evaluate, jobs):
        rows[where[i]] = row
        bar.update(1)
    bar.update(len(X) - len(jobs))
    return rows


def _row(gen: int, k: int, x: np.ndarray, row: dict, g: np.ndarray, space: Space) -> dict:
    out = {"generation": gen, "index": k, "status": row["status"], "feasible": int(bool((g <= 0).all()))}
    for key, col in (("speed", "speed_m_s"), ("stability", "stability_m"), ("energy", "energy_J"),
                     ("joint_limit_violation", "joint_limit_violation_rad"), ("body_contact", "body_contact_fraction")):
        out[col] = row.get(key, "")
    out["wall_s"] = row["wall_s"]
    out.update({p.name: float(v) for p, v in zip(space.parameters, x)})
    out["message"] = row["message"]
    return out


def _archive(state: _State) -> tuple[np.ndarray, np.ndarray]:
    """Objectives of every feasible evaluation so far, and their indices into evaluations."""
    feasible = [i for i, g in enumerate(state.G) if (g <= 0).all()]
    f = np.array([state.F[i] for i in feasible], dtype=float).reshape(len(feasible), len(state.F[0]))
    return f, np.array(feasible, dtype=int)


def optimize(s: Settings, space: Space, resume: bool = False, force: bool = False) -> dict:
    """Run (or continue) the optimisation; returns the summary also written to DIR/summary.json."""
    s.check()
    out = Path(s.out)
    body = _body(s)
    fitted = base_network(space, body.model)
    check_against(space, fitted)
    with writer_lock(out):
        _prepare_out(out, resume, force, [s.model])
        return _optimize(s, space, body, fitted, out, resume)


def _optimize(s: Settings, space: Space, body, fitted, out: Path, resume: bool) -> dict:
    state = _resumed_state(s, space, out) if resume else _new_state(s, space, defaults(space, fitted))
    from pymoo.core.evaluator import Evaluator
    from pymoo.problems.static import StaticProblem
    total = (s.generations + 1) * s.population
    ex = make_executor(s.executor, s.workers, preload=PRELOAD + ("scan2sim.headless.objectives",))
    try:
        with tqdm(total=total, initial=min(len(state.evaluations), total), unit="eval", disable=not s.progress,
                  desc=f"NSGA-II on {ex.describe}") as bar:
            while state.algorithm.has_next():
                t0 = time.perf_counter()
                pop = state.algorithm.ask()
                X = pop.get("X")
                gen = state.generation
                rows = _evaluate_generation(ex, s, space, body, X, state, out, bar)
                F, G = _scored(space, rows, body, state)
                Evaluator().eval(StaticProblem(state.algorithm.problem, F=F, G=G), pop)
                state.algorithm.tell(infills=pop)
                for k, (x, r, f, g) in enumerate(zip(X, rows, F, G)):
                    state.evaluations.append(_row(gen, k, x, r, g, space))
                    state.F.append(f)
                    state.G.append(g)
                wall = time.perf_counter() - t0
                state.history.append(_history_row(state, space, gen, len(X), wall))
                _checkpoint(state, out)
                write_csv(out / "evaluations.csv", state.evaluations)
                write_csv(out / "history.csv", state.history)
                h = state.history[-1]
                bar.set_postfix_str(f"gen {gen}/{s.generations}, {h['evaluations_per_s']:.2f} eval/s, "
                                    f"HV {h['hypervolume']:.4g}")
    finally:
        ex.close()
    return _finish(state, s, space, body, out)


def _scored(space: Space, rows: list[dict], body: Body, state: _State) -> tuple[np.ndarray, np.ndarray]:
    """F and G of a generation. Energy has no natural reference point: unless the space
    gives one it is 1.5 x the largest feasible energy of generation 0, kept from then on."""
    fg = [_objectives(space, r, body) for r in rows]
    F, G = np.array([f for f, _ in fg]), np.array([g for _, g in fg])
    if "energy" in space.objectives:
        e = space.objectives.index("energy")
        if state.generation == 0 and "energy" not in space.reference:
            ok = F[(G <= 0).all(1), e]
            state.energy_reference = float(1.5 * ok.max()) if len(ok) else 1.0
        if state.energy_reference is not None:
            F[[r["status"] != "finished" for r in rows], e] = state.energy_reference
    return F, G


def _history_row(state: _State, space: Space, gen: int, n: int, wall: float) -> dict:
    ref = _reference(space, state.energy_reference)
    f, idx = _archive(state)
    pop = state.algorithm.pop
    pf, pg = pop.get("F"), pop.get("G")
    feasible = (pg <= 0).all(1)
    best = [state.evaluations[i] for i in idx]
    return {"generation": gen, "hypervolume": hypervolume(f[_front(f)], ref) if len(f) else 0.0,
            "population_hypervolume": hypervolume(pf[feasible], ref),
            "evaluations": len(state.evaluations), "feasible": int(sum(r["feasible"] for r in
                                                                        state.evaluations[-n:])),
            "best_speed_m_s": max((r["speed_m_s"] for r in best), default=""),
            "best_stability_m": max((r["stability_m"] for r in best), default=""),
            "wall_s": round(wall, 3), "evaluations_per_s": round(n / max(wall, 1e-9), 3)}


def _finish(state: _State, s: Settings, space: Space, body: Body, out: Path) -> dict:
    f, idx = _archive(state)
    front = idx[_front(f)] if len(f) else np.array([], dtype=int)
    # One row per distinct solution, fastest first.
    seen, rows = set(), []
    for i in sorted(front.tolist(), key=lambda i: (-state.evaluations[i]["speed_m_s"], i)):
        key = tuple(state.F[i])
        if key not in seen:
            seen.add(key)
            rows.append(state.evaluations[i])
    solutions = out / "solutions"
    solutions.mkdir(exist_ok=True)
    pareto = []
    for n, r in enumerate(rows):
        x = np.array([r[p.name] for p in space.parameters])
        name = f"pareto_{n:03d}.yaml"
        _write_network(solutions / name, network_for(space, x, body.model), r)
        pareto.append({"solution": f"solutions/{name}", "generation": r["generation"], "index": r["index"],
                       **{SCORE_COLUMNS[o]: r[SCORE_COLUMNS[o]] for o in space.objectives},
                       **{p.name: r[p.name] for p in space.parameters}})
    keys = ["solution", "generation", "index", *(SCORE_COLUMNS[o] for o in space.objectives), *space.names]
    write_csv(out / "pareto.csv", pareto, keys)
    baseline = state.evaluations[0] if state.baseline else None
    chosen = {}
    for label, n in _chosen(rows, baseline).items():
        shutil.copyfile(solutions / f"pareto_{n:03d}.yaml", solutions / f"{label}.yaml")
        chosen[label] = {"solution": f"solutions/{label}.yaml", "speed_m_s": rows[n]["speed_m_s"],
                         "stability_m": rows[n]["stability_m"]}
    from .plots import plot_convergence, plot_pareto
    (out / "plots").mkdir(exist_ok=True)
    plot_pareto(out / "plots" / "pareto.png", state.evaluations, rows, baseline)
    plot_convergence(out / "plots" / "convergence.png", state.history)
    summary = {"model": s.model, "generations": state.generation - 1, "population": s.population,
               "evaluations": len(state.evaluations), "seed": s.seed, "objectives": list(space.objectives),
               "hypervolume": [h["hypervolume"] for h in state.history], "pareto_solutions": len(rows),
               "chosen": chosen,
               "baseline": None if baseline is None else {k: baseline[k] for k in
                                                         ("status", "speed_m_s", "stability_m", "energy_J")}}
    tmp = out / "summary.json.partial"
    tmp.write_text(json.dumps(summary, indent=2))
    tmp.replace(out / "summary.json")
    return summary


def _chosen(rows: list[dict], baseline: dict | None) -> dict[str, int]:
    """Pareto rows worth a file of their own: the fastest, the most stable, and the fastest
    at least as stable as the baseline (the search's starting network), which dominates it."""
    if not rows:
        return {}
    out = {label: max(range(len(rows)), key=lambda n: (rows[n][col], -n))
           for label, col in (("fastest", "speed_m_s"), ("most_stable", "stability_m"))}
    if baseline is not None and baseline["status"] == "finished":
        stable = [n for n, r in enumerate(rows) if r["stability_m"] >= baseline["stability_m"]]
        if stable:
            out["fastest_as_stable"] = max(stable, key=lambda n: (rows[n]["speed_m_s"], -n))
    return out


def _write_network(path: Path, network: dict, row: dict) -> None:
    head = (f"# scan2sim optimize: generation {row['generation']}, index {row['index']}; speed {row['speed_m_s']:.6g} "
            f"m/s, stability {row['stability_m']:.6g} m\n"
            "# replay: scan2sim simulate MODEL --oscillators THIS_FILE --duration T --out run.h5\n")
    tmp = path.with_suffix(".partial")
    tmp.write_text(head + yaml.safe_dump(network, sort_keys=False))
    tmp.replace(path)
