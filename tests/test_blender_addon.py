"""The add-on in real Blender (the bpy module, background): rigs built through
the operators, exported to every format, checked by the reference parsers and
compared with the Model that was meant; the check list; read-only export."""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from modelcompare import assert_models_equal  # noqa: E402

from scan2sim.exporters.formats import read_model  # noqa: E402
from scan2sim.exporters.model_json import write_model_json  # noqa: E402

pytestmark = pytest.mark.blender
TESTS = Path(__file__).parent


def reference_python() -> str:
    """A Python with mujoco and pybullet (Blender's has neither)."""
    exe = os.environ.get("SCAN2SIM_REFERENCE_PYTHON")
    if exe:
        return exe
    if importlib.util.find_spec("mujoco") and importlib.util.find_spec("pybullet"):
        return sys.executable
    repo_python = Path(__file__).resolve().parents[1] / ".venv" / "bin" / "python"
    if repo_python.exists():
        return str(repo_python)
    if os.environ.get("CI"):
        pytest.fail("set SCAN2SIM_REFERENCE_PYTHON to a Python with mujoco and pybullet")
    pytest.skip("no Python with mujoco and pybullet")


REFERENCE_SCRIPT = """
import json, sys
sys.path.insert(0, sys.argv[1])
import reference
out = {}
for kind, path in json.loads(sys.argv[2]).items():
    if kind == "sdf":
        reference.libsdformat_check(path)
        out[kind] = {k: v.tolist() for k, v in reference.pybullet_load_and_step(path, steps=10).items()}
    elif kind == "urdf":
        reference.check_urdf(path)
        out[kind] = {k: v.tolist() for k, v in reference.pybullet_load_and_step(path, steps=10).items()}
    elif kind == "mjcf":
        reference.mujoco_compile_and_step(path, steps=10)
        out[kind] = {k: v.tolist() for k, v in reference.mujoco_zero_pose_positions(path).items()}
print("\\nRESULT " + json.dumps(out))
"""


def reference_positions(files: dict[str, Path]) -> dict[str, dict[str, np.ndarray]]:
    """Run libsdformat, check_urdf, MuJoCo and PyBullet on the files (in another
    Python); returns each engine's zero-pose link positions in the file's units."""
    r = subprocess.run([reference_python(), "-c", REFERENCE_SCRIPT, str(TESTS),
                        json.dumps({k: str(v) for k, v in files.items()})],
                       capture_output=True, text=True, timeout=600, env={**os.environ, "PYTHONPATH": ""})
    assert r.returncode == 0, f"reference parsers failed:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    data = json.loads(r.stdout.rsplit("RESULT ", 1)[1])
    return {k: {n: np.asarray(p) for n, p in v.items()} for k, v in data.items()}


def fingerprint() -> str:
    """Hash of everything a user would call their file: objects, transforms,
    parenting, mesh data, bones, pose, constraints and scan2sim properties."""
    h = hashlib.sha256()

    def put(*values):
        h.update(repr(values).encode())

    def rna_dump(group):
        return {k: (list(v) if hasattr(v, "__len__") and not isinstance(v, str) else v)
                for k, v in ((p.identifier, getattr(group, p.identifier)) for p in group.bl_rna.properties
                             if p.type not in ("POINTER", "COLLECTION") and p.identifier != "rna_type")}

    for ob in sorted(bpy.data.objects, key=lambda o: o.name):
        # Read first: Blender 4.2 creates an empty property group on first access (not a user change).
        own = rna_dump(ob.scan2sim)
        put(ob.name, ob.type, ob.parent.name if ob.parent else None, ob.parent_type, ob.parent_bone,
            [list(r) for r in ob.matrix_basis], [list(r) for r in ob.matrix_parent_inverse], ob.rotation_mode,
            ob.data.name if ob.data else None, sorted(ob.keys()), own)
        if ob.type == "MESH":
            co = np.empty(3 * len(ob.data.vertices))
            ob.data.vertices.foreach_get("co", co)
            put(co.tobytes(), len(ob.data.polygons), [m.name if m else None for m in ob.data.materials])
        if ob.type == "ARMATURE":
            for b in ob.data.bones:
                p = b.scan2sim
                put(b.name, [list(r) for r in b.matrix_local], b.parent.name if b.parent else None,
                    rna_dump(p), [rna_dump(d) for d in p.dofs])
            for pb in ob.pose.bones:
                put(pb.name, pb.rotation_mode, list(pb.location), list(pb.rotation_quaternion),
                    list(pb.rotation_euler), [(c.type, c.name) for c in pb.constraints])
    return h.hexdigest()


