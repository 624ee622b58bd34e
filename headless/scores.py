"""Scores of a run against the animal's own data, and of one engine against another.

* Stance against hand labels (`time_s,LF,LM,LH,RF,RM,RH`, 0/1, any rate): the simulated
  stance (a tarsal link in contact) taken at each label's time (the nearest step), and
  per leg the fraction of label frames where the two agree. The NeuroMechFly paper's
  variant pads the labels by one frame: a frame also agrees when the simulated state
  equals the label of the frame before or after it.
* Forward ball velocity against FicTrac's output file (`.dat`, comma separated,
  column 20 the integrated forward motion in rad, column 22 the timestamp in ms; its
  first frame is the replay's t = 0): FicTrac's forward rotation rate and the
  simulated −ω_y, the simulated one taken at FicTrac's frame times, both median-filtered
  over 0.1 s, and their Spearman rank correlation. Ranks ignore units and scale.
* Two logs of one replay (`--compare`): stance agreement per leg on the first log's
  steps, the ratio of mean vertical contact forces (second / first, all legs and per
  leg), both peaks of the summed contact force, both replays' tracking RMS and the
  Spearman correlation of the two ball velocities (median-filtered over 0.1 s)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
from scipy.ndimage import median_filter
from scipy.stats import spearmanr

from scan2sim.errors import UserError

from .gait import gait, leg_forces
from .legs import LEGS
from scan2sim.exporters.runlog import RunLog

MEDIAN_WINDOW_S = 0.1
"""Median filter of the velocities before their rank correlation (as in the NeuroMechFly paper)."""
FICTRAC_FORWARD, FICTRAC_TIME = 19, 21
"""0-based columns of FicTrac's .dat: integrated forward motion (rad), timestamp (ms)."""


def tracking(log: RunLog) -> dict | None:
    """How closely a replay's joints followed the recorded angles (rad; m for slides): the
    RMS over the run of each replayed DoF's angle against the recorded angle at the same
    time, and over all of them ("all"). None for a run with no recorded target. A row
    logs the state after a step beside the target that step started from, so the target
    for the state in row i is the one logged in row i + 1."""
    names = (log.attrs.get("controller") or {}).get("dofs")
    if "controller/target_position" not in log.data or not names or log.n_steps < 2:
        return None
    q = np.column_stack([log.joint(n) for n in names])[:-1]
    squared = np.mean((q - log.data["controller/target_position"][1:len(q) + 1]) ** 2, axis=0)
    return {"all": float(np.sqrt(squared.mean())), "per_dof": {n: float(v) for n, v in zip(names, np.sqrt(squared))}}


