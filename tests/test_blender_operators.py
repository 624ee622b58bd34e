"""Operators in real Blender (bpy, background): mirroring slide and hinge DoFs,
making the current pose the zero pose, the centre-of-mass and inertia overlay,
and the decomposition and capsule collision kinds through to the written files."""

from __future__ import annotations

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from test_blender_addon import box_mesh, bug_rig, build_arm_rig, reference_positions  # noqa: E402

from scan2sim.exporters.formats import read_model  # noqa: E402

pytestmark = pytest.mark.blender


def world_motion(model, link: str) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """Per DoF: (type, the world displacement or rotation vector at the lower and at the upper limit)."""
    j = model.parent_joint(link)
    r = (model.link(link).pose @ j.pose).rotation
    return [(d.type, r @ np.asarray(d.axis) * d.lower, r @ np.asarray(d.axis) * d.upper) for d in j.dofs]


def test_mirror_maps_slides_as_vectors_and_hinges_as_pseudovectors(empty, tmp_path):
    arm = bug_rig()
    arm.data.bones.active = arm.data.bones["LLeg"]
    # Bone axes of LLeg (y along the leg): X is world x (sideways), Y world y, Z world z.
    bpy.ops.scan2sim.add_dof(type="slide", axis="X", name="LLeg_out", limited=True, lower=0.0, upper=0.004)
    bpy.ops.scan2sim.add_dof(type="slide", axis="Y", name="LLeg_fwd", limited=True, lower=-0.001, upper=0.003)
    bpy.ops.scan2sim.add_dof(type="hinge", axis="Z", name="LLeg_yaw", limited=True, lower=-0.2, upper=0.7)
    # The right leg already has a sideways slide pointing the other way: mirror keeps the user's axis.
    arm.data.bones.active = arm.data.bones["RLeg"]
    bpy.ops.scan2sim.add_dof(type="slide", axis="X", name="RLeg_out")
    bpy.ops.scan2sim.set_masses(mode="DENSITY", density=1000.0, scope="ALL")
    r_x_before = np.array(arm.data.bones["RLeg"].scan2sim.dofs[0].axis)
    assert bpy.ops.scan2sim.mirror(direction="L_TO_R") == {"FINISHED"}
    r = arm.data.bones["RLeg"].scan2sim.dofs
    assert [d.name for d in r] == ["RLeg_out", "RLeg_fwd", "RLeg_yaw"]
    assert np.allclose(r[0].axis, r_x_before), "mirror turned the user's axis around"
    bpy.ops.scan2sim.export_model(filepath=str(tmp_path / "bug"), format="json")
    m = read_model(tmp_path / "bug")
    reflect = np.diag([-1.0, 1.0, 1.0])
    for (kind, lo, hi), (kind_r, lo_r, hi_r) in zip(world_motion(m, "LLeg"), world_motion(m, "RLeg")):
        assert kind == kind_r
        # Slides: the mirror image of the reachable displacements. Hinges: a rotation vector is a
        # pseudo-vector, the mirror image with its sign flipped (det = -1).
        image = [reflect @ lo, reflect @ hi] if kind == "slide" else [-reflect @ lo, -reflect @ hi]
        got = sorted([lo_r, hi_r], key=lambda v: tuple(np.round(v, 9)))
        want = sorted(image, key=lambda v: tuple(np.round(v, 9)))
        assert np.allclose(got, want, atol=1e-7), (kind, got, want)
    # Outward is outward on both sides: +x on the left, -x on the right, over the same range.
    out_l, out_r = world_motion(m, "LLeg")[0], world_motion(m, "RLeg")[0]
    assert out_l[2][0] == pytest.approx(0.004, abs=1e-7) and min(out_r[1][0], out_r[2][0]) == pytest.approx(
        -0.004, abs=1e-7)
    bpy.ops.scan2sim.check()
    assert not any("symmetry" in i.message for i in bpy.context.scene.scan2sim.lint)