def box_mesh(name: str, size, centre):
    import trimesh
    from scan2sim.blender_addon.adapters.meshio import new_mesh_data
    tm = trimesh.creation.box(extents=size)
    ob = bpy.data.objects.new(name, new_mesh_data(name, tm.vertices, tm.faces))
    bpy.context.collection.objects.link(ob)
    ob.location = centre
    return ob


def bug_rig():
    """A body with a left and a right leg across the x = 0 plane; legs point along +y."""
    box_mesh("Body", (0.03, 0.03, 0.03), (0.0, 0.0, 0.0))
    box_mesh("LLeg", (0.01, 0.04, 0.01), (0.02, 0.03, 0.0))
    box_mesh("RLeg", (0.01, 0.04, 0.01), (-0.02, 0.03, 0.0))
    bpy.context.view_layer.update()
    bpy.ops.scan2sim.add_link(mesh="Body", rig="bug")
    for name, x in (("LLeg", 0.02), ("RLeg", -0.02)):
        bpy.ops.scan2sim.add_link(mesh=name, rig="bug", parent="Body", head=(x, 0.01, 0.0), use_head=True,
                                  tail=(x, 0.05, 0.0), use_tail=True)
    arm = bpy.data.objects["bug"]
    bpy.context.view_layer.objects.active = arm
    return arm


def build_arm_rig():
    """A three-link arm built only through the operators; returns (rig, what it means)."""
    sizes = {"Base": (0.04, 0.04, 0.02), "Upper": (0.02, 0.1, 0.02), "Lower": (0.02, 0.08, 0.02)}
    centres = {"Base": (0.0, 0.0, 0.0), "Upper": (0.0, 0.06, 0.0), "Lower": (0.0, 0.15, 0.0)}
    heads = {"Base": (0.0, 0.0, 0.0), "Upper": (0.0, 0.01, 0.0), "Lower": (0.0, 0.11, 0.0)}
    for name in sizes:
        box_mesh(name, sizes[name], centres[name])
    bpy.context.view_layer.update()
    parents = {"Base": "", "Upper": "Base", "Lower": "Upper"}
    for name in sizes:
        tail = np.asarray(heads[name]) + (0.0, 0.05, 0.0)
        assert bpy.ops.scan2sim.add_link(mesh=name, rig="arm", parent=parents[name], head=heads[name],
                                         use_head=True, tail=tail, use_tail=True) == {"FINISHED"}
    arm = bpy.data.objects["arm"]
    bpy.context.view_layer.objects.active = arm
    limits = {"Upper": [("Z", -1.0, 1.2), ("X", -0.5, 0.4)], "Lower": [("X", -0.1, 2.0)]}
    for bone, dofs in limits.items():
        arm.data.bones.active = arm.data.bones[bone]
        for axis, lo, hi in dofs:
            assert bpy.ops.scan2sim.add_dof(axis=axis, name=f"{bone}_{axis}", limited=True, lower=lo,
                                            upper=hi) == {"FINISHED"}
    arm.data.bones.active = arm.data.bones["Base"]
    bpy.ops.scan2sim.set_masses(mode="DENSITY", density=1200.0, scope="ALL")
    bpy.ops.scan2sim.set_collision(kind="BOX", scope="ALL")
    meant = {"parents": {"Upper": "Base", "Lower": "Upper"}, "heads": heads, "limits": limits,
             "masses": {n: 1200.0 * float(np.prod(s)) for n, s in sizes.items()},
             "coms": centres}
    return arm, meant


