"""MuJoCo: an MJCF file, with the scene (floor or ball, projectiles, contact pairs;
headless/engines/mujoco_scene.py) added through MjSpec. PD position control is
PyBullet's law (docs/simulation.md), desired acceleration Kp (q* − q) / dt² +
Kd (q̇* − q̇) / dt, as one MuJoCo position actuator per DoF (stiffness Kp I / dt²,
damping Kd I / dt with I the DoF's effective inertia, force capped at the DoF's
maximum torque), its damping integrated implicitly. DoFs held for the whole run are
welded: their joints are removed from the compiled model. Values crossing this
interface are SI."""

from __future__ import annotations

import ctypes

import numpy as np
import mujoco

from scan2sim.errors import UserError
from scan2sim.exporters.units import gravity

from ..scene import Physics, Scene
from ..source import ModelSource
from ..treadmill import pitched_gravity
from .base import Engine, Observation, Steps, place_ball, resolve_caps, torque_caps
from .mujoco_native import fork_advice, kinematics_loop, step_loop
from .mujoco_scene import (BODY_AFFINITY, BODY_TYPE, PARK, add_ball, add_floor, add_pair, add_projectiles,
                           pair_with_scene, stiffen_contacts, touching_only)

ARMATURE = 5e-2
"""Default hinge armature, as a fraction of total mass x extent² (see _add_armature)."""
KD_MAX = 0.99
"""The velocity gain Kd the implicit actuator damping can match (Kd → 1 needs infinite damping)."""
CONTACT_SLOTS = 64
"""Contacts one step can report (the NeuroMechFly replay touches at most 13 at a time);
steps with more are counted in the log (`contact_overflow_steps`), their extra contacts
left out of the per-link forces."""
CONTACT_FIELDS = 1 | 2 | 16 | 32 | 64
"""Contact sensor fields (mjtConDataField bits): found, force, pos, normal, tangent."""
SLOT = 1 + 3 + 3 + 3 + 3
POSES = ("xpos", "xquat", "xipos", "xaxis")
"""The raw arrays of body poses the step loop copies (not under RK4: MuJoCoEngine._poses_in_loop)."""


