"""A small built-in body for demos and tests: a 3 mm six-legged insect made of
primitives and mesh files (written on demand), with multi-DoF hip joints, a fixed
joint, a free base and two muscles. Inertials follow from the shapes at the
density of water."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from .model import (Capsule, Collision, Dof, Inertial, Joint, Link, Material, Mesh, Model, Muscle,
                    MusclePoint, Visual)
from .transforms import Pose

DENSITY = 1000.0


def mesh_inertial(mesh: trimesh.Trimesh, density: float = DENSITY) -> Inertial:
    """Mass properties of a watertight mesh, about its centre of mass, in its own axes."""
    mesh = mesh.copy()
    mesh.density = density
    return Inertial.from_tensor(float(mesh.mass), mesh.center_mass, mesh.moment_inertia)


def _ellipsoid(radii, subdivisions: int = 2) -> trimesh.Trimesh:
    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    m.apply_scale(np.asarray(radii) / max(radii))
    m.apply_scale(max(radii))
    return m


def sample_model(mesh_dir: str | Path) -> Model:
    """The sample insect; its body meshes are written into `mesh_dir` (STL)."""
    mesh_dir = Path(mesh_dir)
    mesh_dir.mkdir(parents=True, exist_ok=True)
    body = Material("cuticle", (0.55, 0.35, 0.2, 1.0))
    leg_mat = Material("leg", (0.35, 0.25, 0.15, 1.0))
    links: list[Link] = []
    joints: list[Joint] = []

    def mesh_link(name, shape: trimesh.Trimesh, at) -> Link:
        path = mesh_dir / f"{name}.stl"
        shape.export(path)
        g = Mesh(str(path.resolve()))
        lk = Link(name, Pose(tuple(at)), mesh_inertial(shape),
                  [Visual(f"{name}_visual", g, material=body)], [Collision(f"{name}_collision", g, friction=1.0)])
        links.append(lk)
        return lk

    thorax = mesh_link("Thorax", _ellipsoid((0.45e-3, 0.3e-3, 0.3e-3)), (0.0, 0.0, 1.0e-3))
    mesh_link("Head", _ellipsoid((0.22e-3, 0.25e-3, 0.22e-3)), (0.65e-3, 0.0, 1.1e-3))
    abdomen_shape = _ellipsoid((0.7e-3, 0.3e-3, 0.28e-3))
    abdomen_shape.apply_translation((-0.7e-3, 0.0, 0.0))
    mesh_link("Abdomen", abdomen_shape, (-0.4e-3, 0.0, 0.95e-3))
    joints.append(Joint("Neck", "Thorax", "Head", [
        Dof("joint_Head_yaw", axis=(0, 0, 1), lower=-0.5, upper=0.5, effort=1e-6, velocity=20.0, damping=1e-9),
        Dof("joint_Head", axis=(0, 1, 0), lower=-0.4, upper=0.4, effort=1e-6, velocity=20.0, damping=1e-9)],
        Pose((-0.2e-3, 0.0, -0.05e-3))))
    joints.append(Joint("joint_Abdomen", "Thorax", "Abdomen", []))

    segment_lengths = {"Coxa": 0.35e-3, "Femur": 0.7e-3, "Tibia": 0.6e-3, "Tarsus": 0.4e-3}
    radius = 0.05e-3
    for side, sy in (("L", 1.0), ("R", -1.0)):
        for pos, x in (("F", 0.3e-3), ("M", 0.0), ("H", -0.3e-3)):
            leg = f"{side}{pos}"
            parent = thorax.name
            attach = np.array([x, sy * 0.25e-3, 0.85e-3])
            direction = np.array([0.15 * np.sign(x) if x else 0.0, sy * 0.55, -0.82])
            direction /= np.linalg.norm(direction)
            for seg, length in segment_lengths.items():
                name = f"{leg}{seg}"
                # Link frame at the proximal joint, segment along -z of a frame tilted along the leg.
                z = -direction
                xaxis = np.cross((0, 1, 0), z)
                xaxis /= np.linalg.norm(xaxis)
                rot = np.column_stack([xaxis, np.cross(z, xaxis), z])
                m = np.eye(4)
                m[:3, :3] = rot
                m[:3, 3] = attach
                shape_pose = Pose((0.0, 0.0, -length / 2))
                cap = Capsule(radius, length - 2 * radius)
                # Built at unit radius and scaled: trimesh merges vertices closer than 1e-8.
                tm = trimesh.creation.capsule(height=(length - 2 * radius) / radius, radius=1.0, count=[24, 24])
                tm.apply_scale(radius)
                inertial = mesh_inertial(tm)
                inertial = Inertial(inertial.mass, shape_pose.xyz, inertial.inertia)
                links.append(Link(name, Pose.from_matrix(m), inertial,
                                  [Visual(f"{name}_visual", cap, shape_pose, leg_mat)],
                                  [Collision(f"{name}_collision", cap, shape_pose, friction=1.0)]))
                common = dict(effort=5e-7, velocity=30.0, damping=1e-10, stiffness=1e-9, armature=1e-12)
                if seg == "Coxa":
                    dofs = [Dof(f"joint_{name}_yaw", axis=(1, 0, 0), lower=-0.8, upper=0.8, **common),
                            Dof(f"joint_{name}", axis=(0, 1, 0), lower=-1.2, upper=1.2, **common),
                            Dof(f"joint_{name}_roll", axis=(0, 0, 1), lower=-0.6, upper=0.6, **common)]
                elif seg == "Femur":
                    dofs = [Dof(f"joint_{name}", axis=(0, 1, 0), lower=-2.0, upper=0.5, **common),
                            Dof(f"joint_{name}_roll", axis=(0, 0, 1), lower=-0.5, upper=0.5, **common)]
                else:
                    dofs = [Dof(f"joint_{name}", axis=(0, 1, 0), lower=-0.2, upper=2.2, **common)]
                jname = f"{leg}_{ {'Coxa': 'ThC', 'Femur': 'CTr', 'Tibia': 'FTi', 'Tarsus': 'TiTa'}[seg]}"
                joints.append(Joint(jname, parent, name, dofs))
                parent = name
                attach = attach + direction * length
    muscles = [Muscle(f"{side}F_femur_extensor", [MusclePoint(f"{side}FCoxa", (0.0, 0.0, -0.1e-3)),
                                                   MusclePoint(f"{side}FFemur", (0.0, 0.0, -0.2e-3))],
                      max_isometric_force=2e-5, optimal_fiber_length=0.2e-3, tendon_slack_length=0.1e-3,
                      pennation_angle=0.1, max_contraction_velocity=10.0) for side in "LR"]
    return Model("sample_insect", links, joints, muscles, {"generator": "scan2sim.exporters.sample"})
