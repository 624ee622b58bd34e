"""The scene around the body in PyBullet: the floor, and the treadmill ball on three
hinges (x, then y, then z) through its centre. Positions SI; `units` are the model
file's, PyBullet's own."""

from __future__ import annotations

import pybullet as pb

SPHERE_HINGES = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


def add_floor(client: int, z: float, friction: float, units) -> int:
    """A plane at height `z` (m); its body id."""
    shape = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=client)
    ground = pb.createMultiBody(0, shape, basePosition=(0, 0, z * units.length), physicsClientId=client)
    pb.changeDynamics(ground, -1, lateralFriction=friction, physicsClientId=client)
    return ground


def add_ball(client: int, ball, centre, units) -> int:
    """The ball at `centre` (m) on three free hinges, its mass and inertia on the last
    link (the hinge links nearly massless), rolling and spinning friction off; its body id."""
    L = units.length
    r = ball.radius * L
    sphere = pb.createCollisionShape(pb.GEOM_SPHERE, radius=r, physicsClientId=client)
    tiny = ball.mass * units.mass * 1e-6
    body = pb.createMultiBody(
        baseMass=0, basePosition=tuple(centre * L),
        linkMasses=[tiny, tiny, ball.mass * units.mass], linkCollisionShapeIndices=[-1, -1, sphere],
        linkVisualShapeIndices=[-1, -1, -1], linkPositions=[(0, 0, 0)] * 3,
        linkOrientations=[(0, 0, 0, 1)] * 3, linkInertialFramePositions=[(0, 0, 0)] * 3,
        linkInertialFrameOrientations=[(0, 0, 0, 1)] * 3, linkParentIndices=[0, 1, 2],
        linkJointTypes=[pb.JOINT_REVOLUTE] * 3, linkJointAxis=list(SPHERE_HINGES), physicsClientId=client)
    inertia = 0.4 * ball.mass * units.mass * r * r
    for i in range(3):
        pb.changeDynamics(body, i, lateralFriction=ball.friction, rollingFriction=0.0, spinningFriction=0.0,
                          linearDamping=0.0, angularDamping=0.0, jointDamping=0.0, physicsClientId=client)
    pb.changeDynamics(body, 2, localInertiaDiagonal=(inertia,) * 3, physicsClientId=client)
    for i in range(2):
        pb.changeDynamics(body, i, localInertiaDiagonal=(inertia * 1e-6,) * 3, physicsClientId=client)
    pb.setJointMotorControlArray(body, [0, 1, 2], pb.VELOCITY_CONTROL, forces=[0.0] * 3, physicsClientId=client)
    return body
