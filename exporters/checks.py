"""Model checks: what `scan2sim validate` reports. Each problem comes with a path
into the model (`links[3].inertial.mass`) so the user can find it."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from scan2sim.errors import UserError
from scan2sim.inputs import check_input

from .collector import collector_paused
from .model import WORLD, Box, Capsule, Cylinder, Mesh, Model, ModelError, Sphere

Problem = tuple[str, str]

DEFINITE = 1e-12
"""An inertia tensor is positive definite when its smallest principal moment is above
this fraction of its largest."""
TRIANGLE_SLACK = 1e-9
"""Relative rounding allowed in the triangle inequality of principal moments."""


def inertial_problems(where: str, inertial, eig: list[float] | None = None) -> list[Problem]:
    """`eig`: the principal moments when already computed (see principal_moments)."""
    out = []
    if not (math.isfinite(inertial.mass) and inertial.mass > 0):
        out.append((f"{where}.mass", f"must be > 0 (is {inertial.mass})"))
    if not all(math.isfinite(v) for v in (*inertial.com, *inertial.inertia)):
        out.append((f"{where}", "centre of mass and inertia must be finite numbers"))
        return out
    if eig is None:
        eig = np.linalg.eigvalsh(inertial.tensor).tolist()
    scale = max(max(abs(e) for e in eig), 1e-300)
    if min(eig) <= DEFINITE * scale:
        out.append((f"{where}.inertia", f"must be positive definite (principal moments {eig})"))
    else:
        a, b, c = sorted(eig)
        if a + b < c * (1 - TRIANGLE_SLACK):
            out.append((f"{where}.inertia", "principal moments violate the triangle inequality "
                                            f"({a:.6g} + {b:.6g} < {c:.6g}): no rigid body has them"))
    return out


def principal_moments(inertials) -> list[list[float] | None]:
    """Eigenvalues of every finite inertia tensor in one batched call (one call per
    link costs more than the decomposition)."""
    if not inertials:
        return []
    rows = np.array([_NO_INERTIA if i is None else i.inertia for i in inertials], dtype=float)
    finite = np.isfinite(rows).all(axis=1)
    ixx, iyy, izz, ixy, ixz, iyz = rows[finite].T
    tensors = np.stack([np.stack([ixx, ixy, ixz], -1), np.stack([ixy, iyy, iyz], -1),
                        np.stack([ixz, iyz, izz], -1)], -2)
    eigs = iter(np.linalg.eigvalsh(tensors).tolist())
    return [next(eigs) if ok else None for ok in finite.tolist()]


_NO_INERTIA = (math.nan,) * 6


def _sound_inertials(inertials, moments) -> list[bool]:
    """Which inertials inertial_problems would pass, decided for all links at once;
    only the others are looked at one by one (for their messages)."""
    rows = [(i.mass, *i.com) if i is not None and e is not None else (math.nan,) * 4
            for i, e in zip(inertials, moments)]
    if not rows:
        return []
    mass_com = np.asarray(rows, dtype=float)
    eig = np.asarray([e if e is not None else (math.nan,) * 3 for e in moments], dtype=float)
    ok = np.isfinite(mass_com).all(axis=1) & (mass_com[:, 0] > 0) & np.isfinite(eig).all(axis=1)
    with np.errstate(invalid="ignore"):
        scale = np.maximum(np.abs(eig).max(axis=1), 1e-300)
        a, b, c = np.sort(eig, axis=1).T
        ok &= (a > DEFINITE * scale) & ~(a + b < c * (1 - TRIANGLE_SLACK))
    return ok.tolist()


PLAUSIBLE_DENSITY = (10.0, 1e5)
"""kg/m^3, wide: a body's density from its inertia ellipsoids is 300 to 2 200 for the
published insect and human models; numbers in mm and g read as SI give 10^-6 of it."""


@collector_paused()
def body_density(model: Model, moments: list | None = None) -> float | None:
    """Total mass over the total volume of the links' equivalent ellipsoids (the uniform
    ellipsoid with each link's mass and principal moments); None where none has one.
    `moments`: principal_moments of every link's inertial, where the caller has them."""
    if moments is None:
        moments = principal_moments([lk.inertial for lk in model.links])
    pairs = [(lk.inertial.mass, e) for lk, e in zip(model.links, moments)
             if e is not None and lk.inertial.mass > 0 and math.isfinite(lk.inertial.mass)]
    if not pairs:
        return None
    mass = np.array([m for m, _ in pairs])
    eig = np.array([e for _, e in pairs])
    a2 = 5.0 / (2.0 * mass[:, None]) * (eig.sum(axis=1, keepdims=True) - 2.0 * eig)  # semi-axes squared
    solid = (a2 > 0).all(axis=1)
    volume = float((4.0 / 3.0 * np.pi * np.sqrt(np.prod(a2[solid], axis=1))).sum())
    return float(mass[solid].sum()) / volume if volume > 0 else None


