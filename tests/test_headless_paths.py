"""The runner's two loops log the same run: an open-loop plan handed to the engine a
block at a time (MuJoCo: raw arrays decoded in the log process) and a controller
called every step with the observation; and the log written beside the run is the log
written in its process."""

from pathlib import Path

import numpy as np
import pytest

from conftest import NMF
from scan2sim.headless.controllers.replay import Replay
from scan2sim.exporters.runlog import read_log
from scan2sim.headless.runner import RunConfig, set_up, simulate
from scan2sim.headless.scene import Scene

SDF = NMF / "sdf" / "neuromechfly_noLimits.sdf"
ANGLES = NMF / "walking_fly1_joint_angles.csv"
pytestmark = pytest.mark.skipif(not SDF.exists(), reason="NeuroMechFly data not present")


class StepByStep(Replay):
    """The same replay without a plan: the runner calls `step` every step."""

    def plan(self, times):
        return None


def _run(engine, controller, out, beside=True):
    return simulate(RunConfig(str(SDF), str(out), controller, engine=engine, units="mm-g", allow_outside_paths=True,
                              scene=Scene("treadmill"), duration=0.06, flush_interval=0.025, progress=False,
                              log_beside=beside))


def _same_logs(a, b):
    assert a.status == b.status == "finished" and a.steps == b.steps == 120
    la, lb = read_log(a.out), read_log(b.out)
    assert la.n_steps == lb.n_steps == 121
    assert set(la.data) == set(lb.data)
    for key in la.data:
        x, y = la.data[key], lb.data[key]
        assert x.shape == y.shape, key
        np.testing.assert_array_equal(np.isnan(x), np.isnan(y), err_msg=key)
        np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-15, equal_nan=True, err_msg=key)
    touching = np.abs(la.data["contacts/normal_force"]).sum() > 0
    assert touching
    return la, lb


@pytest.mark.parametrize("engine", ["mujoco", "pybullet"])
def test_planned_and_stepped_replays_log_the_same(engine, tmp_path):
    _same_logs(_run(engine, Replay(ANGLES), tmp_path / "plan.h5"), _run(engine, StepByStep(ANGLES), tmp_path / "step.h5"))


@pytest.mark.parametrize("engine", ["mujoco", "pybullet"])
def test_the_log_written_in_the_runs_process_is_the_log_written_beside_it(engine, tmp_path):
    la, lb = _same_logs(_run(engine, Replay(ANGLES), tmp_path / "beside.h5"),
                        _run(engine, Replay(ANGLES), tmp_path / "inline.h5", beside=False))
    assert {k: v for k, v in la.attrs.items() if k != "model_file"} == \
        {k: v for k, v in lb.attrs.items() if k != "model_file"}


@pytest.mark.parametrize("block", [1, 7, 50, 500])
def test_blocks_cover_the_run_and_fit_the_shared_slots(block):
    from scan2sim.headless.runner import _block_length
    for n in (1, 7, 60, 120, 599, 600, 2000, 2101):
        left, sizes = n, []
        while left:
            b = _block_length(block, left)
            assert 1 <= b <= block
            sizes.append(b)
            left -= b
        assert sum(sizes) == n


