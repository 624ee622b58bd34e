"""How the Model's muscles and coupled DoFs become MJCF: sites, wrapping geoms, spatial
tendons, muscle actuators and joint equality constraints.

MuJoCo holds less than the Model, and what it lacks is approximated and listed in the
file's extras ("muscle_notes"):
- a coupled DoF becomes a joint held by an equality constraint, its curve fitted by the
  quartic MuJoCo takes (polycoef) over the leading DoF's range;
- a moving path point becomes a site on a small body that slides along x, y and z, each
  slide coupled to its DoF the same way;
- a conditional path point is kept where it is in the path at the default pose, and left
  out where it is not;
- a wrap surface becomes a wrapping geom between the two path points it wraps at most
  often over the DoF ranges: a cylinder or a sphere as such (MuJoCo's cylinders are
  infinite), an ellipsoid as a sphere of the same volume, a torus not at all (noted); a
  quadrant becomes a side site. MuJoCo takes one geom between two sites, so a second
  wrap on the same segment is left out."""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from .curves import evaluate
from .kinematics import Kinematics
from .model import Coupling, Dof, Model
from .muscle_path import MusclePaths

POLY_SAMPLES = 101
RANGE_SAMPLES = 9
"""Values per DoF range tried when choosing the segment a wrap geom sits on."""
MOVING_MASS = 1e-6
"""Mass of a moving point's body relative to the link it rides on."""
QUADRANT_AXES = {"+x": (1, 0, 0), "-x": (-1, 0, 0), "+y": (0, 1, 0), "-y": (0, -1, 0), "+z": (0, 0, 1), "-z": (0, 0, -1)}


@dataclass
class WrapGeom:
    name: str
    shape: str
    size: tuple[float, ...]
    pose: object
    side_site: tuple[str, tuple[float, float, float]] | None


@dataclass
class MovingBody:
    name: str
    position: tuple[float, float, float]
    """The point at the zero pose, in the link frame: where the body sits."""
    slides: list[tuple[str, tuple[float, float, float], Coupling]]
    site: str


