"""Analysis of a run log: gait diagram (stance = tarsal contact force > 0), duty
factors, joint torques, ground reaction forces, the fictive path from the ball's
rotation, and static stability (signed distance from the centre of mass to the
support polygon of the stance legs). Tables as CSV/JSON, figures as PNG."""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scan2sim.errors import UserError
from scan2sim.outputs import check_output, output_dir

from .afferents import afferent_rates, has_muscles
from .legs import tarsal_links
from scan2sim.exporters.runlog import RunLog, read_log


@dataclass
class Gait:
    times: np.ndarray
    legs: list[str]
    stance: np.ndarray
    """(n_steps, n_legs) bool."""

    @property
    def duty_factors(self) -> dict[str, float]:
        return {leg: float(self.stance[:, k].mean()) for k, leg in enumerate(self.legs)}


def gait(log: RunLog) -> Gait:
    tarsi = tarsal_links(log.link_names)
    if not tarsi:
        raise UserError(f"{log.path}: no tarsal links found by name (like LFTarsus1); cannot tell legs apart")
    fn = np.linalg.norm(log.data["contacts/normal_force"], axis=2)
    legs = list(tarsi)
    stance = np.column_stack([(fn[:, [log.link_index(n) for n in tarsi[leg]]] > 0).any(1) for leg in legs])
    return Gait(log.times, legs, stance)


def leg_forces(log: RunLog) -> dict[str, np.ndarray]:
    """Leg -> (n_steps, 3) ground reaction force (normal + friction) on its tarsal links."""
    total = log.data["contacts/normal_force"] + log.data["contacts/friction_force"]
    return {leg: total[:, [log.link_index(n) for n in names]].sum(1) for leg, names in tarsal_links(log.link_names).items()}


def fictive_path(log: RunLog) -> np.ndarray | None:
    """(n_steps, 3): x, y, heading of the animal on the plane, integrated from the ball's
    angular velocity (a ball turning about -y carries the animal forward along +x)."""
    if "ball/angular_velocity" not in log.data:
        return None
    w = log.data["ball/angular_velocity"]
    r = float(log.attrs["ball"]["radius"])
    dt = np.diff(log.times, prepend=log.times[:1])
    forward, lateral, yaw_rate = -w[:, 1] * r, w[:, 0] * r, -w[:, 2]
    heading = np.cumsum(yaw_rate * dt)
    vx = forward * np.cos(heading) - lateral * np.sin(heading)
    vy = forward * np.sin(heading) + lateral * np.cos(heading)
    return np.column_stack([np.cumsum(vx * dt), np.cumsum(vy * dt), heading])


def _cross(a, b) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def _hull(points: np.ndarray) -> np.ndarray:
    """Convex hull, counter-clockwise (monotone chain)."""
    pts = sorted(map(tuple, points))
    if len(pts) <= 2:
        return np.asarray(pts)

    def half(seq):
        out = []
        for p in seq:
            while len(out) >= 2 and _cross(np.subtract(out[-1], out[-2]), np.subtract(p, out[-2])) <= 0:
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(reversed(pts))
    return np.asarray(lower[:-1] + upper[:-1])


def _segment_distance(p, a, b) -> float:
    ab = b - a
    t = np.clip(np.dot(p - a, ab) / max(np.dot(ab, ab), 1e-300), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + t * ab)))


def signed_distance(point: np.ndarray, polygon: np.ndarray) -> float:
    """Positive inside a convex polygon (distance to the nearest edge), negative outside."""
    if len(polygon) == 0:
        return float("nan")
    if len(polygon) == 1:
        return -float(np.linalg.norm(point - polygon[0]))
    edges = list(zip(polygon, np.roll(polygon, -1, axis=0)))
    d = min(_segment_distance(point, a, b) for a, b in edges)
    if len(polygon) < 3:
        return -d
    inside = all(_cross(b - a, point - a) >= 0 for a, b in edges)
    return d if inside else -d


def stability(log: RunLog, g: Gait) -> np.ndarray:
    """(n_steps,) signed distance (m) of the CoM's ground projection to the support polygon."""
    tarsi = tarsal_links(log.link_names)
    points = log.data["contacts/point"]
    com = log.data["com"][:, :2]
    out = np.full(len(log.times), np.nan)
    for i in range(len(log.times)):
        feet = []
        for k, leg in enumerate(g.legs):
            if g.stance[i, k]:
                p = points[i, [log.link_index(n) for n in tarsi[leg]], :2]
                p = p[np.isfinite(p).all(1)]
                if len(p):
                    feet.append(p.mean(0))
        if feet:
            out[i] = signed_distance(com[i], _hull(np.asarray(feet)))
    return out


def _write_csv(path: Path, header: list[str], columns: list[np.ndarray]):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for row in zip(*columns):
            w.writerow([f"{v:.9g}" if isinstance(v, float) else v for v in row])


def analyze(log_path: str | Path, out_dir: str | Path, plots: bool = True, labels: str | Path | None = None,
            fictrac: str | Path | None = None, compare: str | Path | None = None, force: bool = False) -> dict:
    """The tables and figures of one log in `out_dir`, all or nothing (docs/simulation.md);
    with `labels` (and `fictrac`) also labels_comparison.json, with `compare` (a second
    log of the same replay) also compare.json (headless/scores.py)."""
    if fictrac is not None and labels is None:
        raise UserError("--fictrac needs --labels (the stance labels of the same recording)")
    inputs = [log_path, labels, fictrac, compare]
    check_output(out_dir, "analysis", inputs, force)
    log = read_log(log_path)
    if log.n_steps == 0:
        raise UserError(f"{log_path} holds no complete step yet; nothing to analyse")
    with output_dir(out_dir, "analysis", inputs, force) as out:
        return _analyze(log, out, plots, labels, fictrac, compare)