def test_operators_build_a_rig_that_exports_to_every_format_and_passes_the_reference_parsers(empty, tmp_path):
    arm, meant = build_arm_rig()
    before = fingerprint()
    files = {}
    for fmt, name in (("sdf", "arm.sdf"), ("mjcf", "arm.xml"), ("urdf", "arm.urdf"), ("json", "arm_dir")):
        assert bpy.ops.scan2sim.export_model(filepath=str(tmp_path / fmt / name), format=fmt,
                                             units="si") == {"FINISHED"}
        files[fmt] = tmp_path / fmt / name
    assert fingerprint() == before, "export changed the user's scene"
    for fmt, path in files.items():
        m = read_model(path)
        assert sorted(lk.name for lk in m.links) == ["Base", "Lower", "Upper"], fmt
        assert {j.child: j.parent for j in m.joints} == meant["parents"], fmt
        for bone, dofs in meant["limits"].items():
            j = m.parent_joint(bone)
            frame = m.link(bone).pose @ j.pose
            assert np.allclose(frame.xyz, meant["heads"][bone], atol=1e-7), (fmt, bone, frame.xyz)
            assert [d.name for d in j.dofs] == [f"{bone}_{a}" for a, _, _ in dofs], fmt
            for d, (axis, lo, hi) in zip(j.dofs, dofs):
                world = frame.rotation @ np.asarray(d.axis)
                assert np.allclose(np.abs(world), np.eye(3)["XYZ".index(axis)], atol=1e-6), (fmt, d.name, world)
                assert d.lower == pytest.approx(lo, abs=1e-6) and d.upper == pytest.approx(hi, abs=1e-6)
        for name, mass in meant["masses"].items():
            lk = m.link(name)
            assert lk.inertial.mass == pytest.approx(mass, rel=1e-5), (fmt, name)
            assert np.allclose(lk.pose.transform_point(lk.inertial.com), meant["coms"][name], atol=1e-7)
            assert lk.collisions and type(lk.collisions[0].geometry).__name__ == "Box", (fmt, name)
    positions = reference_positions({k: v for k, v in files.items() if k != "json"})
    for engine, found in positions.items():
        model = read_model(files[engine])
        for lk in model.links:
            if lk.name in found:
                assert np.allclose(found[lk.name], lk.pose.xyz, atol=1e-6), (engine, lk.name, found[lk.name])


