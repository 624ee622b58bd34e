"""Unit systems for export. The Model is SI; an exporter may write lengths in mm
and masses in g because PyBullet's contact tolerances assume bodies larger than
about 2 cm. Each written file records its unit system so readers convert back."""

from __future__ import annotations

import copy
from dataclasses import dataclass, replace

import numpy as np

from .curves import rescaled
from .model import Box, Capsule, Contact, Coupling, Cylinder, Dof, Inertial, Link, Mesh, Model, Sphere, Visual
from .transforms import Pose


@dataclass(frozen=True)
class Units:
    name: str
    length: float
    """Written value per SI value: 1e3 for mm."""
    mass: float

    @property
    def inertia(self) -> float:
        return self.mass * self.length ** 2

    @property
    def force(self) -> float:
        return self.mass * self.length

    @property
    def torque(self) -> float:
        return self.mass * self.length ** 2


SI = Units("si", 1.0, 1.0)
MM_G = Units("mm-g", 1e3, 1e3)
UNITS = {u.name: u for u in (SI, MM_G)}


def units_named(name: str) -> Units:
    try:
        return UNITS[name]
    except KeyError:
        raise ValueError(f"unknown unit system {name!r}; use one of {', '.join(UNITS)}") from None


def _scale_dof(d: Dof, u: Units, f) -> Dof:
    """`f(x, k)` multiplies x by factor k (or divides, when converting back)."""
    hinge = d.type == "hinge"
    pos = 1.0 if hinge else u.length
    gen_force = u.torque if hinge else u.force
    gen_inertia = u.inertia if hinge else u.mass

    def opt(v, k):
        return None if v is None else f(v, k)

    return replace(
        d, lower=opt(d.lower, pos), upper=opt(d.upper, pos), spring_reference=f(d.spring_reference, pos),
        default=f(d.default, pos),
        effort=opt(d.effort, gen_force), velocity=opt(d.velocity, pos),
        damping=f(d.damping, gen_force), stiffness=f(d.stiffness, gen_force),
        friction=f(d.friction, gen_force), armature=f(d.armature, gen_inertia))


def _scale_contact(c: Contact, u: Units, f) -> Contact:
    """Lengths (friction arms, margin, solimp's width) and stiffness and damping (force per
    length: mass) scale; solref is per unit mass and length, so it does not."""
    def opt(v, k):
        return None if v is None else f(v, k)

    solimp = None if c.solimp is None else tuple(f(v, u.length) if i == 2 else v for i, v in enumerate(c.solimp))
    return replace(c, torsional=opt(c.torsional, u.length), rolling=opt(c.rolling, u.length),
                   margin=opt(c.margin, u.length), stiffness=opt(c.stiffness, u.mass), damping=opt(c.damping, u.mass),
                   solimp=solimp)


def _scale_geometry(g, u: Units, f):
    L = u.length
    if isinstance(g, Mesh):
        return replace(g, scale=tuple(f(s, L) for s in g.scale))
    if isinstance(g, Box):
        return replace(g, size=tuple(f(s, L) for s in g.size))
    if isinstance(g, Sphere):
        return replace(g, radius=f(g.radius, L))
    if isinstance(g, (Cylinder, Capsule)):
        return replace(g, radius=f(g.radius, L), length=f(g.length, L))
    raise TypeError(f"unknown geometry {g!r}")


def copy_model(model: Model) -> Model:
    """A copy whose links, shapes, joints, DoFs and muscles can be changed without
    touching `model`; poses and tuples are immutable and shared (copy.deepcopy costs
    several times more on a big model)."""
    def shape(g):
        return replace(g, geometry=replace(g.geometry),
                       **({"material": replace(g.material) if g.material else None} if isinstance(g, Visual) else {}))

    links = [Link(lk.name, lk.pose, replace(lk.inertial) if lk.inertial is not None else None,
                  [shape(v) for v in lk.visuals], [shape(c) for c in lk.collisions]) for lk in model.links]
    joints = [replace(j, dofs=[replace(d) for d in j.dofs]) for j in model.joints]
    # Muscles and wrap surfaces are few and nested (points, wraps, parameters): copied whole.
    return replace(model, links=links, joints=joints, muscles=copy.deepcopy(model.muscles),
                   meta=copy.deepcopy(model.meta), wrap_surfaces=copy.deepcopy(model.wrap_surfaces))


def _convert(model: Model, u: Units, f) -> Model:
    m = copy_model(model)
    L = u.length

    def pose(p: Pose) -> Pose:
        return Pose(tuple(f(v, L) for v in p.xyz), p.quat)

    for lk in m.links:
        lk.pose = pose(lk.pose)
        if lk.inertial is not None:
            i = lk.inertial
            lk.inertial = Inertial(f(i.mass, u.mass), tuple(f(v, L) for v in i.com),
                                   tuple(f(v, u.inertia) for v in i.inertia))
        for g in (*lk.visuals, *lk.collisions):
            g.pose = pose(g.pose)
            g.geometry = _scale_geometry(g.geometry, u, f)
        for c in lk.collisions:
            c.contact = _scale_contact(c.contact, u, f)
    slides = {d.name for d in m.dofs if d.type == "slide"}

    def coupling(c: Coupling | None, out_factor: float) -> Coupling | None:
        if c is None:
            return None
        x_factor = f(1.0, L) if c.coordinate in slides else 1.0
        return Coupling(rescaled(c.curve, x_factor, f(1.0, out_factor)), c.coordinate)

    for j in m.joints:
        j.pose = pose(j.pose)
        j.dofs = [replace(_scale_dof(d, u, f), coupling=coupling(d.coupling, L if d.type == "slide" else 1.0))
                  for d in j.dofs]
    for w in m.wrap_surfaces:
        w.pose = pose(w.pose)
        w.dimensions = tuple(f(v, L) for v in w.dimensions)
    for mu in m.muscles:
        mu.points = [replace(p, position=tuple(f(v, L) for v in p.position),
                             active_range=(None if p.active_range is None else
                                           tuple(f(v, L) if p.coordinate in slides else v for v in p.active_range)),
                             motion=None if p.motion is None else tuple(coupling(c, L) for c in p.motion))
                     for p in mu.points]
        mu.max_isometric_force = f(mu.max_isometric_force, u.force)
        mu.optimal_fiber_length = f(mu.optimal_fiber_length, L)
        mu.tendon_slack_length = f(mu.tendon_slack_length, L)
    return m


def to_units(model: Model, units: Units) -> Model:
    """A copy of an SI model with every quantity expressed in `units`."""
    return model if units == SI else _convert(model, units, lambda v, k: v * k)


def from_units(model: Model, units: Units) -> Model:
    """A copy, in SI, of a model whose quantities are in `units`."""
    return model if units == SI else _convert(model, units, lambda v, k: v / k)


def gravity(units: Units) -> np.ndarray:
    return np.array([0.0, 0.0, -9.81 * units.length])
