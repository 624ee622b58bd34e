"""PNG figures of an analysis (matplotlib, Agg: no display needed)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _save(fig, path: Path):
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_all(out: Path, log, gait, forces, stability, path):
    t = log.times
    fig, ax = plt.subplots(figsize=(8, 0.45 * len(gait.legs) + 1))
    for k, leg in enumerate(gait.legs):
        on = gait.stance[:, k]
        edges = np.flatnonzero(np.diff(np.r_[0, on.astype(int), 0]))
        spans = [(t[a], t[min(b, len(t) - 1)] - t[a]) for a, b in zip(edges[::2], edges[1::2])]
        ax.broken_barh(spans, (k - 0.4, 0.8), color="k")
    ax.set_yticks(range(len(gait.legs)), gait.legs)
    ax.invert_yaxis()
    ax.set_xlabel("time (s)")
    ax.set_title("gait diagram (black: stance)")
    _save(fig, out / "gait.png")

    fig, ax = plt.subplots(figsize=(8, 4))
    tau = log.data["joints/torque"]
    order = np.argsort(-np.sqrt((tau ** 2).mean(0)))[:12]
    for k in order:
        ax.plot(t, tau[:, k], lw=0.8, label=log.dof_names[k])
    ax.set_xlabel("time (s)")
    ax.set_ylabel("torque (N m)")
    ax.legend(fontsize=6, ncol=2)
    ax.set_title("joint torques (12 largest)")
    _save(fig, out / "torques.png")

    fig, ax = plt.subplots(figsize=(8, 4))
    for leg, f in forces.items():
        ax.plot(t, f[:, 2], lw=0.8, label=leg)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("vertical force (N)")
    ax.legend(fontsize=7)
    ax.set_title("ground reaction forces")
    _save(fig, out / "grf.png")

    fig, ax = plt.subplots(figsize=(8, 3))
    ax.plot(t, stability * 1e3, lw=0.8)
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("signed distance (mm)")
    ax.set_title("static stability (positive: CoM inside the support polygon)")
    _save(fig, out / "stability.png")

    if path is not None:
        fig, ax = plt.subplots(figsize=(5, 5))
        ax.plot(path[:, 0] * 1e3, path[:, 1] * 1e3)
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
        ax.set_aspect("equal", "datalim")
        ax.set_title("fictive path from the ball's rotation")
        _save(fig, out / "fictive_path.png")