def test_blocks_shrink_towards_the_end_so_the_last_flush_is_short():
    from scan2sim.headless.runner import TAIL, _block_length
    left, sizes = 2000, []
    while left:
        sizes.append(_block_length(500, left))
        left -= sizes[-1]
    assert sizes[:3] == [500, 500, 500]
    assert sizes[-1] <= TAIL
    tail = sizes[3:]
    assert all(b <= a for a, b in zip(tail, tail[1:]))
    assert all(b >= a // 2 for a, b in zip(tail, tail[1:]))


def test_mujoco_contacts_and_poses_match_mujocos_own_functions():
    """Per-link contact forces from the one all-contacts sensor equal MuJoCo's
    mj_contactForce summed over each link's contacts (an independent loop), and the
    logged link poses are those of the logged joint state."""
    import mujoco
    from scan2sim.headless.engines import make_engine
    from scan2sim.headless.scene import Physics
    from scan2sim.headless.source import open_source

    src = open_source(SDF, "mujoco", "mm-g", allow_outside_paths=True, strip_tether=True)
    e = make_engine(src, Scene("flat"), Physics())
    try:
        e.build_scene(e.start_q)
        m, d = e.m, e.d
        u = e.u
        touched = 0
        for i in range(160):
            e.step()
            if i % 8:
                continue
            obs = e.observe()
            want = np.zeros((len(e.link_names), 3))
            f6 = np.zeros(6)
            for k in range(d.ncon):
                c = d.contact[k]
                mujoco.mj_contactForce(m, d, k, f6)
                world = c.frame.reshape(3, 3).T @ f6[:3]  # contact frame -> world: on geom2
                for geom, sign in ((c.geom[0], -1.0), (c.geom[1], 1.0)):
                    name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.geom_bodyid[geom])
                    if name in e.link_names:
                        want[e.link_names.index(name)] += sign * world / u.force
            got = obs.contact_normal + obs.contact_friction
            np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-15)
            touched += int((np.abs(want).sum(1) > 0).sum())
            mujoco.mj_kinematics(m, d)  # d's poses are from before the step's integration
            body = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in e.link_names]
            np.testing.assert_allclose(obs.link_pos, d.xpos[body] / u.length, rtol=0, atol=1e-15)
            np.testing.assert_allclose(obs.link_quat, d.xquat[body], rtol=0, atol=1e-15)
        assert touched > 20
    finally:
        e.close()
        src.close()


def test_mujoco_c_step_loop_equals_the_python_loop(monkeypatch):
    """mujoco_loop.c records bit for bit what the Python loop records, including a
    projectile thrown in the middle of a block; the body poses both copy from the steps
    are MuJoCo's kinematics of the recorded states, and decode to the same link poses,
    centre of mass and ball spin."""
    from scan2sim.headless.controllers.replay import Replay
    from scan2sim.headless.engines import make_engine, mujoco_native
    from scan2sim.headless.scene import Physics, Projectile
    from scan2sim.headless.source import open_source

    assert mujoco_native.build().exists()

    def record(native):
        monkeypatch.setenv("SCAN2SIM_NATIVE", "1" if native else "0")
        mujoco_native._loaded.clear()
        src = open_source(SDF, "mujoco", "mm-g", allow_outside_paths=True)
        e = make_engine(src, Scene("treadmill", projectiles=[Projectile(time=0.0301)]), Physics())
        try:
            ctrl = Replay(ANGLES)
            set_up(e, ctrl, holds_tether=True)
            plan = ctrl.plan(np.arange(100) * e.timestep)
            k = len(plan.position_names)
            raw = e.plan_raw(e.columns(plan.position_names), plan.q, plan.qd, np.full(k, plan.kp),
                             np.full(k, plan.kd), np.full(k, plan.max_force))
            assert (mujoco_native.step_loop() is not None) == native
            # The poses copied from each next step's forward pass are the recorded states' own.
            again = e._kinematics_of(raw["qpos"], e._ball_joints())
            for key, value in zip(("xpos", "xquat", "xipos", "xaxis"), again):
                np.testing.assert_array_equal(raw[key], value, err_msg=key)
            return raw, e.time, len(e._pending), vars(e.decode(raw))
        finally:
            e.close()
            src.close()

    try:
        a, ta, pa, sa = record(True)
        b, tb, pb, sb = record(False)
    finally:
        mujoco_native._loaded.clear()  # not the Python loop's "no C" for the tests after this one
    assert ta == tb and pa == pb == 0
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    for key in sa:
        np.testing.assert_array_equal(sa[key], sb[key], err_msg=key)
    assert sa["ball_angular_velocity"] is not None
    assert np.ptp(a["qpos"][:, -7]) > 0  # the projectile flew


