"""The add-on's mesh-pipeline and simulator round trips in real Blender (bpy,
background): auto-rig of the synthetic sample's part meshes (from its rig spec
and from their layout) against `scan2sim build`, scan import through the mesh
pipeline, and simulate -> run.h5 -> keyframed replay."""

from __future__ import annotations

import json
import os
import shlex
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml

bpy = pytest.importorskip("bpy")

from test_blender_addon import box_mesh, reference_python  # noqa: E402

from scan2sim.exporters.formats import read_model  # noqa: E402
from scan2sim.exporters.model_json import read_model_json, write_model_json  # noqa: E402

pytestmark = pytest.mark.blender


@pytest.fixture
def pipeline_python(monkeypatch):
    """The configured scan2sim Python (mesh pipeline and simulators), as a user sets it."""
    py = reference_python()
    monkeypatch.setenv("SCAN2SIM_SIM_PYTHON", py)
    return py


def cli(py: str, args: list[str], cwd: Path) -> str:
    r = subprocess.run([py, "-m", "scan2sim.cli", *args], cwd=cwd, capture_output=True, text=True,
                       env={**os.environ, "PYTHONPATH": ""}, timeout=600)
    assert r.returncode == 0, f"scan2sim {' '.join(args)} failed:\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}"
    return r.stdout


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    """The synthetic sample, meshed into parts and built into a model the way the README says."""
    py = reference_python()
    root = tmp_path_factory.mktemp("synthetic")
    out = cli(py, ["sample", "--out", "sample"], root)
    steps = [shlex.split(line.strip()) for line in out.split("next:", 1)[1].splitlines() if line.strip()]
    mesh = next(s for s in steps if s[:2] == ["scan2sim", "mesh"])
    build = next(s for s in steps if s[:2] == ["scan2sim", "build"])
    cli(py, mesh[1:], root)
    cli(py, build[1:], root)
    return {"root": root, "parts": root / "parts", "rig": root / "sample" / "rig.yaml",
            "model": read_model_json(root / "model" / "model.json"), "mesh_args": mesh[2:], "python": py}


def world_state(obs) -> dict:
    """What the user made: each object's mesh data and transforms."""
    out = {}
    for ob in obs:
        co = np.empty(3 * len(ob.data.vertices))
        ob.data.vertices.foreach_get("co", co)
        out[ob.name] = (co.copy(), np.array(ob.matrix_world), np.array(ob.matrix_basis), ob.data.name)
    return out


def joint_centres(model) -> dict[str, np.ndarray]:
    return {j.child: np.asarray((model.link(j.child).pose @ j.pose).xyz) for j in model.joints}


def dof_table(model) -> dict[str, list]:
    """Per joint: DoF names, world axes, limits."""
    out = {}
    for j in model.joints:
        frame = model.link(j.child).pose @ j.pose
        out[j.child] = [(d.name, frame.rotation @ np.asarray(d.axis), d.lower, d.upper) for d in j.dofs]
    return out


def import_parts(folder: Path) -> list:
    assert bpy.ops.scan2sim.import_meshes(directory=str(folder)) == {"FINISHED"}
    return sorted((o for o in bpy.context.selected_objects if o.type == "MESH"), key=lambda o: o.name)


def test_auto_rig_from_the_sample_spec_matches_scan2sim_build(empty, tmp_path, synthetic, pipeline_python):
    expected = synthetic["model"]
    obs = import_parts(synthetic["parts"])
    assert sorted(o.name for o in obs) == sorted(lk.name for lk in expected.links)
    assert all(o.scan2sim.voxel_size == pytest.approx(1e-5) for o in obs)
    # A part whose mesh data sits away from its origin: world geometry is what counts.
    head = bpy.data.objects["Head"]
    head.data.transform(__import__("mathutils").Matrix.Translation((0.001, -0.002, 0.0005)))
    head.location = (-0.001, 0.002, -0.0005)
    bpy.context.view_layer.update()
    before = world_state(obs)
    assert bpy.ops.scan2sim.auto_rig(spec=str(synthetic["rig"])) == {"FINISHED"}
    arm = bpy.context.object
    assert arm.type == "ARMATURE" and len(arm.data.bones) == len(expected.links)
    bpy.context.view_layer.update()
    after = world_state(obs)
    for name, (co, world, basis, data) in before.items():
        co2, world2, basis2, data2 = after[name]
        assert np.array_equal(co, co2) and data == data2, f"auto-rig changed the mesh of {name}"
        # Blender keeps matrices in float32: the parent inverse round trip is exact to ~1e-7.
        assert np.allclose(world, world2, rtol=0, atol=1e-6) and np.array_equal(basis, basis2), name
        ob = bpy.data.objects[name]
        assert ob.parent == arm and ob.parent_type == "BONE"
        assert arm.data.bones[ob.parent_bone].scan2sim.link_name == name
    assert not [o for o in bpy.data.objects if o.type == "MESH" and o not in obs], "auto-rig added meshes"
    assert arm.data.bones["LFTibia"].scan2sim.collision == "CAPSULE"  # the spec's `collision: capsule`
    assert bpy.ops.scan2sim.export_model(filepath=str(tmp_path / "fly.xml"), format="mjcf",
                                         units="mm-g") == {"FINISHED"}
    got = read_model(tmp_path / "fly.xml")
    assert sorted(lk.name for lk in got.links) == sorted(lk.name for lk in expected.links)
    assert {j.child: j.parent for j in got.joints} == {j.child: j.parent for j in expected.joints}
    length = expected.extent()
    want_c, got_c = joint_centres(expected), joint_centres(got)
    for name, c in want_c.items():
        assert np.linalg.norm(got_c[name] - c) <= 1e-6 * length, (name, got_c[name], c)
    want_d, got_d = dof_table(expected), dof_table(got)
    for name, dofs in want_d.items():
        assert [d[0] for d in got_d[name]] == [d[0] for d in dofs], name
        for (_, a, lo, hi), (_, a2, lo2, hi2) in zip(dofs, got_d[name]):
            assert np.allclose(a, a2, atol=1e-6), (name, a, a2)
            assert (lo2, hi2) == (pytest.approx(lo, abs=1e-6), pytest.approx(hi, abs=1e-6))
    for lk in expected.links:
        assert got.link(lk.name).inertial.mass == pytest.approx(lk.inertial.mass, rel=1e-4), lk.name
        assert type(got.link(lk.name).collisions[0].geometry).__name__ == "Capsule"