def units_hint(model: Model, read_in: str, moments: list | None = None) -> str | None:
    """One sentence when the model's numbers, read in units `read_in`, make a body no
    animal has, naming the --input-units that makes it plausible; None when plausible."""
    rho = body_density(model, moments)
    lo, hi = PLAUSIBLE_DENSITY
    if rho is None or lo <= rho <= hi:
        return None
    # mm-g numbers read as SI come out at 1e-6 of the real density, and SI read as mm-g at 1e6.
    other = {"si": ("mm-g", 1e6), "mm-g": ("si", 1e-6)}.get(read_in)
    said = f"read in {read_in} units the body has a density of {rho:.3g} kg/m^3, which no animal has"
    if other and lo <= rho * other[1] <= hi:
        return f"{said}; its numbers make sense in {other[0]} units: pass --input-units {other[0]}"
    return f"{said}; check the units the file is written in"


def _geometry_problems(g, check_files: bool) -> list[Problem]:
    """Problems of one geometry, each with its field ('.radius') for the caller to place."""
    out = []
    if isinstance(g, Mesh):
        if not all(math.isfinite(s) and s != 0 for s in g.scale):
            out.append((".scale", f"must be finite and non-zero (is {list(g.scale)})"))
        if check_files and not Path(g.path).is_file():
            try:
                check_input(g.path, "mesh file", "mesh")
            except UserError as e:
                out.append((".path", str(e)))
    elif isinstance(g, Box):
        if not all(s > 0 for s in g.size):
            out.append((".size", f"must be > 0 (is {list(g.size)})"))
    elif isinstance(g, Sphere):
        if not g.radius > 0:
            out.append((".radius", f"must be > 0 (is {g.radius})"))
    elif isinstance(g, (Cylinder, Capsule)):
        if not g.radius > 0:
            out.append((".radius", f"must be > 0 (is {g.radius})"))
        if not g.length >= 0:
            out.append((".length", f"must be >= 0 (is {g.length})"))
    return out


