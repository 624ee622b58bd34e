"""What an optimisation asks of a run, read from its log: forward speed, static
stability, mechanical energy, and the penalised quantities (joint-limit excursions,
the body touching the ground)."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .gait import fictive_path, gait, stability
from .legs import tarsal_links
from scan2sim.exporters.runlog import RunLog


@dataclass
class Scores:
    speed: float
    """m/s forward: the treadmill's fictive path, or the centre of mass on flat ground."""
    stability: float
    """m, mean signed distance of the centre of mass to the support polygon (positive inside)."""
    energy: float
    """J, mechanical work of the driven joints, Σ |τ q̇| dt."""
    joint_limit_violation: float
    """rad, the largest excursion of a DoF beyond its limits."""
    body_contact: float
    """Fraction of the normal contact impulse taken by links other than the tarsi."""

    def to_dict(self) -> dict:
        return asdict(self)


def scores(log: RunLog, limits: dict[str, tuple[float, float]], forward=(1.0, 0.0, 0.0),
           driven: list[str] | None = None) -> Scores:
    """`limits`: DoF name -> (lower, upper) in rad or m; `forward`: the body's forward
    direction; `driven`: the DoFs whose work counts (default all; a tether's support
    DoFs do work on the body that no muscle pays for)."""
    t = log.times
    duration = max(float(t[-1] - t[0]), 1e-12)
    path = fictive_path(log)
    if path is not None:
        speed = float(path[-1, 0]) / duration
    else:
        com = log.data["com"]
        speed = float((com[-1] - com[0]) @ np.asarray(forward, float)) / duration
    stab = stability(log, gait(log))
    # Steps with no foot down have no support polygon: they count as the worst step seen.
    finite = stab[np.isfinite(stab)]
    mean_stability = float(np.where(np.isfinite(stab), stab, finite.min()).mean()) if len(finite) else -np.inf
    q, qd, tau = (log.data[f"joints/{k}"] for k in ("position", "velocity", "torque"))
    dt = np.diff(t, prepend=t[0])
    cols = [log.dof_names.index(n) for n in driven] if driven is not None else slice(None)
    energy = float((np.abs(tau[:, cols] * qd[:, cols]).sum(1) * dt).sum())
    violation = 0.0
    for k, name in enumerate(log.dof_names):
        if name in limits:
            lo, hi = limits[name]
            violation = max(violation, float(np.max(np.maximum(q[:, k] - hi, lo - q[:, k]), initial=0.0)))
    fn = np.linalg.norm(log.data["contacts/normal_force"], axis=2).sum(0)
    feet = [log.link_index(n) for names in tarsal_links(log.link_names).values() for n in names]
    total = float(fn.sum())
    body = max(0.0, float(total - fn[feet].sum()) / total) if total > 0 else 0.0
    return Scores(speed, mean_stability, energy, violation, body)