def _analyze(log: RunLog, out: Path, plots: bool, labels, fictrac, compare) -> dict:
    t = log.times
    if has_muscles(log) and not tarsal_links(log.link_names):
        # A musculoskeletal model without insect legs: its muscles only.
        out.mkdir(parents=True, exist_ok=True)
        return _muscle_analysis(log, out, plots, {"log": str(log.path), "status": log.attrs.get("status"),
                                                  "engine": log.attrs.get("engine"), "steps": log.n_steps,
                                                  "duration_s": float(t[-1] - t[0])})
    g = gait(log)
    out.mkdir(parents=True, exist_ok=True)
    _write_csv(out / "gait.csv", ["time_s", *g.legs], [t, *[g.stance[:, k].astype(int) for k in range(len(g.legs))]])
    tau = log.data["joints/torque"]
    _write_csv(out / "torques.csv", ["time_s", *log.dof_names], [t, *tau.T])
    forces = leg_forces(log)
    grf_header, grf_cols = ["time_s"], [t]
    for leg, f in forces.items():
        grf_header += [f"{leg}_x", f"{leg}_y", f"{leg}_z"]
        grf_cols += list(f.T)
    total = sum(forces.values()) if forces else np.zeros((len(t), 3))
    grf_header += ["total_x", "total_y", "total_z"]
    grf_cols += list(np.asarray(total).T)
    _write_csv(out / "grf.csv", grf_header, grf_cols)
    stab = stability(log, g)
    _write_csv(out / "stability.csv", ["time_s", "signed_distance_m", "stance_legs"], [t, stab, g.stance.sum(1)])
    path = fictive_path(log)
    if path is not None:
        _write_csv(out / "fictive_path.csv", ["time_s", "x_m", "y_m", "heading_rad"], [t, *path.T])
    weight = float(log.attrs.get("total_mass", 0.0)) * 9.81
    all_contacts = log.data["contacts/normal_force"][:, :, 2].sum(1)
    summary = {
        "log": str(log.path), "status": log.attrs.get("status"), "engine": log.attrs.get("engine"),
        "steps": log.n_steps, "duration_s": float(t[-1] - t[0]),
        "duty_factors": g.duty_factors,
        "mean_vertical_contact_force_N": float(all_contacts.mean()),
        "body_weight_N": weight,
        "weight_fraction_carried": float(all_contacts.mean() / weight) if weight else None,
        # Welded DoFs (MuJoCo) have no torque: None.
        "joint_torque_rms_Nm": {n: (float(np.sqrt(np.mean(tau[:, k] ** 2))) if np.isfinite(tau[:, k]).all() else None)
                                for k, n in enumerate(log.dof_names)},
        "mean_static_stability_m": float(np.nanmean(stab)) if np.isfinite(stab).any() else None,
    }
    if path is not None:
        summary["fictive_distance_m"] = float(path[-1, 0])
        summary["fictive_forward_speed_m_s"] = float(path[-1, 0] / max(t[-1] - t[0], 1e-12))
        summary["ball_rotation_end_rad"] = [float(v) for v in log.data["ball/rotation"][-1]]
    from .scores import against_labels, between_engines
    scored = against_labels(log, labels, fictrac) if labels is not None else None
    other = between_engines(log, read_log(compare)) if compare is not None else None
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    if scored is not None:
        (out / "labels_comparison.json").write_text(json.dumps(scored, indent=2))
        summary["labels_comparison"] = scored
    if other is not None:
        (out / "compare.json").write_text(json.dumps(other, indent=2))
        summary["compare"] = other
    if plots:
        from .plots import plot_all, plot_compare, plot_labels
        plot_all(out, log, g, forces, stab, path)
        if scored is not None:
            plot_labels(out / "labels_comparison.png", scored)
        if other is not None:
            plot_compare(out / "compare.png", log, read_log(compare), other)
    if has_muscles(log):
        return _muscle_analysis(log, out, plots, summary)
    return summary


def _muscle_analysis(log, out: Path, plots: bool, summary: dict) -> dict:
    """afferents.csv (Ia, II, Ib per muscle per step, impulses/s) and afferents.png."""
    rates = afferent_rates(log)
    header, cols = ["time_s"], [log.times]
    for muscle, r in rates.items():
        for kind, values in r.items():
            header.append(f"{muscle}_{kind}")
            cols.append(values)
    _write_csv(out / "afferents.csv", header, cols)
    summary["muscles"] = list(rates)
    summary["afferent_mean_rates_imp_s"] = {m: {k: float(np.mean(v)) for k, v in r.items()} for m, r in rates.items()}
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    if plots:
        _plot_afferents(log, rates, out / "afferents.png")
    return summary


def _plot_afferents(log, rates: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(rates)
    fig, axes = plt.subplots(len(names), 1, figsize=(8, 2.6 * len(names)), sharex=True, squeeze=False)
    for ax, name in zip(axes[:, 0], names):
        for kind, values in rates[name].items():
            ax.plot(log.times, values, label=kind)
        ax.set_ylabel("impulses / s")
        ax.set_title(name, fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
