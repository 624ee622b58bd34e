"""Muscles in real Blender (bpy, background): a model's muscles and wrap surfaces
survive import and export whole (laws, constants, conditional and moving points,
wraps), and the authoring operators add, move and remove path points on bones, draw
each muscle as a curve that follows the posed rig, and say what is wrong in one
sentence."""

from __future__ import annotations

import copy

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from test_blender_addon import bug_rig  # noqa: E402

from scan2sim.exporters.formats import read_model  # noqa: E402
from scan2sim.exporters.model import Coupling, Curve, Muscle, MusclePoint, PathWrap, WrapSurface  # noqa: E402
from scan2sim.exporters.model_json import muscle_to_dict, wrap_to_dict, write_model_json  # noqa: E402
from scan2sim.exporters.transforms import Pose  # noqa: E402

pytestmark = pytest.mark.blender


def with_muscles(sample):
    """The sample insect with a Thelen muscle (a conditional and a moving point, a
    wrap) and a Millard muscle (curve constants), over its first two links."""
    model = copy.deepcopy(sample)
    a, b = model.links[0].name, model.links[1].name
    dof = model.dofs[0].name
    model.wrap_surfaces = [WrapSurface("knob", a, "cylinder", (0.0004, 0.002), Pose((0.0, 0.0005, 0.0)), "+x"),
                           WrapSurface("ring", b, "torus", (0.0002, 0.0006))]
    model.muscles = [
        Muscle("flexor", [MusclePoint(a, (0.0001, 0.0002, 0.0003)),
                          MusclePoint(a, (0.0002, 0.0, 0.0), dof, (-0.5, 0.5)),
                          MusclePoint(b, (0.0, 0.0001, 0.0),
                                      motion=(Coupling(Curve("linear", (1e-4, 0.0)), dof), None, None))],
               2.5e-3, 4e-4, 2e-4, 0.1, 8.0, [PathWrap("knob", (0, 1))], "thelen2003", "elastic", 0.015, 0.05,
               {"FmaxTendonStrain": 0.05}),
        Muscle("extensor", [MusclePoint(a, (-0.0001, 0.0, 0.0)), MusclePoint(b, (-0.0001, 0.0002, 0.0))],
               1.5e-3, 3e-4, 1e-4, kind="millard2012", tendon="rigid",
               parameters={"fiber_damping": 0.05, "ForceVelocityCurve.isometric_slope": 4.0}),
    ]
    return model


def test_muscles_and_wraps_survive_import_and_export(empty, tmp_path, sample):
    model = with_muscles(sample)
    write_model_json(model, tmp_path / "in")
    assert bpy.ops.scan2sim.import_model(filepath=str(tmp_path / "in" / "model.json")) == {"FINISHED"}
    arm = bpy.context.object
    assert [m.name for m in arm.scan2sim_rig.muscles] == ["flexor", "extensor"]
    assert bpy.ops.scan2sim.export_model(filepath=str(tmp_path / "out"), format="json", units="si") == {"FINISHED"}
    back = read_model(tmp_path / "out")
    assert len(back.muscles) == 2
    for ours, theirs in zip(model.muscles, back.muscles):
        a, b = muscle_to_dict(ours), muscle_to_dict(theirs)
        pa, pb = a.pop("points"), b.pop("points")
        assert a.keys() == b.keys()
        for key in a:
            if isinstance(a[key], float):
                assert b[key] == pytest.approx(a[key], rel=1e-6), key
            else:
                assert b[key] == a[key], key
        assert len(pa) == len(pb)
        for p, q in zip(pa, pb):
            np.testing.assert_allclose(q.pop("position"), p.pop("position"), rtol=1e-6, atol=1e-12)
            assert q == p
    assert [wrap_to_dict(w)["name"] for w in back.wrap_surfaces] == ["knob", "ring"]
    for w, v in zip(model.wrap_surfaces, back.wrap_surfaces):
        assert (v.link, v.shape, v.quadrant) == (w.link, w.shape, w.quadrant)
        np.testing.assert_allclose(v.dimensions, w.dimensions, rtol=1e-9)
        np.testing.assert_allclose(v.pose.xyz, w.pose.xyz, atol=1e-12)
    # Drawn on a posed rig: one curve per muscle, one mesh per wrap surface (where the
    # surface is at rest once the rig is at rest), none of them in the export.
    pb = arm.pose.bones[model.links[1].name]
    pb.rotation_mode = "XYZ"
    pb.rotation_euler = (0.3, 0.2, 0.1)
    bpy.context.view_layer.update()
    assert bpy.ops.scan2sim.draw_muscles() == {"FINISHED"}
    pb.rotation_euler = (0.0, 0.0, 0.0)
    bpy.context.view_layer.update()
    ring = next(ob for ob in arm.children_recursive if ob.get("scan2sim_name") == "ring")
    link = back.link(model.links[1].name)
    at_rest = np.array(arm.matrix_world) @ link.pose.matrix @ back.wrap_surfaces[1].pose.matrix
    np.testing.assert_allclose(np.array(ring.matrix_world), at_rest, atol=1e-6)
    shown = {ob.get("scan2sim_name"): ob.type for ob in arm.children if ob.get("scan2sim_display")}
    assert shown == {"flexor": "CURVE", "extensor": "CURVE", "knob": "MESH", "ring": "MESH"}
    assert bpy.ops.scan2sim.export_model(filepath=str(tmp_path / "again"), format="json", units="si") == {"FINISHED"}
    again = read_model(tmp_path / "again")
    assert [len(lk.visuals) for lk in again.links] == [len(lk.visuals) for lk in back.links]


