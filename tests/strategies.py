"""Hypothesis strategies: random but valid kinematic trees."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from scan2sim.exporters.model import (WORLD, Box, Capsule, Collision, Cylinder, Dof, Inertial, Joint, Link,
                                      Material, Model, Muscle, MusclePoint, Sphere, Visual)
from scan2sim.exporters.transforms import Pose

finite = dict(allow_nan=False, allow_infinity=False)


@st.composite
def quaternions(draw):
    v = np.array(draw(st.lists(st.floats(-1, 1, **finite), min_size=4, max_size=4)))
    if np.linalg.norm(v) < 1e-3:
        v = np.array([1.0, 0.0, 0.0, 0.0])
    return tuple(v / np.linalg.norm(v))


@st.composite
def poses(draw, length: float = 0.01):
    xyz = tuple(draw(st.lists(st.floats(-length, length, **finite), min_size=3, max_size=3)))
    return Pose(xyz, draw(quaternions()))


@st.composite
def inertials(draw, length: float = 0.01):
    # Principal moments from a box-like mass distribution always satisfy the triangle inequality.
    mass = draw(st.floats(1e-7, 1.0, **finite))
    a, b, c = (draw(st.floats(0.05, 1.0, **finite)) * length for _ in range(3))
    moments = np.array([b * b + c * c, a * a + c * c, a * a + b * b]) * mass / 12
    r = Pose((0, 0, 0), draw(quaternions())).rotation
    com = tuple(draw(st.lists(st.floats(-length, length, **finite), min_size=3, max_size=3)))
    return Inertial.from_tensor(mass, com, r @ np.diag(moments) @ r.T)


@st.composite
def geometries(draw, length: float = 0.01):
    kind = draw(st.sampled_from(["box", "sphere", "cylinder", "capsule"]))
    size = lambda: draw(st.floats(0.01, 1.0, **finite)) * length  # noqa: E731
    if kind == "box":
        return Box((size(), size(), size()))
    if kind == "sphere":
        return Sphere(size())
    return (Cylinder if kind == "cylinder" else Capsule)(size(), size())


@st.composite
def dofs(draw, name: str):
    kind = draw(st.sampled_from(["hinge", "slide"]))
    axis = np.array(draw(st.lists(st.floats(-1, 1, **finite), min_size=3, max_size=3)))
    if np.linalg.norm(axis) < 1e-2:
        axis = np.array([0.0, 0.0, 1.0])
    axis = tuple(axis / np.linalg.norm(axis))
    limited = draw(st.booleans())
    span = 3.0 if kind == "hinge" else 0.01
    lower = upper = None
    if limited:
        lower = draw(st.floats(-span, 0.0, **finite))
        upper = draw(st.floats(0.0, span, **finite))
    positive = st.floats(1e-6, 10.0, **finite)
    return Dof(name, kind, axis, lower, upper,
               effort=draw(st.none() | positive), velocity=draw(st.none() | positive),
               damping=draw(st.sampled_from([0.0]) | positive), stiffness=draw(st.sampled_from([0.0]) | positive),
               spring_reference=0.0, armature=draw(st.sampled_from([0.0]) | positive),
               friction=draw(st.sampled_from([0.0]) | positive))


@st.composite
def models(draw, max_links: int = 7, with_muscles: bool = True):
    n = draw(st.integers(1, max_links))
    links = []
    for i in range(n):
        geo = draw(geometries())
        links.append(Link(f"link{i}", draw(poses()), draw(inertials()),
                          [Visual(f"link{i}_visual", geo, draw(poses()), Material(f"m{i}", (0.2, 0.4, 0.6, 1.0)))],
                          [Collision(f"link{i}_collision", geo, draw(poses()),
                                     draw(st.none() | st.floats(0.1, 2.0, **finite)))]))
    joints = []
    dof_count = 0
    for i in range(1, n):
        parent = draw(st.integers(0, i - 1))
        k = draw(st.integers(0, 3))
        ds = [draw(dofs(f"dof{dof_count + m}")) for m in range(k)]
        dof_count += k
        name = ds[-1].name if ds and draw(st.booleans()) else f"joint{i}"
        joints.append(Joint(name, f"link{parent}", f"link{i}", ds, draw(poses())))
    base = draw(st.sampled_from(["free", "fixed", "tethered"]))
    if base != "free":
        k = 0 if base == "fixed" else draw(st.integers(1, 3))
        ds = [draw(dofs(f"tether{m}")) for m in range(k)]
        joints.append(Joint("tether", WORLD, "link0", ds, draw(poses())))
    muscles = []
    if with_muscles and n >= 2 and draw(st.booleans()):
        muscles.append(Muscle("muscle0", [MusclePoint("link0", (0.001, 0.0, 0.0)), MusclePoint("link1", (0.0, 0.002, 0.0))],
                              max_isometric_force=draw(st.floats(1e-3, 10.0, **finite)),
                              optimal_fiber_length=draw(st.floats(1e-3, 0.05, **finite)),
                              tendon_slack_length=draw(st.floats(0.0, 0.05, **finite)),
                              pennation_angle=draw(st.floats(0.0, 0.5, **finite)),
                              max_contraction_velocity=draw(st.floats(1.0, 20.0, **finite))))
    return Model("random_model", links, joints, muscles)