def test_mujoco_rk4_run_decodes_poses_from_its_states():
    """RK4's later stages leave d's kinematics at a midpoint state, not the one a step
    started from: such a run records no poses in the step loop, and decode computes each
    row's from its recorded state."""
    import mujoco
    from scan2sim.headless.engines import make_engine
    from scan2sim.headless.scene import Physics
    from scan2sim.headless.source import open_source

    src = open_source(SDF, "mujoco", "mm-g", allow_outside_paths=True)
    e = make_engine(src, Scene("treadmill"), Physics())
    try:
        ctrl = Replay(ANGLES)
        set_up(e, ctrl, holds_tether=True)
        e.m.opt.integrator = int(mujoco.mjtIntegrator.mjINT_RK4)
        plan = ctrl.plan(np.arange(20) * e.timestep)
        k = len(plan.position_names)
        raw = e.plan_raw(e.columns(plan.position_names), plan.q, plan.qd, np.full(k, plan.kp),
                         np.full(k, plan.kd), np.full(k, plan.max_force))
        assert "xpos" not in raw
        steps = e.decode(raw)
        scratch = mujoco.MjData(e.m)
        for i in (0, 19):
            scratch.qpos[:] = raw["qpos"][i]
            mujoco.mj_kinematics(e.m, scratch)
            np.testing.assert_allclose(steps.link_pos[i], scratch.xpos[e._body] / e.u.length, rtol=0, atol=1e-15)
        scratch.qpos[:] = raw["qpos"][18]
        mujoco.mj_kinematics(e.m, scratch)
        assert not np.allclose(e.d.xpos, scratch.xpos, rtol=0, atol=1e-12)  # why: d's are not the start state's
    finally:
        e.close()
        src.close()


def _mapped(pid, address) -> bool:
    for line in open(f"/proc/{pid}/maps"):
        lo, hi = (int(x, 16) for x in line.split()[0].split("-"))
        if lo <= address < hi:
            return True
    return False


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="reads Linux's /proc maps")
def test_log_process_is_forked_without_the_simulation_data(tmp_path):
    """The log process never reads the simulation's MjData, so it is forked without its
    buffers (no copy-on-write for the run's next steps); the parent's memory forks as
    usual again after, so that a later fork can read it."""
    import ctypes
    import os
    from scan2sim.headless.engines import make_engine, mujoco_native
    from scan2sim.headless.log import Header
    from scan2sim.headless.log_process import LogProcess
    from scan2sim.headless.scene import Physics
    from scan2sim.headless.source import open_source

    if mujoco_native.fork_advice() is None:
        pytest.skip("no C compiler: the fork advice is not built")
    src = open_source(SDF, "mujoco", "mm-g", allow_outside_paths=True)
    e = make_engine(src, Scene("flat"), Physics())
    try:
        # A page wholly inside d's buffer: between two of its arrays.
        d = e.d
        inside = (d.qpos.ctypes.data // 4096 + 1) * 4096
        assert inside + 4096 <= d.xquat.ctypes.data + d.xquat.nbytes
        header = Header(e.name, e.timestep, src.name, e.dof_names, e.link_names, {"kind": "x"}, {"kind": "flat"}, {},
                        "x", e.total_mass)
        log = LogProcess(tmp_path / "run.h5", header, 100, engine=e, block=100)
        try:
            assert _mapped(os.getpid(), inside) and not _mapped(log.pid, inside)
            pid = os.fork()
            if pid == 0:
                ctypes.string_at(inside, 4096)  # a page missing from this child would kill it here
                os._exit(0 if _mapped(os.getpid(), inside) else 1)
            _, status = os.waitpid(pid, 0)
            assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0
        finally:
            log.close()
    finally:
        e.close()
        src.close()