def test_zero_pose_apply_makes_the_pose_the_rest_and_keeps_meshes_in_place(empty, tmp_path):
    from scan2sim.blender_addon.adapters.frames import matrix_np
    arm, meant = build_arm_rig()
    pb = arm.pose.bones["Upper"]
    pb.rotation_mode = "XYZ"
    pb.rotation_euler = (0.0, 0.0, 0.5)
    bpy.context.view_layer.update()
    worlds = {n: matrix_np(bpy.data.objects[n].matrix_world) for n in ("Base", "Upper", "Lower")}
    meshes = {n: np.array([v.co[:] for v in bpy.data.objects[n].data.vertices]) for n in worlds}
    posed_lower_head = (matrix_np(arm.matrix_world) @ matrix_np(arm.pose.bones["Lower"].matrix))[:3, 3]
    assert bpy.ops.scan2sim.zero_pose(mode="APPLY") == {"FINISHED"}
    bpy.context.view_layer.update()
    for b in arm.pose.bones:
        assert np.allclose(matrix_np(b.matrix_basis), np.eye(4), atol=1e-6), b.name
    for n, w in worlds.items():
        assert np.allclose(matrix_np(bpy.data.objects[n].matrix_world), w, atol=1e-6), n
        assert np.array_equal(np.array([v.co[:] for v in bpy.data.objects[n].data.vertices]), meshes[n])
        assert bpy.data.objects[n].parent_bone == n
    rest_lower_head = (matrix_np(arm.matrix_world) @ matrix_np(arm.data.bones["Lower"].matrix_local))[:3, 3]
    assert np.allclose(rest_lower_head, posed_lower_head, atol=1e-7)
    bpy.ops.scan2sim.export_model(filepath=str(tmp_path / "posed"), format="json")
    m = read_model(tmp_path / "posed")
    lower = m.link("Lower")
    assert np.allclose((lower.pose @ m.parent_joint("Lower").pose).xyz, posed_lower_head, atol=1e-7)
    assert np.allclose(lower.pose.transform_point(lower.inertial.com), worlds["Lower"][:3, 3], atol=1e-7)
    assert np.linalg.norm(posed_lower_head - np.asarray(meant["heads"]["Lower"])) > 0.01
    # RESET after a new pose: back to the (new) zero pose.
    pb.rotation_euler = (0.3, 0.0, 0.0)
    bpy.ops.scan2sim.zero_pose(mode="RESET")
    assert tuple(pb.rotation_euler) == (0.0, 0.0, 0.0)


def test_show_inertia_draws_com_and_equivalent_ellipsoids_and_toggles_off(empty):
    from scan2sim.blender_addon.adapters.frames import matrix_np
    arm, meant = build_arm_rig()
    sizes = {"Base": (0.04, 0.04, 0.02), "Upper": (0.02, 0.1, 0.02), "Lower": (0.02, 0.08, 0.02)}
    before = {o.name for o in bpy.data.objects}
    meshes_before = {m.name for m in bpy.data.meshes}
    assert bpy.ops.scan2sim.show_inertia() == {"FINISHED"}
    coll = bpy.data.collections["scan2sim overlays (arm)"]
    shown = {o.name: o for o in coll.objects}
    assert set(shown) == {"inertia Base", "inertia Upper", "inertia Lower", "centre of mass"}
    masses = meant["masses"]
    com = sum(masses[n] * np.asarray(meant["coms"][n]) for n in masses) / sum(masses.values())
    assert np.allclose(shown["centre of mass"].location, com, atol=1e-7)
    for name, size in sizes.items():
        m = matrix_np(shown[f"inertia {name}"].matrix_world)
        assert np.allclose(m[:3, 3], meant["coms"][name], atol=1e-7), name
        # A uniform box of edges a, b, c has the principal moments of the ellipsoid of
        # semi-axes sqrt(5/12) a, ...: the unit sphere scaled by those.
        semi = np.sort(np.linalg.norm(m[:3, :3], axis=0))
        assert np.allclose(semi, np.sort(np.sqrt(5 / 12) * np.asarray(size)), rtol=1e-4), (name, semi)
        assert shown[f"inertia {name}"].scan2sim.role == "IGNORE"
    assert bpy.ops.scan2sim.show_inertia() == {"FINISHED"}
    assert "scan2sim overlays (arm)" not in bpy.data.collections
    assert {o.name for o in bpy.data.objects} == before
    assert {m.name for m in bpy.data.meshes} == meshes_before, "the ellipsoids' mesh was left behind"


