"""`scan2sim analyze`: a run log's gait diagram, duty factors, joint torques, ground
reaction forces, fictive path and static stability (headless/gait.py), and its scores
against labels or another run (headless/scores.py), as CSV/JSON tables and PNG figures."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from scan2sim.errors import UserError
from scan2sim.outputs import check_output, output_dir

from .afferents import afferent_rates, has_muscles
from .gait import fictive_path, gait, leg_forces, stability
from .legs import tarsal_links
from .scores import against_labels, between_engines, forward_turn, tracking
from scan2sim.exporters.runlog import RunLog, read_log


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
    followed = tracking(log)
    if followed is not None:
        summary["tracking_rms"] = followed["all"]
        summary["tracking_rms_per_dof"] = followed["per_dof"]
    if path is not None:
        summary["fictive_distance_m"] = float(path[-1, 0])
        summary["fictive_forward_speed_m_s"] = float(path[-1, 0] / max(t[-1] - t[0], 1e-12))
        summary["ball_rotation_end_rad"] = [float(v) for v in log.data["ball/rotation"][-1]]
        summary["ball_forward_turn_rad"] = forward_turn(log)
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