def _tree_problems(model: Model) -> list[Problem]:
    out = []
    names = {lk.name for lk in model.links}
    parent_of: dict[str, str] = {}
    for i, j in enumerate(model.joints):
        if (j.parent in names and j.parent != WORLD and j.child in names and j.child != j.parent
                and j.child not in parent_of):
            parent_of[j.child] = j.name  # the usual joint: nothing to say, no message built
            continue
        where = f"joints[{i}]"
        if j.parent != WORLD and j.parent not in names:
            out.append((f"{where}.parent", f"joint {j.name!r} names parent link {j.parent!r}, which does not exist"))
        if j.child not in names:
            out.append((f"{where}.child", f"joint {j.name!r} names child link {j.child!r}, which does not exist"))
        if j.child == j.parent:
            out.append((where, f"joint {j.name!r} connects link {j.child!r} to itself"))
        if j.child in parent_of:
            out.append((f"{where}.child", f"link {j.child!r} is the child of two joints "
                                          f"({parent_of[j.child]!r} and {j.name!r}); a kinematic tree allows one"))
        parent_of.setdefault(j.child, j.name)
    if out:
        return out
    # Follow parents from each link: a cycle returns to where it started. A link whose
    # walk already ended at the world or a root is not walked again (linear time).
    parent = {j.child: j.parent for j in model.joints}
    settled: set[str] = set()
    for lk in model.links:
        up = parent.get(lk.name, WORLD)
        if up == WORLD or up in settled:  # a root, or hangs from a link already walked
            settled.add(lk.name)
            continue
        seen, cur = {lk.name: 0}, lk.name
        while cur in parent and parent[cur] != WORLD and cur not in settled:
            cur = parent[cur]
            if cur in seen:
                walk = list(seen)
                cycle = walk[seen[cur]:] + [cur]
                return [("joints", "the joints form a cycle: " + " -> ".join(reversed(cycle)))]
            seen[cur] = len(seen)
        settled.update(seen)
    # Several trees are allowed (MuJoCo's several top-level bodies), each free or on its
    # own joint to the world; a format or engine that holds one says so when it is asked to.
    return out


def _unique(kind: str, items, where: str) -> list[Problem]:
    seen, out = {}, []
    for i, name in enumerate(items):
        if not name:
            out.append((f"{where}[{i}].name", f"{kind} name must not be empty"))
        elif name in seen:
            out.append((f"{where}[{i}].name", f"{kind} name {name!r} is used twice (also {where}[{seen[name]}])"))
        else:
            seen[name] = i
    return out


def _plainly_sound(d) -> bool:
    """What _dof_problems would pass (its name aside), decided without building a message."""
    if len(d.axis) != 3:
        return False
    ax, ay, az = d.axis
    n = ax * ax + ay * ay + az * az
    lower, upper = d.lower, d.upper
    return (d.type in ("hinge", "slide") and 1e-24 < n < math.inf
            and ((lower is None and upper is None)
                 or (lower is not None and upper is not None and -math.inf < lower <= upper < math.inf))
            and (d.effort is None or d.effort >= 0) and (d.velocity is None or d.velocity >= 0)
            and 0 <= d.damping < math.inf and 0 <= d.stiffness < math.inf
            and 0 <= d.armature < math.inf and 0 <= d.friction < math.inf)


def _dof_problems(where: str, d, seen: set[str]) -> list[Problem]:
    out = []
    if not d.name:
        out.append((f"{where}.name", "DoF name must not be empty"))
    elif d.name in seen:
        out.append((f"{where}.name", f"DoF name {d.name!r} is used twice"))
    if d.type not in ("hinge", "slide"):
        out.append((f"{where}.type", f"must be 'hinge' or 'slide' (is {d.type!r})"))
    n = math.sqrt(sum(a * a for a in d.axis)) if all(math.isfinite(a) for a in d.axis) else float("nan")
    if not (n > 1e-12):
        out.append((f"{where}.axis", f"must be a non-zero finite vector (is {list(d.axis)})"))
    if (d.lower is None) != (d.upper is None):
        out.append((where, "give both limits or neither"))
    elif d.limited:
        if not (math.isfinite(d.lower) and math.isfinite(d.upper)):
            out.append((where, "limits must be finite (leave both out for an unlimited DoF)"))
        elif d.lower > d.upper:
            out.append((f"{where}.lower", f"lower limit {d.lower} is above upper limit {d.upper} "
                                          f"for DoF {d.name!r}; swap them"))
    for attr in ("effort", "velocity"):
        v = getattr(d, attr)
        if v is not None and not v >= 0:
            out.append((f"{where}.{attr}", f"must be >= 0 (is {v})"))
    for attr in ("damping", "stiffness", "armature", "friction"):
        v = getattr(d, attr)
        if not (math.isfinite(v) and v >= 0):
            out.append((f"{where}.{attr}", f"must be >= 0 (is {v})"))
    return out