def curve_points(ob) -> np.ndarray:
    """The drawn curve's points in the world, as the posed rig moves them (its hooks
    applied): the centres of the evaluated bevel's rings at its ends."""
    dg = bpy.context.evaluated_depsgraph_get()
    ev = ob.evaluated_get(dg)
    me = ev.to_mesh()
    verts = np.array([tuple(v.co) for v in me.vertices])
    ev.to_mesh_clear()
    mw = np.array(ob.matrix_world)
    return verts @ mw[:3, :3].T + mw[:3, 3]


def test_operators_author_a_muscle_on_the_rig(empty, tmp_path):
    arm = bug_rig()
    cursor = bpy.context.scene.cursor
    assert bpy.ops.scan2sim.add_muscle(name="lift") == {"FINISHED"}
    rig = arm.scan2sim_rig
    arm.data.bones.active = arm.data.bones["Body"]
    cursor.location = (0.012, 0.0, 0.004)
    assert bpy.ops.scan2sim.add_muscle_point() == {"FINISHED"}
    arm.data.bones.active = arm.data.bones["LLeg"]
    cursor.location = (0.02, 0.04, 0.004)
    assert bpy.ops.scan2sim.add_muscle_point() == {"FINISHED"}
    m = rig.muscles["lift"]
    assert [p.link_uid for p in m.points] == [arm.data.bones["Body"].scan2sim.uid, arm.data.bones["LLeg"].scan2sim.uid]
    (curve,) = [ob for ob in arm.children if ob.get("scan2sim_display") == "muscle"]
    assert len(curve.data.splines[0].points) == 2
    ends = curve_points(curve)
    assert np.linalg.norm(ends - (0.02, 0.04, 0.004), axis=1).min() < 5e-4

    # The exported model has the points where they were put, in each link's frame.
    assert bpy.ops.scan2sim.export_model(filepath=str(tmp_path / "m"), format="json", units="si") == {"FINISHED"}
    model = read_model(tmp_path / "m")
    (mu,) = model.muscles
    for pt, world in zip(mu.points, ((0.012, 0.0, 0.004), (0.02, 0.04, 0.004))):
        lk = model.link(pt.link)
        np.testing.assert_allclose(lk.pose.transform_point(pt.position), world, atol=1e-7)

    # Posing the leg carries its point (the curve's hook) along with it.
    pb = arm.pose.bones["LLeg"]
    pb.rotation_mode = "XYZ"
    pb.rotation_euler = (0.0, 0.0, 0.6)
    bpy.context.view_layer.update()
    rest = np.array(arm.data.bones["LLeg"].matrix_local)
    posed = np.array(arm.matrix_world) @ np.array(pb.matrix) @ np.linalg.inv(rest)
    expected = (posed @ np.array([0.02, 0.04, 0.004, 1.0]))[:3]
    assert np.linalg.norm(curve_points(curve) - expected, axis=1).min() < 5e-4
    # A point added on the posed leg is stored where it sits at rest.
    cursor.location = tuple(expected)
    m.active_point = 1
    assert bpy.ops.scan2sim.add_muscle_point() == {"FINISHED"}
    np.testing.assert_allclose(m.points[2].position, m.points[1].position, atol=1e-7)

    # Move and remove.
    arm.data.bones.active = arm.data.bones["RLeg"]
    cursor.location = (-0.02, 0.03, 0.0)
    m.active_point = 2
    assert bpy.ops.scan2sim.move_muscle_point() == {"FINISHED"}
    assert m.points[2].link_uid == arm.data.bones["RLeg"].scan2sim.uid
    assert bpy.ops.scan2sim.remove_muscle_point() == {"FINISHED"}
    assert len(m.points) == 2
    assert bpy.ops.scan2sim.remove_muscle() == {"FINISHED"}
    assert not rig.muscles and not [ob for ob in arm.children if ob.get("scan2sim_display")]