def test_auto_rig_from_the_layout_finds_the_sample_tree(empty, tmp_path, synthetic, pipeline_python):
    spec = yaml.safe_load(synthetic["rig"].read_text())
    obs = import_parts(synthetic["parts"])
    assert bpy.ops.scan2sim.auto_rig(spec="", dofs="BALL", model_name="guessed") == {"FINISHED"}
    arm = bpy.context.object
    assert arm.scan2sim_rig.model_name == "guessed"
    bones = {b.scan2sim.link_name: b for b in arm.data.bones}
    assert set(bones) == {o.name for o in obs}
    assert bones[spec["root"]].parent is None
    assert {n: b.parent.scan2sim.link_name for n, b in bones.items() if b.parent} == {
        n: d["parent"] for n, d in spec["parts"].items()}
    assert all(len(b.scan2sim.dofs) == 3 for b in bones.values() if b.parent)
    bpy.ops.scan2sim.export_model(filepath=str(tmp_path / "guess"), format="json")
    got = read_model(tmp_path / "guess")
    want_c, got_c = joint_centres(synthetic["model"]), joint_centres(got)
    for name, c in want_c.items():
        if spec["parts"][name].get("centre") is not None:
            continue  # the spec places these by hand; a guessed rig finds them where the parts touch
        assert np.linalg.norm(got_c[name] - c) <= 1e-6 * synthetic["model"].extent(), name


def test_without_a_scan2sim_python_auto_rig_says_how_to_set_one_up(empty, synthetic, monkeypatch):
    from scan2sim.blender_addon.bridge.external import NEEDS
    if all(__import__("importlib").util.find_spec(m) for m in NEEDS["auto_rig"]):
        pytest.skip("this Python has the mesh pipeline's packages: auto-rig runs in-process")
    monkeypatch.delenv("SCAN2SIM_SIM_PYTHON", raising=False)
    import_parts(synthetic["parts"])
    n = len(bpy.data.objects)
    with pytest.raises(RuntimeError, match="set it as 'scan2sim Python' in the add-on's preferences"):
        bpy.ops.scan2sim.auto_rig(spec=str(synthetic["rig"]))
    assert len(bpy.data.objects) == n and not any(o.parent for o in bpy.data.objects)


def test_auto_rig_errors_are_one_sentence_and_leave_the_scene_alone(empty, tmp_path, synthetic, pipeline_python):
    box_mesh("Lonely", (0.01, 0.01, 0.01), (0.0, 0.0, 0.0))
    bpy.data.objects["Lonely"].select_set(True)
    with pytest.raises(RuntimeError, match="part\\(s\\) .*Thorax.* that the parts folder does not have"):
        bpy.ops.scan2sim.auto_rig(spec=str(synthetic["rig"]))
    with pytest.raises(RuntimeError, match="does not exist"):
        bpy.ops.scan2sim.auto_rig(spec=str(tmp_path / "nope.yaml"))
    assert [o.name for o in bpy.data.objects] == ["Lonely"] and bpy.data.objects["Lonely"].parent is None


