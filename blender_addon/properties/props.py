"""Typed scan2sim properties on bones and objects.

A rig is an armature object: each bone is one link, its head the link's joint
frame. Link and joint data live on the Bone (armature data, so it survives edit
mode); per-object data (role of a mesh, muscles of a rig) on the Object. Every
item gets a uuid once (`uid`) and a `link_name` set at creation, so Blender's
`.001` renames never change the names a Model is written with."""

from __future__ import annotations

import uuid

import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty, FloatVectorProperty,
                       IntProperty, PointerProperty, StringProperty)

MASS_MODES = [
    ("DENSITY", "Density", "Mass and inertia from the link's meshes at a density"),
    ("MASS", "Target mass", "Inertia from the link's meshes, scaled to a given mass"),
    ("EXPLICIT", "Explicit", "Mass, centre of mass and inertia tensor as given (imported models)"),
]
COLLISION_KINDS = [
    ("MESH", "Mesh", "The mesh itself"),
    ("HULL", "Convex hull", "The convex hull of the mesh"),
    ("DECOMPOSITION", "Decomposition", "One convex hull per loose part of the mesh"),
    ("CAPSULE", "Capsule", "A capsule fitted along the longest axis of the mesh's box"),
    ("BOX", "Box", "The mesh's bounding box in the link frame"),
    ("SPHERE", "Sphere", "A sphere around the mesh"),
    ("NONE", "None", "No collision geometry"),
]
OBJECT_COLLISIONS = [("INHERIT", "From link", "Use the link's collision kind")] + COLLISION_KINDS
OBJECT_ROLES = [
    ("BOTH", "Visual + collision", "The mesh is drawn and collides"),
    ("VISUAL", "Visual", "The mesh is only drawn"),
    ("COLLISION", "Collision", "The mesh only collides"),
    ("IGNORE", "Ignore", "Not part of the model"),
]
DOF_TYPES = [("hinge", "Hinge", "Rotation about the axis (rad)"), ("slide", "Slide", "Translation along the axis (m)")]
BASES = [
    ("FREE", "Free", "The root link floats freely"),
    ("FIXED", "Fixed", "The root link is welded to the world"),
]


def new_uid() -> str:
    return uuid.uuid4().hex


class Scan2SimDof(bpy.types.PropertyGroup):
    """One degree of freedom: SI units, axis in the joint frame."""

    name: StringProperty(name="Name", description="Stable DoF name written to the model")
    type: EnumProperty(name="Type", items=DOF_TYPES, default="hinge")
    axis: FloatVectorProperty(name="Axis", size=3, default=(0.0, 0.0, 1.0), subtype="XYZ",
                              description="Axis in the joint frame")
    limited: BoolProperty(name="Limited", default=False)
    lower: FloatProperty(name="Lower", default=-1.0, precision=4)
    upper: FloatProperty(name="Upper", default=1.0, precision=4)
    use_effort: BoolProperty(name="Effort limit", default=False)
    effort: FloatProperty(name="Effort", min=0.0, default=0.0, precision=6)
    use_velocity: BoolProperty(name="Velocity limit", default=False)
    velocity: FloatProperty(name="Velocity", min=0.0, default=0.0, precision=4)
    damping: FloatProperty(name="Damping", min=0.0, default=0.0, precision=6)
    stiffness: FloatProperty(name="Stiffness", min=0.0, default=0.0, precision=6)
    spring_reference: FloatProperty(name="Spring reference", default=0.0, precision=4)
    armature: FloatProperty(name="Armature", min=0.0, default=0.0, precision=6)
    friction: FloatProperty(name="Friction", min=0.0, default=0.0, precision=6)