def test_muscle_operators_say_what_is_missing(empty):
    arm = bug_rig()
    for op in (bpy.ops.scan2sim.add_muscle_point, bpy.ops.scan2sim.move_muscle_point,
               bpy.ops.scan2sim.remove_muscle_point, bpy.ops.scan2sim.remove_muscle):
        with pytest.raises(RuntimeError, match="no muscle 1; add one with Add Muscle"):
            op()
    assert bpy.ops.scan2sim.add_muscle(name="m") == {"FINISHED"}
    with pytest.raises(RuntimeError, match="already has a muscle named 'm'"):
        bpy.ops.scan2sim.add_muscle(name="m")
    with pytest.raises(RuntimeError, match="has no points"):
        bpy.ops.scan2sim.move_muscle_point()
    arm.scan2sim_rig.muscles[0].parameters_json = "{oops"
    with pytest.raises(RuntimeError, match="law constants is not valid JSON"):
        bpy.ops.scan2sim.draw_muscles()


def test_a_replay_colours_each_muscle_by_its_activation(empty, tmp_path, sample):
    from scan2sim.blender_addon.replay.animation import LogData, load_log
    from scan2sim.blender_addon.replay.overlays import MuscleStyle
    model = with_muscles(sample)
    write_model_json(model, tmp_path / "in")
    assert bpy.ops.scan2sim.import_model(filepath=str(tmp_path / "in" / "model.json")) == {"FINISHED"}
    arm = bpy.context.object
    n = 31
    times = np.linspace(0.0, 0.3, n)
    names = [lk.name for lk in model.links]
    data = {"times": times,
            "links/position": np.repeat([[lk.pose.xyz for lk in model.links]], n, axis=0),
            "links/quaternion": np.repeat([[lk.pose.quat for lk in model.links]], n, axis=0),
            "muscles/activation": np.column_stack([np.linspace(0.0, 1.0, n), np.full(n, 0.2)])}
    attrs = {"controller": {"kind": "muscles", "muscles": ["flexor", "extensor"]}, "total_mass": 1e-6}
    log = LogData.from_arrays(tmp_path / "run.h5", attrs, data, names, [d.name for d in model.dofs])
    rp = load_log(bpy.context.scene, log, arm)
    curves = {ob.get("scan2sim_name"): ob for ob in rp.objects["muscles"]}
    assert set(curves) == {"flexor", "extensor"}
    style = MuscleStyle()
    scene = bpy.context.scene
    for frame, flexor in ((rp.timeline.frame_start, 0.0), (rp.timeline.frame_end, 1.0)):
        scene.frame_set(frame)
        for name, level in (("flexor", flexor), ("extensor", 0.2)):
            colour = np.array(curves[name].data.materials[0].diffuse_color)
            expected = (1 - level) * np.array(style.rest) + level * np.array(style.active)
            np.testing.assert_allclose(colour, expected, atol=1e-3, err_msg=f"{name} at frame {frame}")