def read_labels(path: str | Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(times, leg -> 0/1 stance) from a `time_s,LF,...` CSV."""
    path = Path(path)
    if not path.exists():
        raise UserError(f"labels file {path} does not exist; give a CSV with columns time_s,LF,LM,LH,RF,RM,RH")
    with open(path, newline="") as f:
        rows = [r for r in csv.reader(f) if r]
    if len(rows) < 2 or rows[0][0].strip() != "time_s":
        raise UserError(f"{path}: the first row must be the header time_s,LF,LM,LH,RF,RM,RH")
    header = [h.strip() for h in rows[0]]
    unknown = [h for h in header[1:] if h not in LEGS]
    if unknown:
        raise UserError(f"{path}: column {unknown[0]!r} is not a leg; name the columns {', '.join(LEGS)}")
    try:
        values = np.array([[float(v) for v in r] for r in rows[1:]])
    except ValueError as e:
        raise UserError(f"{path}: a cell is not a number ({e}); stance cells must be 0 or 1") from None
    if values.shape[1] != len(header):
        raise UserError(f"{path}: rows have {values.shape[1]} cells but the header names {len(header)} columns")
    bad = ~np.isin(values[:, 1:], (0.0, 1.0))
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise UserError(f"{path}: data row {r + 1}, column {header[c + 1]} is {values[r, c + 1]:g}; stance is 0 or 1")
    if np.any(np.diff(values[:, 0]) <= 0):
        raise UserError(f"{path}: the time_s column must increase strictly from row to row")
    return values[:, 0], {h: values[:, k + 1].astype(bool) for k, h in enumerate(header[1:])}


def read_fictrac(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(times from the first frame in s, forward rotation rate in rad/s) from a FicTrac .dat."""
    path = Path(path)
    if not path.exists():
        raise UserError(f"FicTrac file {path} does not exist; give FicTrac's .dat output")
    try:
        data = np.loadtxt(path, delimiter=",", ndmin=2)
    except ValueError as e:
        raise UserError(f"{path} is not a FicTrac .dat file ({e}); it needs comma-separated numeric rows") from None
    if data.shape[1] <= FICTRAC_TIME or len(data) < 3:
        raise UserError(f"{path}: FicTrac's .dat has at least {FICTRAC_TIME + 1} columns and a few frames; "
                        f"this one has {data.shape[1]} columns and {len(data)} rows")
    t = (data[:, FICTRAC_TIME] - data[0, FICTRAC_TIME]) / 1e3
    if np.any(np.diff(t) <= 0):
        raise UserError(f"{path}: the timestamps (column {FICTRAC_TIME + 1}) must increase from frame to frame")
    return t, np.gradient(data[:, FICTRAC_FORWARD], t)


def _nearest(times: np.ndarray, at: np.ndarray) -> np.ndarray:
    i = np.clip(np.searchsorted(times, at), 1, len(times) - 1)
    return np.where(np.abs(at - times[i - 1]) <= np.abs(times[i] - at), i - 1, i)


def stance_agreement(simulated: np.ndarray, labelled: np.ndarray, pad: int = 0) -> float:
    """Fraction of frames where the simulated stance (bool) equals the label, or with `pad`
    the label of a frame within `pad` frames."""
    sim, lab = np.asarray(simulated, bool), np.asarray(labelled, bool)
    ok = sim == lab
    for k in range(1, pad + 1):
        ok[k:] |= sim[k:] == lab[:-k]
        ok[:-k] |= sim[:-k] == lab[k:]
    return float(ok.mean())


def _window(times: np.ndarray) -> int:
    dt = float(np.median(np.diff(times))) if len(times) > 1 else MEDIAN_WINDOW_S
    return max(1, int(round(MEDIAN_WINDOW_S / dt)) | 1)


def rank_correlation(a: np.ndarray, b: np.ndarray, times: np.ndarray) -> float | None:
    """Spearman ρ of two series on `times`, each median-filtered over MEDIAN_WINDOW_S."""
    w = _window(times)
    fa, fb = median_filter(np.asarray(a, float), w, mode="nearest"), median_filter(np.asarray(b, float), w,
                                                                                   mode="nearest")
    if np.ptp(fa) == 0 or np.ptp(fb) == 0:
        return None
    return float(spearmanr(fa, fb)[0])


def forward_velocity(log: RunLog) -> np.ndarray | None:
    """The ball's forward rotation rate −ω_y (rad/s) per step: the animal walking forward."""
    if "ball/angular_velocity" not in log.data:
        return None
    return -log.data["ball/angular_velocity"][:, 1]


def forward_turn(log: RunLog) -> float | None:
    """How far the ball turned forward over the run (rad): −ω_y integrated over the steps.
    The hinge angles in `ball/rotation` are Euler angles of three nested hinges and say
    this only while the ball turns about y alone."""
    v = forward_velocity(log)
    if v is None or log.n_steps < 2:
        return None
    return float(np.trapezoid(v, log.times))


def against_labels(log: RunLog, labels: str | Path, fictrac: str | Path | None = None) -> dict:
    times, stance = read_labels(labels)
    inside = (times >= log.times[0] - 1e-9) & (times <= log.times[-1] + 1e-9)
    if inside.sum() < 2:
        raise UserError(f"{labels}: its times ({times[0]:g}-{times[-1]:g} s) do not overlap the run "
                        f"({log.times[0]:g}-{log.times[-1]:g} s); label the replayed walk's own time")
    g = gait(log)
    rows = _nearest(log.times, times[inside])
    legs = {}
    for leg, lab in stance.items():
        if leg not in g.legs:
            continue
        sim = g.stance[rows, g.legs.index(leg)]
        legs[leg] = {"agreement": stance_agreement(sim, lab[inside]),
                     "agreement_padded": stance_agreement(sim, lab[inside], pad=1),
                     "duty_simulated": float(sim.mean()), "duty_labelled": float(lab[inside].mean())}
    if not legs:
        raise UserError(f"{labels}: none of its legs is found in the log (log legs: {', '.join(g.legs)})")
    out = {"labels": str(labels), "frames": int(inside.sum()), "legs": legs,
           "mean": {k: float(np.mean([v[k] for v in legs.values()])) for k in ("agreement", "agreement_padded")}}
    if fictrac is not None:
        ft, fv = read_fictrac(fictrac)
        v = forward_velocity(log)
        if v is None:
            raise UserError(f"{log.path} has no treadmill ball; --fictrac compares ball velocities")
        keep = (ft >= log.times[0]) & (ft <= log.times[-1])
        if keep.sum() < 3:
            raise UserError(f"{fictrac}: its frames do not overlap the run's {log.times[-1]:g} s")
        sim = np.interp(ft[keep], log.times, v)
        out["fictrac"] = {"file": str(fictrac), "frames": int(keep.sum()), "median_filter_s": MEDIAN_WINDOW_S,
                          "spearman_forward_velocity": rank_correlation(sim, fv[keep], ft[keep])}
    return out


def between_engines(a: RunLog, b: RunLog) -> dict:
    """Agreement of two runs of one replay (b against a), on a's steps."""
    ga, gb = gait(a), gait(b)
    if ga.legs != gb.legs:
        raise UserError(f"{a.path} and {b.path} have different legs ({ga.legs} against {gb.legs}); compare runs "
                        "of one model")
    rows = _nearest(b.times, a.times)
    legs = {leg: float((ga.stance[:, k] == gb.stance[rows, k]).mean()) for k, leg in enumerate(ga.legs)}
    fa, fb = leg_forces(a), leg_forces(b)
    za = a.data["contacts/normal_force"][:, :, 2].sum(1).mean()
    zb = b.data["contacts/normal_force"][:, :, 2].sum(1)[rows].mean()
    out = {"first": str(a.path), "second": str(b.path), "engines": [a.attrs.get("engine"), b.attrs.get("engine")],
           "stance_agreement": legs,
           "duty_factors": {"first": ga.duty_factors, "second": gb.duty_factors},
           "vertical_force_ratio": float(zb / za) if za else None,
           "leg_vertical_force_ratio": {leg: (float(fb[leg][rows, 2].mean() / fa[leg][:, 2].mean())
                                              if fa[leg][:, 2].mean() else None) for leg in fa},
           "max_contact_force_body_weights": [peak_contact_force(a), peak_contact_force(b)],
           "tracking_rms": [None if t is None else t["all"] for t in (tracking(a), tracking(b))]}
    va, vb = forward_velocity(a), forward_velocity(b)
    if va is not None and vb is not None:
        out["spearman_forward_velocity"] = rank_correlation(va, vb[rows], a.times)
    return out


def peak_contact_force(log: RunLog) -> float | None:
    """The largest summed contact force of a run (the norm of all links' normal forces
    in one step), in body weights; None without a mass."""
    weight = float(log.attrs.get("total_mass", 0.0)) * 9.81
    total = np.linalg.norm(log.data["contacts/normal_force"].sum(1), axis=1)
    return float(total.max() / weight) if weight else None