@dataclass
class MjcfMuscles:
    sites: dict[str, list[tuple[str, tuple[float, float, float]]]] = field(default_factory=dict)
    """link (or WORLD) -> (site name, position)."""
    geoms: dict[str, list[WrapGeom]] = field(default_factory=dict)
    moving: dict[str, list[MovingBody]] = field(default_factory=dict)
    tendons: dict[str, list[tuple]] = field(default_factory=dict)
    """muscle -> [("site", name) | ("geom", name, side site or None)]."""
    equalities: list[tuple[str, str | None, list[float]]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def dof_span(d: Dof) -> tuple[float, float]:
    if d.limited and d.lower < d.upper:
        return d.lower, d.upper
    return (-math.pi, math.pi) if d.type == "hinge" else (-1.0, 1.0)


def quartic(coupling: Coupling, lead: Dof | None) -> tuple[list[float], float]:
    """MuJoCo polycoef (lowest power first) fitting `coupling` over its DoF's range, and the
    largest error of the fit there."""
    if coupling.coordinate is None or lead is None:
        return [evaluate(coupling.curve, 0.0), 0.0, 0.0, 0.0, 0.0], 0.0
    lo, hi = dof_span(lead)
    x = np.linspace(lo, hi, POLY_SAMPLES)
    y = np.array([evaluate(coupling.curve, v) for v in x])
    c = np.polyfit(x, y, 4)
    err = float(np.abs(np.polyval(c, x) - y).max())
    return [float(v) for v in c[::-1]], err


def plan(model: Model) -> MjcfMuscles:
    out = MjcfMuscles()
    dofs = {d.name: d for d in model.dofs}
    for d in model.dofs:
        if d.coupling is not None:
            coef, err = quartic(d.coupling, dofs.get(d.coupling.coordinate))
            out.equalities.append((d.name, d.coupling.coordinate, coef))
            if err > 0:
                out.notes.append(f"DoF {d.name!r} follows {d.coupling.coordinate!r} through a quartic "
                                 f"(largest error {err:.3g} over the range)")
    if not model.muscles:
        return out
    kin = Kinematics(model)
    paths = MusclePaths(model, kin)
    defaults = kin.values()
    surfaces = {w.name: w for w in model.wrap_surfaces}
    for mu in model.muscles:
        seq, active_here = [], paths.state(mu).active
        kept = []
        for i, p in enumerate(mu.points):
            site = f"{mu.name}_{i}"
            if p.active_range is not None and i not in active_here:
                out.notes.append(f"muscle {mu.name!r} point {i}: conditional, out of the path at the default pose; "
                                 "left out")
                continue
            if p.active_range is not None:
                out.notes.append(f"muscle {mu.name!r} point {i}: conditional, kept (MuJoCo has no conditional sites)")
            if p.motion is not None:
                slides = [(f"{site}_{axis}", tuple(float(k == j) for k in range(3)), c)
                          for j, (axis, c) in enumerate(zip("xyz", p.motion)) if c is not None]
                zero = tuple(0.0 if c is not None else p.position[j] for j, c in enumerate(p.motion))
                out.moving.setdefault(p.link, []).append(MovingBody(f"{site}_body", zero, slides, site))
                for name, _, c in slides:
                    coef, err = quartic(c, dofs.get(c.coordinate))
                    out.equalities.append((name, c.coordinate, coef))
                out.notes.append(f"muscle {mu.name!r} point {i}: moving, a site on a body sliding with "
                                 f"{sorted({c.coordinate for _, _, c in slides})}")
            else:
                out.sites.setdefault(p.link, []).append((site, tuple(float(v) for v in p.position)))
            seq.append(("site", site))
            kept.append(i)
        segment_wraps: dict[int, str] = {}
        for pw in mu.wraps:
            w = surfaces[pw.surface]
            if w.shape == "torus":
                out.notes.append(f"muscle {mu.name!r}: torus {w.name!r} left out (MuJoCo wraps over spheres and "
                                 "cylinders only); the tendon runs straight past it")
                continue
            k = _wrap_segment(model, paths, mu, pw.surface, kept, defaults)
            if k is None:
                out.notes.append(f"muscle {mu.name!r}: never wraps over {w.name!r} on the DoF ranges; left out")
                continue
            if k in segment_wraps:
                out.notes.append(f"muscle {mu.name!r}: {w.name!r} wraps the same segment as {segment_wraps[k]!r}; "
                                 "MuJoCo takes one geom between two sites, so it is left out")
                continue
            segment_wraps[k] = w.name
        for k in sorted(segment_wraps, reverse=True):
            w = surfaces[segment_wraps[k]]
            geom = _geom(out, w)
            seq.insert(k + 1, ("geom", geom.name, geom.side_site[0] if geom.side_site else None))
        out.tendons[mu.name] = seq
    return out


def _geom(out: MjcfMuscles, w) -> WrapGeom:
    for g in out.geoms.get(w.link, []):
        if g.name == w.name:
            return g
    if w.shape == "cylinder":
        shape, size = "cylinder", (w.dimensions[0], w.dimensions[1] / 2)
        radius = w.dimensions[0]
    elif w.shape == "sphere":
        shape, size, radius = "sphere", (w.dimensions[0],), w.dimensions[0]
    elif w.shape == "ellipsoid":
        radius = float(np.prod(w.dimensions) ** (1 / 3))
        shape, size = "sphere", (radius,)
        out.notes.append(f"wrap surface {w.name!r}: ellipsoid {list(w.dimensions)} written as a sphere of radius "
                         f"{radius:.4g} (MuJoCo wraps over spheres and cylinders only)")
    else:
        raise NotImplementedError(f"wrap surface {w.name!r}: a {w.shape} has no MuJoCo wrapping geom")
    side = None
    if w.quadrant != "all":
        axis = np.asarray(QUADRANT_AXES[w.quadrant], dtype=float)
        side = (f"{w.name}_side", tuple(w.pose.transform_point(axis * radius * 2.0)))
    g = WrapGeom(w.name, shape, size, w.pose, side)
    out.geoms.setdefault(w.link, []).append(g)
    return g


def _wrap_segment(model: Model, paths: MusclePaths, mu, surface: str, kept: list[int], defaults) -> int | None:
    """Index k (into the kept points) of the segment kept[k] - kept[k+1] the muscle wraps
    over `surface` at most often, the default pose counting first."""
    votes: Counter = Counter()
    poses = [dict(defaults)]
    for d in model.coordinates:
        lo, hi = dof_span(d)
        for q in np.linspace(lo, hi, RANGE_SAMPLES):
            poses.append({**{c.name: defaults[c.name] for c in model.coordinates}, d.name: float(q)})
    poses[0] = {c.name: defaults[c.name] for c in model.coordinates}
    for n, pose in enumerate(poses):
        before = paths.state(mu, pose).wrap_after.get(surface)
        if before is not None and before in kept and kept.index(before) < len(kept) - 1:
            votes[kept.index(before)] += 2 if n == 0 else 1
    if not votes:
        return None
    return votes.most_common(1)[0][0]
