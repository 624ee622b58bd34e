"""The scene around the body in MuJoCo, added to the model's MjSpec: the treadmill
ball on three hinges or the floor, projectiles, which links touch, and contacts stiff
enough for a mm-sized body. Body geoms collide with the scene, not with each other
(contype 2 / conaffinity 1 against the scene's 1 / 2), as in PyBullet; the compiled
model carries those contacts as explicit pairs (pair_with_scene). Positions in the
model frame, SI; `units` are the file's."""

from __future__ import annotations

import mujoco
import numpy as np

BODY_TYPE, BODY_AFFINITY = 2, 1
SCENE_TYPE, SCENE_AFFINITY = 1, 2
STIFF_STEPS = 2
"""Stiff contacts: time constant of this many steps (MuJoCo's floor)."""
MUJOCO_SOLREF = (0.02, 1.0)
"""MuJoCo's default contact time constant assumes bodies of metres: a 1 mg fly standing
on such contacts sinks ≈ g τ² ≈ 4 mm and barely touches a treadmill ball. Geoms left at
this default get STIFF_STEPS timesteps instead (≈ 10 µm of sinking at 0.5 ms)."""
MUJOCO_SOLIMP = (0.9, 0.95, 0.001, 0.5, 2.0)
"""MuJoCo's default impedance leaks 5-10 % of the unconstrained acceleration, and MuJoCo
scales a contact's softness by the inertia of what it touches: a foot of 0.5 µg
carrying a 0.3 mg body sank 50 µm and tipped the insect over. Geoms left at this
default get STIFF_IMPEDANCE."""
STIFF_IMPEDANCE = 0.9999
"""Impedance of contacts left at MuJoCo's default (its maximum): the fraction 1 − d of the
unconstrained acceleration leaks through, and a tarsal segment of a few µg carrying the
body's weight has a huge one (at the default 0.9–0.95 the legs buckled)."""
PARK = 1e3
"""Projectiles wait this many body lengths away until thrown."""


def _centred_inertial(body, mass: float, inertia: float):
    """An explicit inertial at the body origin. MjSpec leaves `ipos` unset (NaN) unless
    given, and the compiler then puts the centre of mass at the body's position
    *again* (in the body frame): a treadmill ball would hang its mass one ball-centre
    offset below the hinges, a pendulum that swung it backwards."""
    body.mass = mass
    body.inertia = [inertia] * 3
    body.ipos = [0.0, 0.0, 0.0]
    body.iquat = [1.0, 0.0, 0.0, 0.0]
    body.explicitinertial = True


def touching_only(spec: mujoco.MjSpec, links) -> None:
    """Only the geoms of `links` collide."""
    keep = set(links)
    for g in spec.geoms:
        if g.parent.name not in keep:
            g.contype = g.conaffinity = 0


def add_ball(spec: mujoco.MjSpec, ball, centre: np.ndarray, units) -> None:
    """The treadmill ball at `centre` on hinges about x, then y, then z through its centre."""
    L = units.length
    body = spec.worldbody.add_body(name="scan2sim_ball", pos=centre * L)
    r, mass = ball.radius * L, ball.mass * units.mass
    _centred_inertial(body, mass, 0.4 * mass * r * r)
    for axis, vec in zip("xyz", np.eye(3)):
        body.add_joint(name=f"scan2sim_ball_{axis}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=vec)
    body.add_geom(name="scan2sim_ball", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[r, 0, 0],
                  friction=[ball.friction, 0, 0], condim=3, contype=SCENE_TYPE, conaffinity=SCENE_AFFINITY, mass=0)


def add_floor(spec: mujoco.MjSpec, z: float, friction: float, units) -> None:
    spec.worldbody.add_geom(name="scan2sim_floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1],
                            pos=[0, 0, z * units.length], friction=[friction, 0, 0], condim=3,
                            contype=SCENE_TYPE, conaffinity=SCENE_AFFINITY)


def add_projectiles(spec: mujoco.MjSpec, projectiles, units) -> None:
    """Free spheres, parked PARK body lengths away until thrown."""
    L = units.length
    for k, p in enumerate(projectiles):
        body = spec.worldbody.add_body(name=f"scan2sim_projectile_{k}", pos=[PARK * L, k * L, 0])
        body.add_freejoint(name=f"scan2sim_projectile_{k}")
        r = p.radius * L
        mass = p.mass * units.mass
        _centred_inertial(body, mass, 0.4 * mass * r * r)
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[r, 0, 0], contype=SCENE_TYPE,
                      conaffinity=SCENE_AFFINITY, mass=0)