def _plain_shape(g) -> bool:
    """What _geometry_problems passes without a word, for the primitives (meshes go
    through it, their files looked up once per path)."""
    t = type(g)
    if t is Sphere:
        return g.radius > 0
    if t is Box:
        x, y, z = g.size
        return x > 0 and y > 0 and z > 0
    if t is Cylinder or t is Capsule:
        return g.radius > 0 and g.length >= 0
    return False


@collector_paused()
def model_problems(model: Model, check_files: bool = True, moments: list | None = None) -> list[Problem]:
    """Every problem of the model, each (where, what). `moments`: principal_moments of
    every link's inertial, where the caller has them."""
    out: list[Problem] = []
    out += _unique("link", [lk.name for lk in model.links], "links")
    if any(lk.name == WORLD for lk in model.links):
        out.append(("links", f"{WORLD!r} is reserved for the world frame; rename the link"))
    out += _unique("joint", [j.name for j in model.joints], "joints")
    seen_dof: set[str] = set()
    for i, j in enumerate(model.joints):
        for k, d in enumerate(j.dofs):
            if d.name and d.name not in seen_dof and _plainly_sound(d):
                seen_dof.add(d.name)
                continue
            out += _dof_problems(f"joints[{i}].dofs[{k}]", d, seen_dof)
            seen_dof.add(d.name)
    inertials = [lk.inertial for lk in model.links]
    if moments is None:
        moments = principal_moments(inertials)
    sound = _sound_inertials(inertials, moments)
    files: dict[tuple, list[Problem]] = {}  # a big model names the same few mesh files often
    for i, (lk, ok) in enumerate(zip(model.links, sound)):
        if ok and not lk.visuals and not lk.collisions:
            continue
        if lk.inertial is None:
            out.append((f"links[{i}].inertial", f"link {lk.name!r} has no inertial; give it a mass and inertia"))
        elif not ok:
            out += inertial_problems(f"links[{i}].inertial", lk.inertial, moments[i])
        for kind, items in (("visuals", lk.visuals), ("collisions", lk.collisions)):
            if not items:
                continue
            for k, g in enumerate(items):
                geometry = g.geometry
                if _plain_shape(geometry):
                    continue
                if type(geometry) is Mesh and check_files:
                    key = (geometry.path, geometry.scale)
                    if key not in files:
                        files[key] = _geometry_problems(geometry, check_files)
                    found = files[key]
                else:
                    found = _geometry_problems(geometry, check_files)
                out += [(f"links[{i}].{kind}[{k}].geometry{field}", message) for field, message in found]
            if len(items) > 1 or not items[0].name:
                out += _unique(kind[:-1], [g.name for g in items], f"links[{i}].{kind}")
    out += _tree_problems(model)
    link_names = {lk.name for lk in model.links}
    for i, m in enumerate(model.muscles):
        where = f"muscles[{i}]"
        if len(m.points) < 2:
            out.append((f"{where}.points", f"muscle {m.name!r} needs at least two attachment points"))
        for k, p in enumerate(m.points):
            if p.link not in link_names and p.link != WORLD:
                out.append((f"{where}.points[{k}].link", f"names link {p.link!r}, which does not exist"))
        for attr in ("max_isometric_force", "optimal_fiber_length", "max_contraction_velocity"):
            if not getattr(m, attr) > 0:
                out.append((f"{where}.{attr}", f"must be > 0 (is {getattr(m, attr)})"))
        if not m.tendon_slack_length >= 0:
            out.append((f"{where}.tendon_slack_length", f"must be >= 0 (is {m.tendon_slack_length})"))
        if not 0 <= m.pennation_angle < math.pi / 2:
            out.append((f"{where}.pennation_angle", f"must be in [0, pi/2) (is {m.pennation_angle})"))
    out += _unique("muscle", [m.name for m in model.muscles], "muscles")
    out += _coupling_problems(model, link_names)
    return out