class MuJoCoEngine(Engine):
    records_raw = True
    name = "mujoco"

    def __init__(self, source: ModelSource, scene: Scene, physics: Physics):
        self.source, self.scene, self.physics = source, scene, physics
        self.u = source.units
        self.timestep = physics.timestep
        self.time = 0.0
        self._muted = False
        self.spec = self._load_spec()
        self._fixed: dict[str, float] = {}
        self._compile()
        self._index()
        model = source.model
        extent = model.extent() if model is not None else float(np.ptp(self.d.xpos[self._fly_bodies], axis=0).max()
                                                                 / self.u.length)
        self.max_torque = torque_caps(model, self.dof_names, self.total_mass, extent)
        """Per DoF, the PD actuators' default force cap (SI; engines.base.torque_caps)."""
        self.start_q = {n: 0.0 for n in self.dof_names}
        self.ball = None
        self._projectiles = []

    def _load_spec(self) -> mujoco.MjSpec:
        """The file as an MjSpec with the engine's options and collision classes."""
        try:
            spec = mujoco.MjSpec.from_file(str(self.source.path))
        except Exception as e:
            raise UserError(f"MuJoCo cannot load model {self.source.given} ({e}); check it with "
                            "'scan2sim validate'") from None
        opt, physics = spec.option, self.physics
        opt.timestep = physics.timestep
        opt.iterations = physics.solver_iterations
        opt.gravity = gravity(self.u) * physics.gravity / 9.81
        if opt.integrator == int(mujoco.mjtIntegrator.mjINT_EULER):
            # The PD actuators' damping Kd I / dt is implicit only in the implicit integrators.
            opt.integrator = int(mujoco.mjtIntegrator.mjINT_IMPLICITFAST)
        for g in spec.geoms:
            if g.contype or g.conaffinity:
                g.contype, g.conaffinity = BODY_TYPE, BODY_AFFINITY
        if self._muted:
            for a in spec.actuators:
                if a.gaintype == mujoco.mjtGain.mjGAIN_MUSCLE:
                    a.gaintype, a.biastype = mujoco.mjtGain.mjGAIN_FIXED, mujoco.mjtBias.mjBIAS_NONE
                    a.gainprm[:] = 0.0
                    a.biasprm[:] = 0.0
        return spec

    def mute_model_muscles(self) -> None:
        """MuJoCo's <muscle> actuators (MJCF written by scan2sim has them) would add their
        passive force to the controller's Hill forces: they get no gain and no bias in every
        spec loaded from now on (build_scene loads a fresh one)."""
        self._muted = True

    def _compile(self):
        try:
            self.m = self.spec.compile()
        except Exception as e:
            raise UserError(f"MuJoCo cannot compile model {self.source.given} with its scene ({e})") from None
        self.d = d = mujoco.MjData(self.m)
        # MjData's fixed-size arrays, fetched once: each attribute access builds a new view
        # (about a microsecond), and the step loop copies several per step.
        self._qpos, self._qvel, self._xipos = d.qpos, d.qvel, d.xipos
        self._qfrc_applied, self._qfrc_actuator, self._sens = d.qfrc_applied, d.qfrc_actuator, d.sensordata

    def _index(self):
        m, model = self.m, self.source.model
        joints = {}
        for j in range(m.njnt):
            if int(m.jnt_type[j]) in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
                name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j)
                if name and not name.startswith("scan2sim_"):
                    joints[name] = j
        names = [d.name for d in model.dofs] if model is not None else list(joints) + list(self._fixed)
        missing = [n for n in names if n not in joints and n not in self._fixed]
        if missing:
            raise UserError(f"{self.source.path} lacks the DoFs {', '.join(missing[:5])} its model describes")
        self.dof_names = names
        # Welded DoFs have no joint: the arrays below cover the live ones (`_live`, their columns).
        self._live = np.array([k for k, n in enumerate(names) if n in joints], dtype=int)
        self._welded = np.array([k for k, n in enumerate(names) if n not in joints], dtype=int)
        self._welded_q = np.array([self._fixed[names[k]] for k in self._welded], dtype=float)
        self._jnt = np.array([joints[names[k]] for k in self._live], dtype=int)
        self._qadr = m.jnt_qposadr[self._jnt]
        self._vadr = m.jnt_dofadr[self._jnt]
        hinge = np.ones(len(names), dtype=bool)
        hinge[self._live] = m.jnt_type[self._jnt] == int(mujoco.mjtJoint.mjJNT_HINGE)
        self._pos_scale = np.where(hinge, 1.0, self.u.length)
        self._all_hinges = bool(hinge.all())
        self._force_scale = np.where(hinge, self.u.torque, self.u.force)
        self._col = {n: k for k, n in enumerate(names)}
        world = model.world_joint if model is not None else None
        self.tether_dofs = [d.name for d in world.dofs] if world is not None else [
            n for n in names if "support" in n.lower()]
        bodies = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b): b for b in range(1, m.nbody)}
        if model is not None:
            self.link_names = [lk.name for lk in model.links if lk.name in bodies]
        else:
            self.link_names = [n for n in bodies if n and not n.startswith("scan2sim_")]
        self._body = np.array([bodies[n] for n in self.link_names], dtype=int)
        self._row = np.full(m.nbody, -1, dtype=int)
        self._row[self._body] = np.arange(len(self._body))
        fly = [b for n, b in bodies.items() if n and not n.startswith("scan2sim_")]
        self._fly_bodies = np.array(fly, dtype=int)
        w = m.body_mass[self._fly_bodies]
        self.total_mass = float(w.sum() / self.u.mass)
        self._fly_share = np.zeros(m.nbody)
        self._fly_share[self._fly_bodies] = w / max(w.sum(), 1e-300)
        self._ball_jnt = None
        self._ball_body = bodies.get("scan2sim_ball")
        if self._ball_body is not None:
            self._ball_jnt = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"scan2sim_ball_{a}") for a in "xyz"]
        self._pd = np.zeros(len(names))
        self._mode = np.zeros(len(names), dtype=int)
        """Per DoF: 0 torque, 1 PD target (welded DoFs ignore both)."""
        self._inertia = None
        acts = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, i): i for i in range(m.nu)}
        self._act = np.array([acts.get(f"scan2sim_pd_{n}", -1) for n in names], dtype=int)
        self._target = np.zeros(len(names))
        self._stiff = np.zeros(len(names))
        self._damp = np.zeros(len(names))
        self._cap = np.zeros(len(names))
        self._index_sensors()

    def _index_sensors(self):
        m = self.m
        adr = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SENSOR, i): int(m.sensor_adr[i]) for i in range(m.nsensor)}
        start = adr.get("scan2sim_contacts")
        self._contact_span = slice(start, start + SLOT * CONTACT_SLOTS) if start is not None else None
        self.contact_overflow = 0
        """Steps with more contacts than CONTACT_SLOTS (the extra ones are left out)."""
        self._geom_row = self._row[m.geom_bodyid]
        fly = set(self._fly_bodies.tolist())
        roots = {b for b in range(1, m.nbody) if m.body_parentid[b] == 0 and b in fly}
        free = [j for j in range(m.njnt) if m.jnt_type[j] == int(mujoco.mjtJoint.mjJNT_FREE)
                and m.jnt_bodyid[j] in roots]
        self._free_qadr = np.array([m.jnt_qposadr[j] for j in free], dtype=int)
        self._kin = None

    # -- scene -------------------------------------------------------------------------------------------
    def lock(self, names: list[str], q: dict[str, float]):
        """Hold DoFs at `q` for the whole run; takes effect when the scene is built. A body
        whose joints are all held is welded to its parent at that posture (its joints leave
        the compiled model, so the solver carries only what the run moves); the held DoFs
        of a body with a moving one are held by the runner's capped PD at their start."""
        self._locks = [(n, q.get(n, 0.0)) for n in names]

    def _weld(self, locks: dict[str, float]) -> dict[str, float]:
        """Remove the joints of every body whose hinges and slides are all in `locks`, its
        pose in the parent set to the one they give at the current posture. Returns the
        welded DoFs and their values (SI)."""
        m, d = self.m, self.d
        mujoco.mj_kinematics(m, d)
        by_body: dict[str, list] = {}
        for j in self.spec.joints:
            if j.type in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
                by_body.setdefault(j.parent.name, []).append(j)
            elif j.type == mujoco.mjtJoint.mjJNT_FREE:
                by_body.setdefault(j.parent.name, []).append(None)
        welded = {}
        for body_name, joints in by_body.items():
            if None in joints or not all(j.name in locks for j in joints):
                continue
            body = self.spec.body(body_name)
            if body.frame is not None:
                continue  # its pose is relative to a frame: left to the PD hold
            b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body_name)
            parent = m.body_parentid[b]
            rot = d.xmat[parent].reshape(3, 3)
            inverse = np.zeros(4)
            mujoco.mju_negQuat(inverse, d.xquat[parent])
            quat = np.zeros(4)
            mujoco.mju_mulQuat(quat, inverse, d.xquat[b])
            body.pos = rot.T @ (d.xpos[b] - d.xpos[parent])
            body.alt.type = mujoco.mjtOrientation.mjORIENTATION_QUAT
            body.quat = quat
            for j in joints:
                welded[j.name] = locks[j.name]
                self.spec.delete(j)
        return welded

    def _add_actuators(self):
        """One position actuator per DoF that is not welded: force = K (ctrl − q) − D q̇,
        limited to ± the cap; gains, cap and ctrl are written before each block (_prepare)."""
        for name in self.dof_names:
            if name in self._fixed:
                continue
            a = self.spec.add_actuator(name=f"scan2sim_pd_{name}", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
            a.gaintype = mujoco.mjtGain.mjGAIN_FIXED
            a.biastype = mujoco.mjtBias.mjBIAS_AFFINE
            a.gainprm = [0.0] * 10
            a.biasprm = [0.0] * 10
            a.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
            a.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
            cap = self.max_torque[self._col[name]] * self._force_scale[self._col[name]]
            a.forcerange = [-cap, cap]

    def build_scene(self, start_q, stance_q=None):
        self.reset(start_q)
        scene = self.scene
        # A fresh spec: MjSpec deletes joints far more slowly once it has been compiled.
        self.spec = self._load_spec()
        self._add_armature()
        self._fixed = self._weld(dict(getattr(self, "_locks", [])))
        self._add_actuators()
        if scene.contact_links is not None:
            touching_only(self.spec, scene.contact_links)
        if scene.ball is not None:
            centre, pitch, fit = place_ball(self, scene.ball, stance_q or [start_q])
            self.spec.option.gravity = pitched_gravity(gravity(self.u) * self.physics.gravity / 9.81, pitch)
            add_ball(self.spec, scene.ball, centre, self.u)
            self.ball = {"radius": scene.ball.radius, "mass": scene.ball.mass, "friction": scene.ball.friction,
                         "position": [float(v) for v in centre], "pitch": pitch, "fit": fit}
        else:
            self.ground_height = self._lowest_point()
            add_floor(self.spec, self.ground_height, scene.friction, self.u)
        add_projectiles(self.spec, scene.projectiles, self.u)
        self._add_sensors()
        stiffen_contacts(self.spec, self.timestep, self.physics.contact_softness)
        for a, b in scene.self_collisions:
            add_pair(self.spec, self._collision_geom(a), self._collision_geom(b))
        pair_with_scene(self.spec)
        self._compile()
        self._index()
        self.start_q = {**self.start_q, **self._fixed}
        self._pending = sorted(range(len(scene.projectiles)), key=lambda k: scene.projectiles[k].time)
        self.reset(start_q)
        self._inertia = self._effective_inertia_now()
        self.loop_kind = "c" if step_loop() is not None else "python"
        """Which plan_raw loop runs (the C one is built here on first use, not in the run)."""

    def physics_notes(self) -> dict:
        return {"mujoco_step_loop": self.loop_kind}

    def fork_advice(self, keep_out: bool) -> None:
        # The log process decodes recorded arrays; it never reads the simulation's MjData.
        advise = fork_advice()
        if advise is not None and self.d is not None:
            advise(self.d._address, int(keep_out))

    def _add_sensors(self):
        """The contacts of each step, computed by MuJoCo in the step itself: one sensor
        that reports every contact (force, point, frame), in MuJoCo's contact order, so
        that the geoms recorded beside it say which links touched. Per-link sensors
        each scan every contact, every step (docs/performance.md)."""
        if any(g.contype or g.conaffinity for g in self.spec.geoms):
            self.spec.add_sensor(name="scan2sim_contacts", type=mujoco.mjtSensor.mjSENS_CONTACT,
                                 intprm=[CONTACT_FIELDS, 0, CONTACT_SLOTS])

    def _add_armature(self):
        """Armature on the body's hinges that have none (not on support DoFs). A 0.3 µg
        tarsal segment against a 0.3 mg body made MuJoCo's constraint solver stop on
        garbage forces (a walking insect spun away); a little joint-space inertia, about
        ARMATURE x mass x extent², conditions it without touching gravity or contacts."""
        arm = self.physics.armature
        if arm is None:
            model = self.source.model
            size = model.extent() if model is not None else float(np.ptp(self.d.xpos[self._fly_bodies], axis=0).max()
                                                                    / self.u.length)
            arm = ARMATURE * self.total_mass * size ** 2
        self.armature = float(arm)
        if arm <= 0:
            return
        hinges = set(self.dof_names) - set(self.tether_dofs)
        for j in self.spec.joints:
            if j.name in hinges and j.type == mujoco.mjtJoint.mjJNT_HINGE and not j.armature:
                j.armature = arm * self.u.inertia

    def _collision_geom(self, link: str):
        for g in self.spec.geoms:
            if g.parent.name == link and (g.contype or g.conaffinity):
                return g
        raise UserError(f"self-collision pair names link {link!r}, which has no collision shape in the model")

    def _lowest_point(self) -> float:
        m, d = self.m, self.d
        lows = []
        for g in range(m.ngeom):
            if not (m.geom_contype[g] or m.geom_conaffinity[g]):
                continue
            centre, half = m.geom_aabb[g, :3], m.geom_aabb[g, 3:]
            rot = d.geom_xmat[g].reshape(3, 3)
            lows.append(d.geom_xpos[g][2] + (rot @ centre)[2] - np.abs(rot[2]) @ half)
        return min(lows) / self.u.length if lows else 0.0

    # -- control -----------------------------------------------------------------------------------------
    def reset(self, q=None):
        q = self.start_q if q is None else q
        d = self.d
        mujoco.mj_resetData(self.m, d)
        for i, k in enumerate(self._live):
            d.qpos[self._qadr[i]] = q.get(self.dof_names[k], 0.0) * self._pos_scale[k]
        for k in range(len(self.scene.projectiles)):
            self._park(k)
        self.time = 0.0
        mujoco.mj_forward(self.m, d)

    def _park(self, k):
        j = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_JOINT, f"scan2sim_projectile_{k}")
        if j < 0:
            return
        a, v = self.m.jnt_qposadr[j], self.m.jnt_dofadr[j]
        self.d.qpos[a:a + 7] = [PARK * self.u.length, k * self.u.length, 0, 1, 0, 0, 0]
        self.d.qvel[v:v + 6] = 0

    def _effective_inertia_now(self) -> np.ndarray:
        m, d = self.m, self.d
        mujoco.mj_forward(m, d)
        eye = np.zeros((m.nv, m.nv))
        for i in self._vadr:
            eye[i, i] = 1.0
        out = np.zeros((m.nv, m.nv))
        mujoco.mj_solveM(m, d, out, eye)
        inertia = np.full(len(self.dof_names), np.nan)
        inertia[self._live] = 1.0 / np.array([out[i, i] for i in self._vadr])
        return inertia

    def columns(self, names):
        return np.array([self._col[n] for n in names], dtype=int)

    def effective_inertia(self, cols) -> np.ndarray:
        inertia = self._inertia if self._inertia is not None else self._effective_inertia_now()
        scale = np.where(self._pos_scale == 1.0, self.u.inertia, self.u.mass)
        return (inertia / scale)[np.atleast_1d(cols)]

    def set_position_targets(self, cols, q, qd, kp, kd, max_force):
        """PyBullet's PD law Kp (q* − q)/dt² + Kd (q̇* − q̇)/dt per unit effective inertia I:
        the actuator's stiffness Kp I/dt², damping Kd I/dt, its ctrl the target moved to
        q* + (Kd dt / Kp) q̇* to carry the target velocity, its force capped at `max_force`
        (NaN: the DoF's default cap). Welded DoFs ignore it."""
        cols = np.asarray(cols, dtype=int)
        dt = self.timestep
        kp, kd = np.asarray(kp, float), np.asarray(kd, float)
        inertia = self._inertia if self._inertia is not None else self._effective_inertia_now()
        self._target[cols] = self._ctrl_targets(cols, q, qd, kp, kd)
        # MuJoCo integrates the actuator's damping implicitly, (I + dt D) Δv = dt (K e + D (q̇* − v)):
        # these K, D give PyBullet's explicit Δv = Kp e / dt + Kd (q̇* − v) exactly for one DoF.
        stretch = 1.0 / (1.0 - np.minimum(kd, KD_MAX))
        self._stiff[cols] = kp * inertia[cols] / dt ** 2 * stretch
        self._damp[cols] = np.minimum(kd, KD_MAX) * inertia[cols] / dt * stretch
        self._cap[cols] = resolve_caps(max_force, self.max_torque, cols) * self._force_scale[cols]
        self._mode[cols] = 1

    def _ctrl_targets(self, cols, q, qd, kp, kd) -> np.ndarray:
        """The actuators' ctrl q* + (Kd dt / Kp) q̇* in file units (q, qd: one row or a block)."""
        lead = np.divide(kd * self.timestep, kp, out=np.zeros_like(kp), where=kp > 0)
        return (np.asarray(q) + lead * np.asarray(qd)) * self._pos_scale[cols]

    def set_torques(self, cols, tau):
        self._pd[cols] = np.asarray(tau) * self._force_scale[cols]
        self._mode[cols] = 0

    def _prepare(self):
        """Write the motor commands into the model and data (PD actuators, torques)."""
        m, d = self.m, self.d
        has = self._act >= 0
        pd = (self._mode == 1) & has
        a = self._act[pd]
        m.actuator_gainprm[a, 0] = self._stiff[pd]
        m.actuator_biasprm[a, 1] = -self._stiff[pd]
        m.actuator_biasprm[a, 2] = -self._damp[pd]
        m.actuator_forcerange[a, 0] = -self._cap[pd]
        m.actuator_forcerange[a, 1] = self._cap[pd]
        d.ctrl[a] = self._target[pd]
        off = self._act[has & ~pd]
        m.actuator_gainprm[off, 0] = 0.0
        m.actuator_biasprm[off, 1:3] = 0.0
        d.ctrl[off] = 0.0
        torque = np.where(self._mode == 1, 0.0, self._pd)
        d.qfrc_applied[self._vadr] = torque[self._live]

    def step(self):
        self._throw()
        self._prepare()
        mujoco.mj_step(self.m, self.d)
        self.time += self.timestep

    def run_plan(self, cols, q, qd, kp, kd, max_force):
        return self.decode(self.plan_raw(cols, q, qd, kp, kd, max_force))

    def raw_layout(self) -> dict[str, tuple[tuple, type]]:
        """Per-step shape and dtype of each array plan_raw records."""
        m, f = self.m, np.float64
        layout = {"qpos": ((m.nq,), f), "qvel": ((m.nv,), f), "sens": ((m.nsensordata,), f),
                  "geom": ((CONTACT_SLOTS, 2), np.int32), "act": ((m.nv,), f)}
        if self._poses_in_loop():
            layout.update(xpos=((m.nbody, 3), f), xquat=((m.nbody, 4), f), xipos=((m.nbody, 3), f),
                          xaxis=((len(self._ball_joints()), 3), f))
        return layout

    def _poses_in_loop(self) -> bool:
        """Whether the step loop records the body poses: a step's forward pass computes them
        for the state it starts from (the previous row's), except under RK4, whose later
        stages overwrite them."""
        return self.m.opt.integrator != int(mujoco.mjtIntegrator.mjINT_RK4)

    def _ball_joints(self) -> np.ndarray:
        return np.asarray(self._ball_jnt if self._ball_jnt is not None else [], dtype=np.int32)

    def plan_raw(self, cols, q, qd, kp, kd, max_force, out: dict | None = None) -> dict:
        """The step loop with nothing in Python but the ctrl update, mj_step and copies of
        what the step computed (state, contacts, actuator forces, body poses) into `out`
        (arrays with a leading step axis, e.g. shared memory); `decode` makes them
        observations."""
        cols = np.asarray(cols, dtype=int)
        n = len(q)
        self.set_position_targets(cols, q[0], qd[0], kp, kd, max_force)
        self._throw()
        self._prepare()
        d = self.d
        acts = self._act[cols]
        live = acts >= 0
        targets = self._ctrl_targets(cols, q, qd, np.asarray(kp, float), np.asarray(kd, float))[:, live]
        acts = acts[live]
        # The PD actuators were added in one run: write the ctrl of all of them through one
        # strided view (the unplanned ones keep their values) instead of a scattered index.
        lo = int(acts.min()) if len(acts) else 0
        hi = int(acts.max()) + 1 if len(acts) else 0
        ctrl = d.ctrl[lo:hi]
        full = np.repeat(ctrl[None].copy(), n, axis=0)
        full[:, acts - lo] = targets
        raw = {k: v[:n] for k, v in out.items()} if out is not None else self._raw(n)
        raw["applied"] = self._qfrc_applied[self._vadr].copy()
        loop = step_loop()
        if loop is not None:
            self._plan_native(loop, raw, full, lo, n)
        else:
            self._plan_python(raw, full, ctrl, n)
        dt = self.timestep
        raw["time"] = self.time - dt * np.arange(n - 1, -1, -1)
        return raw

    def _plan_native(self, loop, raw, full, ctrl_lo, n):
        """plan_raw's loop in C (mujoco_loop.c), stopping where a projectile is due."""
        fn, step, kinematics = loop
        full = np.ascontiguousarray(full)
        arrays = [raw[k] for k in ("qpos", "qvel", "sens", "geom", "act")]
        joints = self._ball_joints()
        poses = [raw[k] for k in POSES[:3]] if "xpos" in raw else []
        assert all(a.flags.c_contiguous for a in arrays + poses)
        pose_args = [a.ctypes.data for a in poses] + [joints.ctypes.data, len(joints), raw["xaxis"].ctypes.data] \
            if poses else [None, None, None, None, 0, None]
        time = ctypes.c_double(self.time)
        i = 0
        while i < n:
            due = self.scene.projectiles[self._pending[0]].time if self._pending else np.inf
            i = fn(step, kinematics, self.m._address, self.d._address, i, n, ctrl_lo, full.shape[1],
                   full.ctypes.data, CONTACT_SLOTS, ctypes.byref(time), self.timestep, due,
                   *(a.ctypes.data for a in arrays), *pose_args)
            self.time = time.value
            if i < n:
                thrown = len(self._pending)
                self._throw()
                if len(self._pending) == thrown:
                    raise RuntimeError("the C step loop stopped for a projectile that is not due")

    def _plan_python(self, raw, full, ctrl, n):
        m, d = self.m, self.d
        qpos, qvel, sens, act = self._qpos, self._qvel, self._sens, self._qfrc_actuator
        RQ, RV, RS, RG, RA = (raw[k] for k in ("qpos", "qvel", "sens", "geom", "act"))
        poses = "xpos" in raw
        joints = self._ball_joints()

        def copy_poses(i):  # as the C loop: row i's kinematics are d's before the next step
            raw["xpos"][i], raw["xquat"][i], raw["xipos"][i] = d.xpos, d.xquat, d.xipos
            raw["xaxis"][i] = d.xaxis[joints]

        nu = m.nu
        step, dt = mujoco.mj_step, self.timestep
        fresh = True  # nothing stepped since the last throw: d's kinematics belong to no row
        for i in range(n):
            if self._due():
                if poses and not fresh:
                    mujoco.mj_kinematics(m, d)
                    copy_poses(i - 1)
                self._throw()
                fresh = True
            ctrl[:] = full[i]
            step(m, d)
            self.time += dt
            if poses and not fresh:
                copy_poses(i - 1)
            fresh = False
            RQ[i] = qpos
            RV[i] = qvel
            RS[i] = sens
            g = d.contact.geom
            RG[i, :len(g)] = g[:CONTACT_SLOTS]
            if nu:
                RA[i] = act
        if poses and not fresh:
            mujoco.mj_kinematics(m, d)
            copy_poses(n - 1)

    def quick(self, raw) -> Steps:
        """What the divergence check needs (time, q, qd, the free roots' positions as link
        positions and centre of mass), cheaply: hinged links cannot leave their root."""
        n = len(raw["time"])
        empty = np.zeros((n, 0))
        q, qd = self._joint_state(raw["qpos"], raw["qvel"])
        roots = raw["qpos"][:, self._free_qadr[:, None] + np.arange(3)] / self.u.length
        com = roots.mean(axis=1) if len(self._free_qadr) else np.zeros((n, 3))
        return Steps(raw["time"], q, qd, empty, roots, empty, empty, empty, empty, com)

    def _raw(self, n, poses: bool = True):
        raw = {k: np.zeros((n, *shape), dtype) for k, (shape, dtype) in self.raw_layout().items()
               if poses or k not in POSES}
        raw["applied"] = self._qfrc_applied[self._vadr].copy()
        return raw

    def _joint_state(self, qpos, qvel) -> tuple[np.ndarray, np.ndarray]:
        """(q, q̇) per DoF in SI over recorded states; welded DoFs at their held value, still."""
        n = len(qpos)
        if not len(self._welded):
            q, qd = qpos.take(self._qadr, axis=1), qvel.take(self._vadr, axis=1)
        else:
            q, qd = np.empty((n, len(self.dof_names))), np.zeros((n, len(self.dof_names)))
            q[:, self._live], qd[:, self._live] = qpos[:, self._qadr], qvel[:, self._vadr]
            q[:, self._welded] = self._welded_q / self._pos_scale[self._welded]
        if not self._all_hinges:
            q, qd = q / self._pos_scale, qd / self._pos_scale
        return q, qd

    def _due(self) -> bool:
        return bool(self._pending) and self.scene.projectiles[self._pending[0]].time <= self.time + 1e-12

    def _throw(self):
        while self._due():
            k = self._pending.pop(0)
            p = self.scene.projectiles[k]
            j = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_JOINT, f"scan2sim_projectile_{k}")
            a, v = self.m.jnt_qposadr[j], self.m.jnt_dofadr[j]
            direction = np.asarray(p.direction, dtype=float)
            direction /= np.linalg.norm(direction)
            L = self.u.length
            self.d.qpos[a:a + 3] = (self._com() - direction * p.distance) * L
            self.d.qpos[a + 3:a + 7] = [1, 0, 0, 0]
            self.d.qvel[v:v + 3] = direction * p.speed * L
            self.d.qvel[v + 3:v + 6] = 0

    # -- observation -------------------------------------------------------------------------------------
    def _com(self) -> np.ndarray:
        b = self._fly_bodies
        w = self.m.body_mass[b]
        return w @ self._xipos[b] / max(w.sum(), 1e-300) / self.u.length

    def link_points(self, names):
        ids = [mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_BODY, n) for n in names]
        return self.d.xpos[ids] / self.u.length

    def link_poses(self, names) -> tuple[np.ndarray, np.ndarray]:
        """Link frame origins (SI) and orientations (w, x, y, z) at the current state."""
        ids = [mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_BODY, n) for n in names]
        return self.d.xpos[ids] / self.u.length, self.d.xquat[ids].copy()

    def centre_of_mass(self) -> np.ndarray:
        return self._com()

    def observe(self) -> Observation:
        raw = self._raw(1, poses=False)  # d's poses are the last step's start: computed afresh
        raw["qpos"][0], raw["qvel"][0], raw["sens"][0], raw["act"][0] = self._qpos, self._qvel, self._sens, \
            self._qfrc_actuator
        g = self.d.contact.geom
        raw["geom"][0, :len(g)] = g[:CONTACT_SLOTS]
        raw["time"] = np.array([self.time])
        return self.decode(raw).row(0)

    def _kinematics(self, raw):
        """Link poses, centre of mass and the ball's angular velocity at each recorded state:
        the step loop's copies where it made them (raw's POSES), else MuJoCo's own
        kinematics of each state on a scratch MjData."""
        m, u = self.m, self.u
        joints = self._ball_joints()
        xpos, xquat, xipos, axes = (raw[k] for k in POSES) if "xpos" in raw else \
            self._kinematics_of(raw["qpos"], joints)
        body = self._body
        # The fly's centre of mass: every body's weighted by its share of the fly's mass
        # (zero for the rest), one matrix product per state.
        com = xipos.transpose(0, 2, 1) @ self._fly_share
        # The ball's three hinges sit in one body on the world: its angular velocity is the
        # sum of their world axes times their rates.
        spin = (raw["qvel"][:, None, m.jnt_dofadr[joints]] @ axes)[:, 0] if len(joints) else None
        return xpos.take(body, axis=1) / u.length, xquat.take(body, axis=1), com / u.length, spin

    def _kinematics_of(self, qpos, joints):
        """Every body's pose and centre of mass, and the given joints' axes, at each state."""
        m = self.m
        if self._kin is None:
            self._kin = mujoco.MjData(m)
        k = self._kin
        n = len(qpos)
        xpos, xquat, xipos = np.empty((n, m.nbody, 3)), np.empty((n, m.nbody, 4)), np.empty((n, m.nbody, 3))
        axes = np.empty((n, len(joints), 3))
        # The C loop pays off over many states; a single observation is cheaper in Python.
        native = kinematics_loop() if n > 4 else None
        if native is not None:
            fn, kinematics = native
            qpos = np.ascontiguousarray(qpos)
            fn(kinematics, m._address, k._address, n, qpos.ctypes.data, xpos.ctypes.data, xquat.ctypes.data,
               xipos.ctypes.data, joints.ctypes.data, len(joints), axes.ctypes.data)
        else:
            kq, kx, kr, ki, ka = k.qpos, k.xpos, k.xquat, k.xipos, k.xaxis
            for i in range(n):
                kq[:] = qpos[i]
                mujoco.mj_kinematics(m, k)
                xpos[i] = kx
                xquat[i] = kr
                xipos[i] = ki
                axes[i] = ka[joints]
        return xpos, xquat, xipos, axes

    def _contacts(self, sens, geom, nl):
        """Per link and step: summed normal and friction force (SI, on the link) and the
        normal-force-weighted contact point, from the step's contact list."""
        n = len(sens)
        point = np.full((n, nl, 3), np.nan)
        if self._contact_span is None:
            return np.zeros((n, nl, 3)), np.zeros((n, nl, 3)), point
        slots = sens[:, self._contact_span].reshape(n, CONTACT_SLOTS, SLOT)
        found = slots[:, 0, 0].astype(int)
        self.contact_overflow += int(np.count_nonzero(found > CONTACT_SLOTS))
        step, slot = np.nonzero(np.arange(CONTACT_SLOTS) < np.minimum(found, CONTACT_SLOTS)[:, None])
        if not len(step):
            return np.zeros((n, nl, 3)), np.zeros((n, nl, 3)), point
        c = slots[step, slot]
        f, p, nrm, t1 = c[:, 1:4], c[:, 4:7], c[:, 7:10], c[:, 10:13]
        # MuJoCo's contact frame: normal from geom1 to geom2; the force is what geom1 exerts on geom2.
        fn = f[:, :1] * nrm
        ft = f[:, 1:2] * t1 + f[:, 2:3] * np.cross(nrm, t1)
        weight = np.abs(f[:, 0]) + 1e-300
        g = geom[step, slot].astype(int)
        # Both sides of each contact, as (link-step index, sign): the force acts on geom2, its
        # reaction on geom1. Sums over the touched (step, link) cells only.
        rows = [self._geom_row[g[:, side]] for side in (0, 1)]
        on = [r >= 0 for r in rows]
        at = np.concatenate([step[o] * nl + r[o] for r, o in zip(rows, on)])
        sign = np.concatenate([np.full(int(o.sum()), s) for o, s in zip(on, (-1.0, 1.0))])
        pick = np.concatenate([np.flatnonzero(o) for o in on])

        where, at = np.unique(at, return_inverse=True)

        def total(values):
            return np.bincount(at, weights=values, minlength=len(where))

        def vector(v):
            out = np.zeros((n * nl, 3))
            out[where] = np.stack([total(v[pick, j] * sign) for j in range(3)], axis=-1)
            return out.reshape(n, nl, 3)

        normal, friction = vector(fn), vector(ft)
        w = weight[pick]
        centre = np.stack([total(w * p[pick, j]) for j in range(3)], axis=-1) / total(w)[:, None]
        point.reshape(-1, 3)[where] = centre
        u = self.u
        return normal / u.force, friction / u.force, point / u.length

    def decode(self, raw) -> Steps:
        """MuJoCo's arrays over steps -> SI observations (vectorised over the steps, but for
        the kinematics, which MuJoCo computes per state)."""
        m = self.m
        nl = len(self.link_names)
        q, qd = self._joint_state(raw["qpos"], raw["qvel"])
        # A welded joint's torque is carried inside the rigid body MuJoCo made of it: not computed.
        tau = np.full(q.shape, np.nan)
        tau[:, self._live] = (raw["applied"] + raw["act"][:, self._vadr]) / self._force_scale[self._live]
        pos, quat, com, ball = self._kinematics(raw)
        normal, friction, point = self._contacts(raw["sens"], raw["geom"], nl)
        steps = Steps(raw["time"], q, qd, tau, pos, quat, normal, friction, point, com)
        if self._ball_jnt is not None:
            steps.ball_rotation = raw["qpos"][:, m.jnt_qposadr[self._ball_jnt]]
            steps.ball_angular_velocity = ball
        return steps

    def close(self):
        self.m = self.d = self._kin = None