def two_part_rig():
    """One link whose mesh is two separate boxes, one link with a long box."""
    import trimesh
    from scan2sim.blender_addon.adapters.meshio import new_mesh_data
    a = trimesh.creation.box(extents=(0.02, 0.02, 0.02))
    b = trimesh.creation.box(extents=(0.01, 0.01, 0.03))
    b.apply_translation((0.04, 0.0, 0.0))
    both = trimesh.util.concatenate([a, b])
    ob = bpy.data.objects.new("Pair", new_mesh_data("Pair", both.vertices, both.faces))
    bpy.context.collection.objects.link(ob)
    box_mesh("Rod", (0.01, 0.1, 0.01), (0.0, 0.07, 0.0))
    bpy.context.view_layer.update()
    bpy.ops.scan2sim.add_link(mesh="Pair", rig="kinds")
    bpy.ops.scan2sim.add_link(mesh="Rod", rig="kinds", parent="Pair", head=(0.0, 0.02, 0.0), use_head=True,
                              tail=(0.0, 0.06, 0.0), use_tail=True)
    arm = bpy.data.objects["kinds"]
    bpy.context.view_layer.objects.active = arm
    arm.data.bones.active = arm.data.bones["Rod"]
    bpy.ops.scan2sim.add_dof(axis="X", name="rod_pitch", limited=True, lower=-1.0, upper=1.0)
    bpy.ops.scan2sim.set_masses(mode="DENSITY", density=1000.0, scope="ALL")
    return arm


def test_decomposition_and_capsule_collisions_reach_the_files_and_the_engines(empty, tmp_path):
    from scan2sim.blender_addon.adapters.meshio import load_mesh_file
    arm = two_part_rig()
    for bone, kind in (("Pair", "DECOMPOSITION"), ("Rod", "CAPSULE")):
        for b in arm.data.bones:
            # Selection lives on the pose bone from Blender 5.0, on the bone before.
            pb = arm.pose.bones[b.name]
            setattr(pb if hasattr(pb, "select") else b, "select", b.name == bone)
        arm.data.bones.active = arm.data.bones[bone]
        assert bpy.ops.scan2sim.set_collision(kind=kind, scope="SELECTED") == {"FINISHED"}
    assert arm.data.bones["Pair"].scan2sim.collision == "DECOMPOSITION"
    assert arm.data.bones["Rod"].scan2sim.collision == "CAPSULE"
    files = {}
    for fmt, name in (("sdf", "k.sdf"), ("mjcf", "k.xml"), ("json", "k_dir")):
        assert bpy.ops.scan2sim.export_model(filepath=str(tmp_path / fmt / name), format=fmt) == {"FINISHED"}
        files[fmt] = tmp_path / fmt / name
    for fmt, path in files.items():
        m = read_model(path)
        pair = m.link("Pair")
        hulls = [c for c in pair.collisions]
        assert len(hulls) == 2 and all(type(c.geometry).__name__ == "Mesh" for c in hulls), (fmt, hulls)
        import trimesh
        volumes = []
        for c in hulls:
            v, t = load_mesh_file(c.geometry.path, c.geometry.scale)
            hull = trimesh.Trimesh(v, t)
            assert hull.is_watertight and hull.is_convex, fmt
            volumes.append(hull.volume)
        assert sorted(volumes) == pytest.approx(sorted([0.01 * 0.01 * 0.03, 0.02 ** 3]), rel=1e-5), fmt
        rod = m.link("Rod")
        (cap,) = rod.collisions
        g = cap.geometry
        assert type(g).__name__ == "Capsule", fmt
        assert g.radius == pytest.approx(0.005, rel=1e-5) and g.length == pytest.approx(0.09, rel=1e-5), fmt
        axis = (rod.pose @ cap.pose).rotation[:, 2]
        assert np.allclose(np.abs(axis), (0.0, 1.0, 0.0), atol=1e-6), (fmt, axis)
        assert np.allclose((rod.pose @ cap.pose).xyz, (0.0, 0.07, 0.0), atol=1e-7), fmt
    positions = reference_positions({k: v for k, v in files.items() if k != "json"})
    for engine, found in positions.items():
        assert set(found) >= {"Pair", "Rod"}, engine


