"""Log -> keyframes (blender_addon.replay) and the render job's handling of logs
that are unfinished, damaged or for another model, and of parallel workers."""

import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from scan2sim.blender_addon.properties import props

from scan2sim.blender_addon.replay import animation as replay  # noqa: E402
from scan2sim.blender_addon.adapters.scene import build_scene  # noqa: E402
from scan2sim.exporters.transforms import Pose, matrix_to_quat, quat_to_matrix  # noqa: E402
from scan2sim.headless import render  # noqa: E402
from scan2sim.exporters.runlog import read_log  # noqa: E402
from scan2sim.headless.render.log import RenderWarning, load_for_render  # noqa: E402
from render_synthetic import two_box_model, write_log, write_scenario, Step  # noqa: E402

pytestmark = pytest.mark.blender


def _fresh():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    if not hasattr(bpy.types.Bone, "scan2sim"):
        props.register()
    return bpy.context.scene


def _random_quats(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_matrix_quats_match_the_exporters(rng=np.random.default_rng(3)):
    q = _random_quats(rng, 50)
    r = np.array([quat_to_matrix(x) for x in q])
    got = replay.matrix_quats(r)
    want = np.array([matrix_to_quat(m) for m in r])
    assert np.allclose(np.abs(np.sum(got * want, axis=1)), 1.0, atol=1e-9)


def test_timeline_resamples_at_the_frame_rate_and_speed():
    t = np.linspace(0.0, 1.0, 2001)
    n = 1
    pos = np.zeros((len(t), n, 3))
    pos[:, 0, 0] = t  # x = t
    quat = np.tile([1.0, 0, 0, 0], (len(t), n, 1))
    data = {"times": t, "links/position": pos, "links/quaternion": quat, "com": pos[:, 0]}
    log = replay.LogData.from_arrays("mem", {}, data, ["a"], [])
    tl = replay.timeline(log, fps=30, speed=1.0)
    assert len(tl.frames) == 31 and tl.frame_start == 1
    assert np.allclose(tl.link_pos[:, 0, 0], np.arange(31) / 30, atol=1e-9)
    slow = replay.timeline(log, fps=30, speed=0.2)
    assert len(slow.frames) == 151
    assert np.allclose(slow.times[1] - slow.times[0], 0.2 / 30)


def test_rig_follows_the_logged_link_poses(sample, rng=np.random.default_rng(7)):
    """Every link of the sample insect at its own random world pose: after keyframing, each visual's
    world matrix is the logged link pose times its visual pose."""
    scene = _fresh()
    arm = build_scene(sample)
    links = [lk.name for lk in sample.links]
    steps = 4
    pos = rng.normal(scale=2e-3, size=(steps, len(links), 3))
    quat = _random_quats(rng, steps * len(links)).reshape(steps, len(links), 4)
    data = {"times": np.arange(steps) / 30, "links/position": pos, "links/quaternion": quat,
            "com": pos.mean(1)}
    log = replay.LogData.from_arrays("mem", {"scene": {"kind": "tethered"}}, data, links, [])
    opts = replay.ReplayOptions(overlays=replay.overlays.OverlayOptions().none())
    rp = replay.load_log(scene, log, arm, opts)
    assert (scene.frame_start, scene.frame_end) == (1, steps)
    visuals = {v.name: (lk, v) for lk in sample.links for v in lk.visuals}
    checked = 0
    for frame in range(1, steps + 1):
        scene.frame_set(frame)
        for ob in arm.children_recursive:
            if ob.name not in visuals:
                continue
            lk, v = visuals[ob.name]
            k = links.index(lk.name)
            want = Pose(pos[frame - 1, k], quat[frame - 1, k]).matrix @ v.pose.matrix
            got = np.array(ob.matrix_world)
            assert np.allclose(got, want, atol=2e-6), (ob.name, frame)
            checked += 1
    assert checked == steps * len(visuals)
    assert rp.warnings == []


def test_add_on_reader_matches_the_headless_reader(tmp_path):
    sc = write_scenario(tmp_path, frames=3)
    mine = replay.read_log_file(sc.log)
    theirs = replay.LogData.from_run_log(read_log(sc.log))
    for name in ("times", "link_pos", "link_quat", "normal", "friction", "com", "torque"):
        assert np.array_equal(getattr(mine, name), getattr(theirs, name)), name
    assert np.array_equal(np.isnan(mine.point), np.isnan(theirs.point))
    assert mine.link_names == theirs.link_names and mine.warnings == []


# -- logs that are not whole ------------------------------------------------------------------------------


def _argv(sc, out, *extra):
    return [str(sc.log), "--model", str(sc.model_dir), "--out", str(out), "--camera", "side",
            "--resolution", "160x120", "--samples", "1", "--arrow-scale", "0.02", "--force-threshold", "0.01",
            "--no-video", "--quiet", *extra]


def _frames(out: Path):
    return sorted(p.name for p in out.glob("frame_*.png"))


def test_killed_run_renders_up_to_its_last_complete_step(tmp_path):
    sc = write_scenario(tmp_path, frames=4)  # 31 steps, t = 0 .. 0.1 s, 4 frames at 30 fps
    with h5py.File(sc.log, "r+") as f:
        # As a run killed mid-flush leaves it: rows written past the count, status never closed.
        f.attrs["n_complete"] = 12
        f.attrs["status"] = "running"
    with pytest.warns(RenderWarning, match=r"did not finish cleanly.*12 complete steps"):
        assert render.main(_argv(sc, tmp_path / "out")) == 0
    # Steps 0..11 reach t = 11/300 s: frames at t = 0 and 1/30 s.
    assert _frames(tmp_path / "out") == ["frame_00001.png", "frame_00002.png"]


def test_unwritten_rows_are_left_out(tmp_path):
    sc = write_scenario(tmp_path, frames=4)
    with h5py.File(sc.log, "r+") as f:
        f["links/quaternion"][21:] = 0.0  # rows the writer had reserved but not filled
    with pytest.warns(RenderWarning, match=r"only the first 21 of 31"):
        assert render.main(_argv(sc, tmp_path / "out")) == 0
    assert len(_frames(tmp_path / "out")) == 3


def test_file_cut_short_on_disk_still_renders(tmp_path):
    sc = write_scenario(tmp_path, frames=30)
    cut = tmp_path / "cut.h5"
    shutil.copyfile(sc.log, cut)
    with open(cut, "r+b") as f:
        f.truncate(int(cut.stat().st_size * 0.6))
    with pytest.raises(OSError):
        h5py.File(cut, "r")
    log = load_for_render(cut)
    assert any("cut short" in w for w in log.warnings)
    assert 0 < log.n_steps <= read_log(sc.log).n_steps
    assert log.valid_steps() == log.n_steps


def test_log_of_another_model_names_the_links_that_differ(tmp_path, capsys):
    sc = write_scenario(tmp_path, frames=2)
    other = two_box_model()
    other.links[1].name = "foot"
    other.joints[0].child = "foot"
    pose = ((0, 0, 0), (1, 0, 0, 0))
    write_log(sc.log, other, [Step(0.0, {"body": pose, "foot": pose})])
    assert render.main(_argv(sc, tmp_path / "out")) == 2
    err = capsys.readouterr().err
    assert "not in the log: leg" in err and "in the log but not in the model: foot" in err
    assert not list((tmp_path / "out").glob("*.png")) and not list((tmp_path / "out").glob(".render-*"))


def test_bad_input_gets_one_sentence(tmp_path, capsys):
    assert render.main([str(tmp_path / "missing.h5"), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert "does not exist" in capsys.readouterr().err


# -- workers ----------------------------------------------------------------------------------------------


def test_two_workers_give_the_frames_and_video_of_one(tmp_path):
    sc = write_scenario(tmp_path, frames=4)
    one, two = tmp_path / "one", tmp_path / "two"
    assert render.main(_argv(sc, one)[:-2] + ["--quiet"]) == 0
    assert render.main(_argv(sc, two)[:-2] + ["--quiet", "--workers", "2"]) == 0
    assert _frames(one) == _frames(two) == [f"frame_{k:05d}.png" for k in range(1, 5)]
    for name in _frames(one):
        assert (one / name).read_bytes() == (two / name).read_bytes()
    clip = bpy.data.movieclips.load(str(two / "run.mp4"))
    assert clip.frame_duration == 4


DASK_SCRIPT = """
import sys
from distributed import LocalCluster
from scan2sim.headless import render

if __name__ == "__main__":
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        address = cluster.scheduler_address.replace("tcp://", "dask://")
        sys.exit(render.main(sys.argv[1:] + ["--workers", "2", "--executor", address]))
"""


def test_dask_workers_from_a_python_without_bpy(tmp_path):
    """The simulators' Python (SCAN2SIM_SIM_PYTHON, with dask but no bpy) runs the job on a local
    Dask cluster; its workers start this Blender Python for the frames."""
    import os
    import subprocess
    import sys
    sim = os.environ.get("SCAN2SIM_SIM_PYTHON")
    if not sim or subprocess.run([sim, "-c", "import distributed, scan2sim"], capture_output=True).returncode:
        pytest.skip("needs SCAN2SIM_SIM_PYTHON, a Python with dask.distributed and scan2sim")
    sc = write_scenario(tmp_path, frames=4)
    script = tmp_path / "dask_job.py"
    script.write_text(DASK_SCRIPT)
    one, dask = tmp_path / "one", tmp_path / "dask"
    assert render.main(_argv(sc, one)) == 0
    env = {**os.environ, "SCAN2SIM_BLENDER_PYTHON": sys.executable}
    r = subprocess.run([sim, str(script), *_argv(sc, dask)], env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    assert _frames(dask) == _frames(one) and len(_frames(one)) == 4
    for name in _frames(one):
        assert (one / name).read_bytes() == (dask / name).read_bytes()