def test_a_failed_import_leaves_the_scene_as_it_was(empty, tmp_path, sample):
    bug_rig()  # the user's own work, which a failed import must not touch
    write_model_json(sample, tmp_path / "in")
    model = read_model(tmp_path / "in")
    # The last mesh the rig is built with, cut short: reading the model does not open it, so
    # building fails part way, with the armature and the first meshes already made.
    last = [g.geometry.path for lk in model.topological_links() for g in lk.visuals
            if type(g.geometry).__name__ == "Mesh"][-1]
    data = Path(last).read_bytes()
    Path(last).write_bytes(data[: len(data) // 2])
    before = fingerprint()
    counts = {kind: len(getattr(bpy.data, kind)) for kind in ("objects", "meshes", "materials", "armatures")}
    with pytest.raises(RuntimeError, match="is truncated") as e:
        bpy.ops.scan2sim.import_model(filepath=str(tmp_path / "in" / "model.json"))
    assert "Traceback" not in str(e.value)
    assert {kind: len(getattr(bpy.data, kind)) for kind in counts} == counts
    assert fingerprint() == before


def test_imported_sample_model_exports_back_to_the_same_model(empty, tmp_path, sample):
    write_model_json(sample, tmp_path / "in")
    assert bpy.ops.scan2sim.import_model(filepath=str(tmp_path / "in" / "model.json")) == {"FINISHED"}
    arm = bpy.context.object
    assert arm.type == "ARMATURE" and len(arm.data.bones) == len(sample.links)
    files = {}
    for fmt, name in (("sdf", "s.sdf"), ("mjcf", "s.xml"), ("urdf", "s.urdf"), ("json", "s_dir")):
        units = "si" if fmt == "json" else "mm-g"
        bpy.ops.scan2sim.export_model(filepath=str(tmp_path / fmt / name), format=fmt, units=units)
        files[fmt] = tmp_path / fmt / name
        back = read_model(files[fmt])
        assert_models_equal(sample, back, rtol=1e-6,
                            compare=("tree", "dofs", "limits", "inertials", "poses", "dynamics", "muscles"))
    positions = reference_positions({k: v for k, v in files.items() if k != "json"})
    length = sample.extent() * 1e3
    root = sample.root
    for engine, found in positions.items():
        # Relative to the root: where an engine puts a free base is its own business.
        offset = found[root.name] - np.asarray(root.pose.xyz) * 1e3
        for lk in sample.links:
            j = sample.parent_joint(lk.name)
            # A URDF link frame is its joint's frame.
            frame = lk.pose @ j.pose if engine == "urdf" and j is not None else lk.pose
            if lk.name in found:
                err = np.linalg.norm(found[lk.name] - offset - np.asarray(frame.xyz) * 1e3)
                assert err <= 1e-6 * length, (engine, lk.name, err)


def test_broken_scene_is_listed_and_refuses_export_leaving_the_file_unchanged(empty, tmp_path):
    arm, _ = build_arm_rig()
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    eb = arm.data.edit_bones.new("Empty")
    eb.head, eb.tail = (0.1, 0.0, 0.0), (0.1, 0.05, 0.0)
    eb.parent = arm.data.edit_bones["Base"]
    bpy.ops.object.mode_set(mode="OBJECT")
    arm.data.bones["Empty"].scan2sim.link_name = "Lower"
    # Blender refuses parent loops itself; a parent override can still close one.
    arm.data.bones["Base"].scan2sim.parent_link = "Upper"
    before = fingerprint()
    assert bpy.ops.scan2sim.check() == {"FINISHED"}
    lint = [(i.severity, i.message, i.bone_name) for i in bpy.context.scene.scan2sim.lint]
    messages = " | ".join(m for _, m, _ in lint)
    assert any(s == "ERROR" and "cyclic parenting" in m for s, m, _ in lint), messages
    assert any(s == "ERROR" and "has no mesh" in m and b == "Empty" for s, m, b in lint), messages
    assert any(s == "ERROR" and "two links with one name" in m and "'Lower'" in m for s, m, _ in lint), messages
    jump = next(k for k, (_, m, _) in enumerate(lint) if "has no mesh" in m)
    assert bpy.ops.scan2sim.lint_jump(index=jump) == {"FINISHED"}
    assert arm.data.bones.active.name == "Empty"
    arm.data.bones.active = arm.data.bones["Base"]
    before = fingerprint()
    out = tmp_path / "broken.sdf"
    with pytest.raises(RuntimeError, match="export refused: rig 'arm' has 3 error"):
        bpy.ops.scan2sim.export_model(filepath=str(out), format="sdf")
    assert not out.exists() and not any(tmp_path.iterdir())
    assert fingerprint() == before


def test_check_list_names_missing_masses_open_meshes_zero_length_bones_limits_and_loose_meshes(empty):
    arm, _ = build_arm_rig()
    base = arm.data.bones["Base"].scan2sim
    base.mass_mode, base.mass = "MASS", 0.0
    d = arm.data.bones["Lower"].scan2sim.dofs[0]
    d.lower, d.upper = 1.0, -1.0
    lower = bpy.data.objects["Lower"]
    lower.data.polygons.foreach_set("hide", [True] + [False] * (len(lower.data.polygons) - 1))
    import bmesh
    bm = bmesh.new()
    bm.from_mesh(lower.data)
    bm.faces.ensure_lookup_table()
    bmesh.ops.delete(bm, geom=[bm.faces[0]], context="FACES_ONLY")
    bm.to_mesh(lower.data)
    bm.free()
    box_mesh("Stray", (0.01, 0.01, 0.01), (0.3, 0.0, 0.0))
    arm.scale = (1.0, 1.0, 0.0)  # flattens any bone with a z component to nothing
    bpy.context.view_layer.objects.active = arm
    bpy.ops.scan2sim.check()
    text = " | ".join(f"{i.severity}:{i.message}" for i in bpy.context.scene.scan2sim.lint)
    assert "ERROR:missing mass: link 'Base'" in text
    assert "ERROR:limits out of order: DoF 'Lower_X'" in text
    assert "ERROR:non-watertight mesh 'Lower'" in text
    assert "WARNING:unparented mesh 'Stray'" in text
    arm.scale = (1.0, 0.0, 1.0)
    bpy.ops.scan2sim.check()
    text = " | ".join(f"{i.severity}:{i.message}" for i in bpy.context.scene.scan2sim.lint)
    assert "ERROR:zero-length bone 'Base'" in text


def test_symmetry_mismatch_is_listed_and_mirror_fixes_it(empty):
    arm = bug_rig()
    arm_l = bpy.data.objects["LLeg"]
    arm.data.bones.active = arm.data.bones["LLeg"]
    bpy.ops.scan2sim.add_dof(axis="Z", name="LLeg_yaw", limited=True, lower=-0.3, upper=0.6)
    bpy.ops.scan2sim.check()
    assert any("symmetry: LLeg / RLeg have 1 and 0 DoFs" in i.message for i in bpy.context.scene.scan2sim.lint)
    assert bpy.ops.scan2sim.mirror(direction="L_TO_R") == {"FINISHED"}
    r = arm.data.bones["RLeg"].scan2sim.dofs
    assert [d.name for d in r] == ["RLeg_yaw"]
    # Mirrored across x: a yaw axis (a pseudo-vector) keeps its sign in z, limits stay.
    assert np.allclose(r[0].axis, (0.0, 0.0, 1.0)) or np.allclose(r[0].axis, (0.0, 0.0, -1.0))
    bpy.ops.scan2sim.check()
    assert not any("symmetry" in i.message for i in bpy.context.scene.scan2sim.lint)
    assert arm_l.name == "LLeg"


def test_dof_operators_keep_order_and_limit_constraints(empty):
    arm, _ = build_arm_rig()
    arm.data.bones.active = arm.data.bones["Upper"]
    pb = arm.pose.bones["Upper"]
    c = pb.constraints["scan2sim limits"]
    assert (c.use_limit_z, c.min_z, c.max_z) == (True, pytest.approx(-1.0), pytest.approx(1.2))
    assert (c.use_limit_x, c.min_x, c.max_x) == (True, pytest.approx(-0.5), pytest.approx(0.4))
    assert not c.use_limit_y and pb.lock_rotation[1]
    # DoFs apply parent side first: Z then X is R = Rz Rx, Blender's Euler 'XZY' (x first, as a matrix last).
    assert pb.rotation_mode == "YXZ"
    p = arm.data.bones["Upper"].scan2sim
    p.active_dof = 1
    bpy.ops.scan2sim.move_dof(direction="UP")
    assert [d.name for d in p.dofs] == ["Upper_X", "Upper_Z"] and pb.rotation_mode == "YZX"
    bpy.ops.scan2sim.remove_dof()
    assert [d.name for d in p.dofs] == ["Upper_Z"]
    with pytest.raises(RuntimeError, match="has no DoFs"):
        arm.data.bones.active = arm.data.bones["Base"]
        bpy.ops.scan2sim.remove_dof()


def test_posed_rig_matches_the_model_kinematics(empty, tmp_path, sample):
    """Euler order and signs of the shown limits agree with the Model's DoF order."""
    from scan2sim.blender_addon.adapters.frames import matrix_np
    from scan2sim.exporters.transforms import axis_angle_matrix
    from scan2sim.blender_addon.adapters.scene import build_scene
    arm = build_scene(sample)
    name = "LFCoxa"
    j = sample.parent_joint(name)
    q = [0.3, -0.2, 0.5]
    pb = arm.pose.bones[name]
    from scan2sim.blender_addon.adapters.limits import _channels
    chans = _channels(arm.data.bones[name], "hinge")
    euler = [0.0, 0.0, 0.0]
    for (letter, sign, d), angle in zip(chans, q):
        euler["XYZ".index(letter)] = sign * angle
    for c in list(pb.constraints):
        pb.constraints.remove(c)
    pb.rotation_euler = euler
    bpy.context.view_layer.update()
    frame = (sample.link(name).pose @ j.pose).matrix
    r = np.eye(3)
    for d, angle in zip(j.dofs, q):
        r = r @ axis_angle_matrix(d.axis, angle)
    expected = frame[:3, :3] @ r
    posed = matrix_np(arm.matrix_world) @ matrix_np(pb.matrix)
    bone_in_joint = np.linalg.inv(frame) @ (matrix_np(arm.matrix_world) @ matrix_np(arm.data.bones[name].matrix_local))
    assert np.allclose(posed[:3, :3] @ bone_in_joint[:3, :3].T, expected, atol=1e-5)


def test_gather_reads_evaluated_rest_pose_with_nonuniform_scale_and_offsets(empty, tmp_path):
    from scan2sim.blender_addon.adapters.gather import GatherSettings, gather_model
    from scan2sim.blender_addon.adapters.meshio import load_mesh_file
    arm, _ = build_arm_rig()
    arm.location = (0.5, -0.2, 0.1)
    arm.rotation_euler = (0.3, 0.0, 0.7)
    lower = bpy.data.objects["Lower"]
    lower.scale = (1.5, 0.7, 2.0)
    lower.rotation_euler = (0.2, 0.4, 0.0)
    mod = lower.modifiers.new("bevel", "BEVEL")
    mod.width = 0.001
    arm.pose.bones["Upper"].rotation_euler = (0.4, 0.0, 0.9)
    bpy.context.view_layer.update()
    dg = bpy.context.evaluated_depsgraph_get()
    # The rest-pose world vertices of the evaluated mesh: pose undone by hand.
    arm.pose.bones["Upper"].rotation_euler = (0.0, 0.0, 0.0)
    bpy.context.view_layer.update()
    ev = lower.evaluated_get(bpy.context.evaluated_depsgraph_get())
    me = ev.to_mesh()
    world = np.array([list(ev.matrix_world @ v.co) for v in me.vertices])
    ev.to_mesh_clear()
    arm.pose.bones["Upper"].rotation_euler = (0.4, 0.0, 0.9)
    bpy.context.view_layer.update()
    before = fingerprint()
    model = gather_model(arm, GatherSettings(tmp_path), bpy.context.evaluated_depsgraph_get())
    assert fingerprint() == before
    lk = model.link("Lower")
    verts, _ = load_mesh_file(lk.visuals[0].geometry.path)
    exported = verts @ lk.pose.rotation.T + lk.pose.xyz
    assert len(verts) == len(world) > 8  # the bevel (an evaluated modifier) is in
    d = np.linalg.norm(exported[:, None, :] - world[None, :, :], axis=2).min(axis=1)
    assert d.max() < 1e-6, d.max()
    assert dg is not None


def test_link_names_survive_renames(empty, tmp_path):
    arm, _ = build_arm_rig()
    uid = arm.data.bones["Upper"].scan2sim.uid
    arm.data.bones["Upper"].name = "Upper.001"
    bpy.data.objects["Upper"].name = "Upper.001"
    assert arm.data.bones["Upper.001"].scan2sim.uid == uid
    bpy.ops.scan2sim.export_model(filepath=str(tmp_path / "m"), format="json")
    m = read_model(tmp_path / "m")
    assert sorted(lk.name for lk in m.links) == ["Base", "Lower", "Upper"]


class RnaCheckedLayout:
    """A stand-in for UILayout (headless Blender has no window, so no real one):
    every property, operator and list a panel names is looked up in Blender's
    real RNA, so a typo or a stale name fails the test."""

    def __init__(self, log):
        self.log = log
        self.enabled = True
        self.active = True

    def _sub(self, *a, **k):
        return RnaCheckedLayout(self.log)

    row = column = box = split = column_flow = _sub

    def label(self, text="", icon="NONE", **k):
        self.log.append(("label", text))

    def prop(self, data, name, **k):
        assert name in data.bl_rna.properties, f"{type(data).__name__} has no property {name!r}"
        self.log.append(("prop", name))

    def operator(self, idname, **k):
        mod, op = idname.split(".")
        rna = getattr(getattr(bpy.ops, mod), op).get_rna_type()
        self.log.append(("operator", idname))
        return _OpProps(rna)

    def operator_menu_enum(self, idname, prop, **k):
        props = self.operator(idname)
        assert prop in props._rna.properties, f"{idname} has no enum {prop!r}"

    def template_list(self, list_type, list_id, data, prop, active_data, active_prop, **k):
        assert hasattr(bpy.types, list_type), f"UIList {list_type} is not registered"
        assert prop in data.bl_rna.properties and active_prop in active_data.bl_rna.properties
        ul = getattr(bpy.types, list_type)
        for i, item in enumerate(getattr(data, prop)):
            ul.draw_item(None, None, self, data, item, 0, active_data, active_prop, i)
        self.log.append(("list", list_type))


class _OpProps:
    def __init__(self, rna):
        object.__setattr__(self, "_rna", rna)

    def __setattr__(self, name, value):
        assert name in self._rna.properties, f"operator {self._rna.identifier} has no property {name!r}"


class _PanelSelf:
    def __init__(self, log):
        self.layout = RnaCheckedLayout(log)


def draw_all_panels():
    from scan2sim.blender_addon.ui.panels import CLASSES
    out = {}
    for cls in CLASSES:
        if issubclass(cls, bpy.types.Panel):
            assert getattr(bpy.types, cls.__name__) is cls
            log = []
            cls.draw(_PanelSelf(log), bpy.context)
            out[cls.bl_label] = log
    return out


def test_every_panel_draws_for_empty_partial_and_complete_rigs(empty, tmp_path, sample):
    empty_logs = draw_all_panels()
    assert set(empty_logs) == {"Import", "Rig", "Physics", "Muscles", "Check", "Export", "Simulate"}
    assert ("label", "Select a rig (armature) or a mesh to rig") in empty_logs["Rig"]
    box_mesh("Part", (0.01, 0.01, 0.01), (0.0, 0.0, 0.0))
    bpy.ops.scan2sim.add_link(mesh="Part", rig="partial")
    arm = bpy.data.objects["partial"]
    bpy.context.view_layer.objects.active = arm
    arm.data.bones.active = None
    partial = draw_all_panels()
    assert ("label", "Make a bone active to edit its joint") in partial["Rig"]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    write_model_json(sample, tmp_path / "in")
    bpy.ops.scan2sim.import_model(filepath=str(tmp_path / "in" / "model.json"))
    arm = bpy.context.object
    arm.data.bones.active = arm.data.bones["LFCoxa"]
    bpy.ops.scan2sim.check()
    box_mesh("Loose", (0.01, 0.01, 0.01), (0.0, 0.0, 0.0))
    bpy.ops.scan2sim.check()
    bpy.context.view_layer.objects.active = arm
    bpy.ops.scan2sim.add_muscle(name="m")
    bpy.ops.scan2sim.add_muscle_point()
    complete = draw_all_panels()
    assert ("list", "SCAN2SIM_UL_muscle_points") in complete["Muscles"] and ("prop", "kind") in complete["Muscles"]
    assert ("prop", "lower") in complete["Rig"] and ("list", "SCAN2SIM_UL_dofs") in complete["Rig"]
    assert ("list", "SCAN2SIM_UL_lint") in complete["Check"]
    assert ("operator", "scan2sim.simulate") in complete["Simulate"]


REAL_LAYOUT_SCRIPT = r"""
import json, os, sys, traceback, types
import bpy
from scan2sim.blender_addon import addon
from scan2sim.blender_addon.ui.panels import CLASSES
addon.register("scan2sim_test")
state, model = sys.argv[1], sys.argv[2]
C = bpy.context
if state == "partial":
    bpy.ops.mesh.primitive_cube_add(size=0.01)
    bpy.ops.scan2sim.add_link(mesh=C.object.name, rig="partial")
    arm = bpy.data.objects["partial"]
    C.view_layer.objects.active = arm
    arm.data.bones.active = None
elif state == "complete":
    bpy.ops.scan2sim.import_model(filepath=model)
    arm = C.object
    arm.data.bones.active = arm.data.bones["LFCoxa"]
    bpy.ops.scan2sim.check()
    bpy.ops.scan2sim.add_muscle(name="m")
    bpy.ops.scan2sim.add_muscle_point()
    s = C.scene.scan2sim
    s.sim_status, s.sim_progress, s.log_path = "running", 0.4, "/tmp/run.h5"
results = {"items": 0}


def counting(draw_item):
    # Blender passes a Python callback as many arguments as its signature names.
    def counted(self, context, layout, data, item, icon, active_data, active_propname, index=0):
        results["items"] += 1
        return draw_item(self, context, layout, data, item, icon, active_data, active_propname, index)
    return counted


for ul in (bpy.types.SCAN2SIM_UL_dofs, bpy.types.SCAN2SIM_UL_lint, bpy.types.SCAN2SIM_UL_muscles,
           bpy.types.SCAN2SIM_UL_muscle_points):
    ul.draw_item = counting(ul.draw_item)


def draw(menu, context):
    # A popup menu's layout is a real UILayout, even in background mode, but showing the
    # popup afterwards crashes a windowless Blender: report and leave from inside draw.
    for cls in CLASSES:
        if issubclass(cls, bpy.types.Panel):
            try:
                cls.draw(types.SimpleNamespace(layout=menu.layout.column()), context)
                results[cls.bl_label] = "ok"
            except Exception:
                results[cls.bl_label] = traceback.format_exc()
    # File > Import and Export: the entries scan2sim added to Blender's own menus.
    from scan2sim.blender_addon.ui import menus
    for where, menu_type, ours in (("File > Import", bpy.types.TOPBAR_MT_file_import, menus.draw_import),
                                   ("File > Export", bpy.types.TOPBAR_MT_file_export, menus.draw_export)):
        try:
            assert ours in menu_type._dyn_ui_initialize(), f"not in {where}"
            ours(types.SimpleNamespace(layout=menu.layout.column()), context)
            results[where] = "ok"
        except Exception:
            results[where] = traceback.format_exc()
    print("RESULT " + json.dumps(results), flush=True)
    sys.stderr.flush()
    os._exit(0)


# The panels' home, the 3D view's sidebar region: a UI list needs a region to draw in.
win = C.window_manager.windows[0]
area = next(a for a in win.screen.areas if a.type == "VIEW_3D")
with C.temp_override(window=win, area=area, region=next(r for r in area.regions if r.type == "UI")):
    C.window_manager.popup_menu(draw, title="scan2sim")
print("the popup did not draw", flush=True)
os._exit(3)
"""


@pytest.mark.parametrize("state", ["empty", "partial", "complete"])
def test_every_panel_draws_into_blenders_own_layout(tmp_path, sample, state):
    """Blender's real UILayout (from a popup menu) runs every panel's draw: operator property
    assignments, enum values, icon names and keyword arguments are checked by Blender itself,
    and a property or operator it cannot find is reported in its output (which must stay clean)."""
    write_model_json(sample, tmp_path / "in")
    r = subprocess.run([sys.executable, "-c", REAL_LAYOUT_SCRIPT, state, str(tmp_path / "in" / "model.json")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "RESULT " in r.stdout, f"{r.returncode}\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    results = json.loads(r.stdout.rsplit("RESULT ", 1)[1])
    items = results.pop("items")
    assert set(results) == {"Import", "Rig", "Physics", "Muscles", "Check", "Export", "Simulate", "File > Import",
                            "File > Export"}
    assert all(v == "ok" for v in results.values()), results
    # The complete rig's DoF list (LFCoxa: 3 DoFs), the check list's line and the muscle and its
    # point draw through Blender's UIList.
    assert (items >= 6) if state == "complete" else (items == 0), items
    # Blender's layout does not raise for a name it cannot find: it prints (to stdout) and draws a stub.
    said = r.stdout + r.stderr
    for complaint in ("property not found", "unknown operator", "Traceback", "Error:"):
        assert complaint not in said, said[-3000:]