def test_hull_of_a_non_convex_mesh_keeps_check_inertia_and_export_working(empty, tmp_path):
    """A hull of an L-shaped link: its inner corner lies inside the hull, which bmesh once
    reported twice and every later Check, Show inertia and Export failed on."""
    import trimesh
    from scan2sim.blender_addon.adapters.meshio import load_mesh_file, new_mesh_data
    a = trimesh.creation.box(extents=(0.04, 0.01, 0.01))
    b = trimesh.creation.box(extents=(0.01, 0.04, 0.01))
    b.apply_translation((-0.015, 0.015, 0.0))
    ell = trimesh.util.concatenate([a, b])
    rng = np.random.default_rng(3)
    inner = rng.uniform(-0.004, 0.004, (30, 3))  # points well inside, as a scan's inner surface gives
    verts = np.vstack([ell.vertices, inner])
    ob = bpy.data.objects.new("Ell", new_mesh_data("Ell", verts, ell.faces))
    bpy.context.collection.objects.link(ob)
    bpy.context.view_layer.update()
    bpy.ops.scan2sim.add_link(mesh="Ell", rig="ell")
    arm = bpy.data.objects["ell"]
    bpy.context.view_layer.objects.active = arm
    arm.data.bones.active = arm.data.bones["Ell"]
    bpy.ops.scan2sim.set_masses(mode="DENSITY", density=1000.0, scope="ALL")
    assert bpy.ops.scan2sim.set_collision(kind="HULL", scope="ALL") == {"FINISHED"}
    assert bpy.ops.scan2sim.check() == {"FINISHED"}
    assert bpy.ops.scan2sim.show_inertia() == {"FINISHED"}
    assert bpy.ops.scan2sim.export_model(filepath=str(tmp_path / "ell.sdf"), format="sdf") == {"FINISHED"}
    (c,) = read_model(tmp_path / "ell.sdf").link("Ell").collisions
    hull = trimesh.Trimesh(*load_mesh_file(c.geometry.path, c.geometry.scale))
    assert hull.is_watertight and hull.is_convex
    assert hull.volume == pytest.approx(trimesh.convex.convex_hull(verts).volume, rel=1e-6)


def test_mirror_keeps_an_on_axis_dof_on_its_axis(empty):
    """Legs pointing out and down at an angle (bone frames not along the world axes): the
    mirror image of a DoF along a bone axis is along the same bone axis on the other side,
    exactly, not off it by float noise."""
    box_mesh("Body", (0.03, 0.03, 0.03), (0.0, 0.0, 0.0))
    box_mesh("LLeg", (0.01, 0.01, 0.01), (0.03, 0.03, -0.01))
    box_mesh("RLeg", (0.01, 0.01, 0.01), (-0.03, 0.03, -0.01))
    bpy.context.view_layer.update()
    bpy.ops.scan2sim.add_link(mesh="Body", rig="splay")
    for name, x in (("LLeg", 0.01), ("RLeg", -0.01)):
        bpy.ops.scan2sim.add_link(mesh=name, rig="splay", parent="Body", head=(x, 0.01, 0.0), use_head=True,
                                  tail=(3.7 * x, 0.047, -0.023), use_tail=True)
    arm = bpy.data.objects["splay"]
    bpy.context.view_layer.objects.active = arm
    arm.data.bones.active = arm.data.bones["LLeg"]
    for kind, axis in (("hinge", "X"), ("hinge", "Z"), ("slide", "Y")):
        bpy.ops.scan2sim.add_dof(type=kind, axis=axis, name=f"LLeg_{kind}_{axis}", limited=True, lower=-0.1,
                                 upper=0.2)
    assert bpy.ops.scan2sim.mirror(direction="L_TO_R") == {"FINISHED"}
    for d in arm.data.bones["RLeg"].scan2sim.dofs:
        assert sorted(abs(c) for c in d.axis) == [0.0, 0.0, 1.0], (d.name, tuple(d.axis))


def test_export_units_follow_what_mujoco_takes(empty, tmp_path, sample):
    """The add-on exports as `scan2sim convert` does: an insect's MJCF in mm-g by default
    (MuJoCo refuses it in SI), its SDF in SI."""
    from scan2sim.exporters.model_json import write_model_json
    write_model_json(sample, tmp_path / "in")
    assert bpy.ops.scan2sim.import_model(filepath=str(tmp_path / "in" / "model.json")) == {"FINISHED"}
    assert bpy.ops.scan2sim.export_model(filepath=str(tmp_path / "o" / "insect.xml")) == {"FINISHED"}
    assert bpy.ops.scan2sim.export_model(filepath=str(tmp_path / "s" / "insect.sdf")) == {"FINISHED"}
    xml, sdf = read_model(tmp_path / "o" / "insect.xml"), read_model(tmp_path / "s" / "insect.sdf")
    assert xml.meta["source_units"] == "mm-g" and sdf.meta["source_units"] == "si"
    assert xml.total_mass() == pytest.approx(sample.total_mass(), rel=1e-6)