class Scan2SimLink(bpy.types.PropertyGroup):
    """Link and parent-joint data of one bone."""

    uid: StringProperty(name="UID", description="Stable identifier, set once")
    link_name: StringProperty(name="Link name", description="Name written to the model (survives renames)")
    mass_mode: EnumProperty(name="Mass from", items=MASS_MODES, default="DENSITY")
    density: FloatProperty(name="Density", min=0.0, default=1000.0, description="kg/m^3")
    mass: FloatProperty(name="Mass", min=0.0, default=0.0, precision=9, description="kg")
    com: FloatVectorProperty(name="Centre of mass", size=3, subtype="XYZ", precision=9,
                             description="In the link frame (m)")
    inertia: FloatVectorProperty(name="Inertia", size=6, precision=12,
                                 description="ixx iyy izz ixy ixz iyz about the centre of mass (kg m^2)")
    collision: EnumProperty(name="Collision", items=COLLISION_KINDS, default="MESH")
    use_friction: BoolProperty(name="Set friction", default=False)
    friction: FloatProperty(name="Friction", min=0.0, default=1.0)
    link_offset: FloatVectorProperty(name="Link frame offset", size=3, subtype="TRANSLATION", precision=9,
                                     description="Link frame origin in the bone frame (bone head = joint frame)")
    link_rotation: FloatVectorProperty(name="Link frame rotation", size=4, subtype="QUATERNION",
                                       default=(1.0, 0.0, 0.0, 0.0))
    joint_rotation: FloatVectorProperty(name="Joint frame rotation", size=4, subtype="QUATERNION",
                                        default=(1.0, 0.0, 0.0, 0.0),
                                        description="Joint frame in the bone frame; DoF axes are in the joint frame")
    joint_name: StringProperty(name="Joint name", description="Name of the joint to the parent link")
    parent_link: StringProperty(name="Parent link override",
                                description="Link name of the parent when it is not the bone's parent (blank: bone parent)")
    dofs: CollectionProperty(type=Scan2SimDof)
    active_dof: IntProperty(name="Active DoF", default=0)


SHAPES = [
    ("MESH", "Mesh", "Export the mesh"),
    ("BOX", "Box", "Export a box of `size` (scaled by the object)"),
    ("SPHERE", "Sphere", "Export a sphere of radius size[0]"),
    ("CYLINDER", "Cylinder", "Export a cylinder along local z: radius size[0], length size[1]"),
    ("CAPSULE", "Capsule", "Export a capsule along local z: radius size[0], length size[1]"),
]


class Scan2SimObject(bpy.types.PropertyGroup):
    uid: StringProperty(name="UID", description="Stable identifier, set once")
    role: EnumProperty(name="Role", items=OBJECT_ROLES, default="BOTH")
    collision: EnumProperty(name="Collision", items=OBJECT_COLLISIONS, default="INHERIT")
    shape: EnumProperty(name="Shape", items=SHAPES, default="MESH",
                        description="Exported as this primitive instead of its mesh (set by import)")
    size: FloatVectorProperty(name="Size", size=3, precision=9, default=(0.0, 0.0, 0.0))
    voxel_size: FloatProperty(name="Voxel size", min=0.0, default=0.0, precision=9,
                              description="Voxel size (m) of the scan this part was meshed from (0: unknown); "
                                          "auto-rig's contact tolerance")


MUSCLE_KINDS = [
    ("millard2012", "Millard 2012", "Millard's equilibrium muscle, as OpenSim's Millard2012EquilibriumMuscle"),
    ("thelen2003", "Thelen 2003", "Thelen's muscle, as OpenSim's Thelen2003Muscle"),
    ("ekeberg", "Ekeberg", "Ekeberg's spring-damper muscle"),
]
TENDONS = [("rigid", "Rigid", "The tendon does not stretch"), ("elastic", "Elastic", "The tendon stretches")]


class Scan2SimMusclePoint(bpy.types.PropertyGroup):
    link_uid: StringProperty(name="Link UID", description="uid of the bone the point is on")
    position: FloatVectorProperty(name="Position", size=3, subtype="TRANSLATION", precision=9,
                                  description="In the link frame (m)")
    motion_json: StringProperty(name="Conditions", description="A conditional point's DoF and range or a moving "
                                "point's functions, as model.json writes them (blank: a fixed point)")


class Scan2SimMuscle(bpy.types.PropertyGroup):
    name: StringProperty(name="Name")
    points: CollectionProperty(type=Scan2SimMusclePoint)
    active_point: IntProperty(name="Active point", min=0, default=0)
    kind: EnumProperty(name="Model", items=MUSCLE_KINDS, default="millard2012")
    tendon: EnumProperty(name="Tendon", items=TENDONS, default="rigid")
    max_isometric_force: FloatProperty(name="Max isometric force", min=0.0, default=1.0, precision=9, unit="NONE",
                                       description="N")
    optimal_fiber_length: FloatProperty(name="Optimal fibre length", min=0.0, default=0.01, precision=9,
                                        description="m")
    tendon_slack_length: FloatProperty(name="Tendon slack length", min=0.0, default=0.0, precision=9,
                                       description="m")
    pennation_angle: FloatProperty(name="Pennation angle", min=0.0, max=1.5, default=0.0, subtype="ANGLE")
    max_contraction_velocity: FloatProperty(name="Max contraction velocity", min=0.0, default=10.0,
                                            description="Optimal fibre lengths per second")
    activation_time_constant: FloatProperty(name="Activation time", min=0.0, default=0.01, precision=4,
                                            description="s")
    deactivation_time_constant: FloatProperty(name="Deactivation time", min=0.0, default=0.04, precision=4,
                                              description="s")
    parameters_json: StringProperty(name="Law constants", description="The law's own constants by their OpenSim "
                                    "names, as JSON (e.g. {\"fiber_damping\": 0.1})")
    wraps_json: StringProperty(name="Wraps", description="The wrap surfaces the path may wrap over, as JSON")