def stiffen_contacts(spec: mujoco.MjSpec, timestep: float, softness: float | None) -> None:
    """Geoms left at MuJoCo's contact defaults get STIFF_STEPS timesteps and STIFF_IMPEDANCE
    (`softness`, a time constant in s, for every geom where given)."""
    for g in spec.geoms:
        if softness is not None:
            g.solref = [softness, 1.0]
        elif np.allclose(g.solref, MUJOCO_SOLREF):
            g.solref = [STIFF_STEPS * timestep, 1.0]
        if np.allclose(g.solimp, MUJOCO_SOLIMP):
            g.solimp = [STIFF_IMPEDANCE, STIFF_IMPEDANCE, *MUJOCO_SOLIMP[2:]]


MINVAL = 1e-15
"""MuJoCo's mjMINVAL: a solmix below it counts as 0."""


def contact_params(g1, g2) -> dict:
    """The contact parameters MuJoCo gives a contact between two geoms (mj_contactParam):
    the higher priority's condim, friction, solref and solimp; at equal priority condim
    and each friction the larger, solimp and solref weighted by solmix (solref the
    elementwise smaller where either is direct, i.e. negative); margins and gaps added."""
    if g1.priority != g2.priority:
        g = g1 if g1.priority > g2.priority else g2
        condim, friction, solref, solimp = g.condim, np.asarray(g.friction), np.asarray(g.solref), np.asarray(g.solimp)
    else:
        w1, w2 = g1.solmix, g2.solmix
        mix = 0.5 if w1 < MINVAL and w2 < MINVAL else 0.0 if w1 < MINVAL else 1.0 if w2 < MINVAL else w1 / (w1 + w2)
        condim = max(g1.condim, g2.condim)
        friction = np.maximum(g1.friction, g2.friction)
        r1, r2 = np.asarray(g1.solref), np.asarray(g2.solref)
        solref = mix * r1 + (1 - mix) * r2 if r1[0] > 0 and r2[0] > 0 else np.minimum(r1, r2)
        solimp = mix * np.asarray(g1.solimp) + (1 - mix) * np.asarray(g2.solimp)
    return dict(condim=int(condim), friction=[friction[0], friction[0], friction[1], friction[2], friction[2]],
                solref=list(solref), solimp=list(solimp), margin=g1.margin + g2.margin, gap=g1.gap + g2.gap)


def _named(g) -> str:
    """The geom's name; an unnamed one is named after its body and place in it (a pair
    names its geoms)."""
    if not g.name:
        g.name = f"scan2sim_{g.parent.name}_geom{g.parent.geoms.index(g)}"
    return g.name


def add_pair(spec: mujoco.MjSpec, g1, g2) -> None:
    """An explicit contact pair with the parameters MuJoCo would mix for the two geoms
    (a pair left at its defaults gets MuJoCo's metre-scale contact instead)."""
    spec.add_pair(geomname1=_named(g1), geomname2=_named(g2), **contact_params(g1, g2))


def _static(body) -> bool:
    """The body is welded to the world: no joint on the way up and not mocap."""
    while body is not None and body.name != "world":
        if body.joints or body.mocap:
            return False
        body = body.parent
    return True


def pair_with_scene(spec: mujoco.MjSpec) -> None:
    """Each body geom that collides with the scene becomes one explicit pair per scene geom
    (parameters as MuJoCo mixes them), and every geom's contact masks go to 0. The
    contacts are the same; MuJoCo only skips its broadphase over every colliding body,
    which the masks then filtered down to these pairs (docs/performance.md). Pairs the
    broadphase leaves out are left out: two bodies welded to the world, and bodies the
    file's <exclude>s name."""
    body = [g for g in spec.geoms if g.contype == BODY_TYPE and g.conaffinity == BODY_AFFINITY]
    scene = [g for g in spec.geoms if g.contype == SCENE_TYPE and g.conaffinity == SCENE_AFFINITY]
    moving = [b for b in body if not _static(b.parent)]
    excluded = {frozenset((e.bodyname1, e.bodyname2)) for e in spec.excludes}
    for s in scene:
        for b in (moving if _static(s.parent) else body):
            if frozenset((b.parent.name, s.parent.name)) not in excluded:
                add_pair(spec, b, s)
    for g in body + scene:
        g.contype = g.conaffinity = 0