WRAP_DIMENSIONS = {"sphere": 1, "cylinder": 2, "ellipsoid": 3, "torus": 2}


def _coupling_problems(model: Model, link_names: set[str]) -> list[tuple[str, str]]:
    """Couplings, conditional and moving path points and wraps name what exists."""
    from .curves import curve_problems

    free = {d.name for d in model.coordinates}
    coupled = {d.name for d in model.dofs} - free
    out = []

    def coupling(where: str, c) -> None:
        if c is None:
            return
        out.extend(curve_problems(f"{where}.curve", c.curve))
        if c.coordinate is None:
            if c.curve.kind != "constant":
                out.append((f"{where}.coordinate", "a coupling without a coordinate needs a constant curve"))
        elif c.coordinate in coupled:
            out.append((f"{where}.coordinate", f"follows {c.coordinate!r}, which itself follows another DoF; "
                                               "couple it to a free DoF"))
        elif c.coordinate not in free:
            out.append((f"{where}.coordinate", f"names DoF {c.coordinate!r}, which does not exist"))

    for i, j in enumerate(model.joints):
        for k, d in enumerate(j.dofs):
            if d.coupling is not None:
                coupling(f"joints[{i}].dofs[{k}].coupling", d.coupling)
    surfaces = {w.name for w in model.wrap_surfaces}
    for i, w in enumerate(model.wrap_surfaces):
        where = f"wrap_surfaces[{i}]"
        if w.link not in link_names and w.link != WORLD:
            out.append((f"{where}.link", f"names link {w.link!r}, which does not exist"))
        n = WRAP_DIMENSIONS.get(w.shape)
        if n is None:
            out.append((f"{where}.shape", f"unknown shape {w.shape!r}; use {', '.join(WRAP_DIMENSIONS)}"))
        elif len(w.dimensions) != n or not all(math.isfinite(v) and v > 0 for v in w.dimensions):
            out.append((f"{where}.dimensions", f"a {w.shape} needs {n} positive dimension(s), has {list(w.dimensions)}"))
    out += _unique("wrap surface", [w.name for w in model.wrap_surfaces], "wrap_surfaces")
    for i, m in enumerate(model.muscles):
        for k, p in enumerate(m.points):
            where = f"muscles[{i}].points[{k}]"
            if p.active_range is not None:
                if p.coordinate not in free:
                    out.append((f"{where}.coordinate", f"conditional point on {p.coordinate!r}, which is not a free DoF"))
                if not p.active_range[0] <= p.active_range[1]:
                    out.append((f"{where}.active_range", f"lower {p.active_range[0]} above upper {p.active_range[1]}"))
            for axis, c in zip("xyz", p.motion or ()):
                coupling(f"{where}.motion.{axis}", c)
        for k, w in enumerate(m.wraps):
            if w.surface not in surfaces:
                out.append((f"muscles[{i}].wraps[{k}].surface", f"names wrap surface {w.surface!r}, which does not exist"))
            if w.points is not None and not 0 <= w.points[0] < w.points[1] < len(m.points):
                out.append((f"muscles[{i}].wraps[{k}].points", f"point range {list(w.points)} is not inside the "
                                                               f"{len(m.points)} points"))
        for attr in ("activation_time_constant", "deactivation_time_constant"):
            if not getattr(m, attr) > 0:
                out.append((f"muscles[{i}].{attr}", f"must be > 0 (is {getattr(m, attr)})"))
    return out


def check_model(model: Model, source: str | None = None, check_files: bool = True) -> Model:
    """Raise ModelError listing every problem; return the model if there are none."""
    problems = model_problems(model, check_files=check_files)
    if problems:
        raise ModelError(problems, source=source)
    return model