class Scan2SimRig(bpy.types.PropertyGroup):
    """On the armature object: the model as a whole."""

    uid: StringProperty(name="UID")
    model_name: StringProperty(name="Model name")
    base: EnumProperty(name="Base", items=BASES, default="FREE")
    muscles: CollectionProperty(type=Scan2SimMuscle)
    active_muscle: IntProperty(name="Active muscle", min=0, default=0)
    wrap_surfaces_json: StringProperty(name="Wrap surfaces", description="The model's wrap surfaces, as JSON, "
                                       "each on a bone's uid")
    meta_json: StringProperty(name="Provenance", description="The imported model's meta, as JSON")


class Scan2SimLintItem(bpy.types.PropertyGroup):
    severity: StringProperty()
    message: StringProperty()
    object_name: StringProperty()
    bone_name: StringProperty()


class Scan2SimScene(bpy.types.PropertyGroup):
    """Per-scene UI state: the last check's results and export settings."""

    lint: CollectionProperty(type=Scan2SimLintItem)
    lint_index: IntProperty(default=0)
    export_format: EnumProperty(name="Format", items=[
        ("sdf", "SDF", ""), ("mjcf", "MJCF", ""), ("urdf", "URDF", ""), ("json", "Model directory", "")], default="sdf")
    export_units: EnumProperty(name="Units", items=[("si", "SI (m, kg)", ""), ("mm-g", "mm, g", "")], default="si")
    export_validate: BoolProperty(name="Validate", default=True,
                                  description="Check the written file with the reference parsers")
    export_path: StringProperty(name="Path", subtype="FILE_PATH")
    default_density: FloatProperty(name="Density", min=0.0, default=1000.0)
    target_mass: FloatProperty(name="Target mass", min=0.0, default=1e-6, precision=9)
    sim_engine: EnumProperty(name="Engine", items=[("mujoco", "MuJoCo", "MJCF"), ("pybullet", "PyBullet", "SDF")],
                             default="mujoco")
    sim_duration: FloatProperty(name="Duration", min=0.0, default=0.1, precision=4, unit="TIME_ABSOLUTE",
                                description="Simulated seconds")
    sim_timestep: FloatProperty(name="Timestep", min=1e-7, default=5e-4, precision=6, description="s")
    sim_scene: EnumProperty(name="Scene", items=[("flat", "Flat ground", ""), ("tethered", "Tethered", ""),
                                                 ("treadmill", "Treadmill ball", "")], default="flat")
    sim_replay: StringProperty(name="Joint angles", subtype="FILE_PATH",
                               description="Joint-angle table (CSV or HDF5, columns named by DoF) to replay; "
                                           "blank: a passive body")
    sim_out: StringProperty(name="Log", subtype="FILE_PATH",
                            description="run.h5 to write (blank: a temporary file); the model is exported beside it")
    sim_progress: FloatProperty(name="Progress", min=0.0, max=1.0, subtype="FACTOR")
    sim_status: StringProperty(name="Status")
    log_path: StringProperty(name="Log", subtype="FILE_PATH", description="The run log last loaded")


CLASSES = (Scan2SimDof, Scan2SimLink, Scan2SimObject, Scan2SimMusclePoint, Scan2SimMuscle, Scan2SimRig,
           Scan2SimLintItem, Scan2SimScene)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Bone.scan2sim = PointerProperty(type=Scan2SimLink)
    bpy.types.Object.scan2sim = PointerProperty(type=Scan2SimObject)
    bpy.types.Object.scan2sim_rig = PointerProperty(type=Scan2SimRig)
    bpy.types.Scene.scan2sim = PointerProperty(type=Scan2SimScene)


def unregister():
    del bpy.types.Scene.scan2sim
    del bpy.types.Object.scan2sim_rig
    del bpy.types.Object.scan2sim
    del bpy.types.Bone.scan2sim
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)


def ensure_link(bone) -> "Scan2SimLink":
    """Give a bone its uid and link name the first time scan2sim sees it."""
    p = bone.scan2sim
    if not p.uid:
        p.uid = new_uid()
    if not p.link_name:
        p.link_name = bone.name
    return p


def link_name(bone) -> str:
    return bone.scan2sim.link_name or bone.name


def ensure_object(ob) -> "Scan2SimObject":
    if not ob.scan2sim.uid:
        ob.scan2sim.uid = new_uid()
    return ob.scan2sim