@pytest.mark.slow
def test_import_scan_runs_the_mesh_pipeline_and_imports_its_parts(empty, tmp_path, synthetic, pipeline_python):
    args = synthetic["mesh_args"]
    scan = synthetic["root"] / args[0]
    opts = dict(zip(args[1::2], args[2::2]))
    out = tmp_path / "scan_parts"
    assert bpy.ops.scan2sim.import_scan(
        filepath=str(scan), directory_out=str(out), threshold=opts["--threshold"],
        second_threshold=float(opts["--second-threshold"]), second_box=opts["--second-box"],
        labels=str(synthetic["root"] / opts["--labels"])) == {"FINISHED"}
    obs = [o for o in bpy.data.objects if o.type == "MESH"]
    assert sorted(o.name for o in obs) == sorted(lk.name for lk in synthetic["model"].links)
    summary = json.loads((out / "summary.json").read_text())
    reference = json.loads((synthetic["parts"] / "summary.json").read_text())
    assert [p["name"] for p in summary["parts"]] == [p["name"] for p in reference["parts"]]
    for p, q in zip(summary["parts"], reference["parts"]):
        assert p["volume_m3"] == pytest.approx(q["volume_m3"], rel=1e-9), p["name"]
    with pytest.raises(RuntimeError, match="already exists"):
        bpy.ops.scan2sim.import_scan(filepath=str(scan), directory_out=str(out), threshold=opts["--threshold"])


def keyed_frames(arm, bone: str, channel: str = "location") -> np.ndarray:
    from scan2sim.blender_addon.replay.keys import fcurves
    path = f'pose.bones["{bone}"].{channel}'
    curves = [c for c in fcurves(arm) if c.data_path == path]
    assert curves, f"no keyframes on {path}"
    return np.array([k.co[0] for k in curves[0].keyframe_points])


def test_simulate_writes_a_log_and_replays_it_on_the_rig(empty, tmp_path, sample, pipeline_python):
    write_model_json(sample, tmp_path / "in")
    bpy.ops.scan2sim.import_model(filepath=str(tmp_path / "in" / "model.json"))
    arm = bpy.context.object
    s = bpy.context.scene.scan2sim
    s.sim_out = str(tmp_path / "runs" / "run.h5")
    s.sim_duration = 0.05
    s.export_units = "mm-g"
    assert bpy.ops.scan2sim.simulate() == {"FINISHED"}
    assert (tmp_path / "runs" / "run.h5").is_file() and (tmp_path / "runs" / "run_model" / "model.xml").is_file()
    assert s.sim_status == "done" and s.sim_progress == 1.0 and s.log_path == s.sim_out
    # 0.05 s at 30 fps: frames 1..2 (t = 0, 1/30 s).
    scene = bpy.context.scene
    assert (scene.frame_start, scene.frame_end) == (1, 2)
    root = sample.root.name
    assert list(keyed_frames(arm, root)) == [1.0, 2.0]
    assert list(keyed_frames(arm, "LFTibia", "rotation_quaternion")) == [1.0, 2.0]
    assert bpy.data.collections.get(f"{arm.name} replay") is not None
    # Reloading at another rate replaces the keys and the replay's objects.
    assert bpy.ops.scan2sim.load_log(filepath=s.log_path, fps=200.0) == {"FINISHED"}
    assert list(keyed_frames(arm, root)) == list(np.arange(1.0, 12.0))
    assert scene.frame_end == 11
    rig = {arm, *arm.children_recursive}
    replayed = set(bpy.data.collections[f"{arm.name} replay"].all_objects)
    assert set(bpy.data.objects) == rig | replayed, "a reload left objects of the previous replay behind"
    # Frame 3 at 200 fps shows t = 10 ms: the root link where the log has it then.
    import h5py
    from scan2sim.blender_addon.adapters.frames import matrix_np
    from scan2sim.blender_addon.replay.animation import _link_in_bone
    with h5py.File(s.log_path) as f:
        names = [n.decode() if isinstance(n, bytes) else n for n in f["links/names"][:]]
        k = int(np.argmin(np.abs(f["times"][:] - 0.01)))
        pos = f["links/position"][k, names.index(root)]
    scene.frame_set(3)
    link = matrix_np(arm.matrix_world) @ matrix_np(arm.pose.bones[root].matrix) @ _link_in_bone(
        arm.data.bones[root])
    assert np.allclose(link[:3, 3], pos, atol=1e-6 * sample.extent()), (link[:3, 3], pos)


def test_simulate_in_the_background_reports_progress_and_failures(empty, tmp_path, sample, pipeline_python):
    from scan2sim.blender_addon.bridge import simulate
    write_model_json(sample, tmp_path / "in")
    bpy.ops.scan2sim.import_model(filepath=str(tmp_path / "in" / "model.json"))
    arm = bpy.context.object
    run = simulate.start(arm, simulate.SimSettings(tmp_path / "r.h5", "pybullet", duration=0.05))
    seen = []
    while run.poll() is None:
        seen.append(run.progress)
        __import__("time").sleep(0.05)
    assert run.check() == tmp_path / "r.h5" and run.progress == 1.0
    assert seen == sorted(seen)
    bad = simulate.start(arm, simulate.SimSettings(tmp_path / "bad.h5", "mujoco", duration=0.05,
                                                   replay_table=str(tmp_path / "missing.csv")))
    with pytest.raises(Exception, match="simulate failed: .*missing.csv"):
        bad.check()
    assert not (tmp_path / "bad.h5").exists()
    rp = simulate.replay_on(bpy.context, arm, tmp_path / "r.h5", fps=100.0)
    assert rp.timeline.frame_end == 6
