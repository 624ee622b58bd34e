"""PyBullet: SDF (loadSDF) and URDF (loadURDF, inertia from the file). The file may
be in mm-g (PyBullet's contact tolerances assume bodies larger than ~2 cm); all
values crossing this interface are SI."""

from __future__ import annotations

import numpy as np
import pybullet as pb

from scan2sim.errors import UserError
from scan2sim.exporters.model import shared_contact
from scan2sim.exporters.units import gravity

from ..scene import Physics, Scene
from ..source import ModelSource
from ..treadmill import pitched_gravity
from .base import Engine, Observation, place_ball, resolve_caps, torque_caps
from .pybullet_scene import add_ball, add_floor



def _xyzw_to_wxyz(q):
    return np.array([q[3], q[0], q[1], q[2]])


class PyBulletEngine(Engine):
    name = "pybullet"

    def __init__(self, source: ModelSource, scene: Scene, physics: Physics):
        self.source, self.scene, self.physics = source, scene, physics
        self.u = u = source.units
        self.timestep = physics.timestep
        self.time = 0.0
        self.c = c = pb.connect(pb.DIRECT)
        pb.setGravity(*(gravity(u) * physics.gravity / 9.81), physicsClientId=c)
        params = dict(fixedTimeStep=physics.timestep, numSolverIterations=physics.solver_iterations, numSubSteps=0)
        for key, value in (("erp", physics.erp), ("globalCFM", physics.cfm), ("contactERP", physics.contact_erp),
                           ("frictionERP", physics.friction_erp)):
            if value is not None:
                params[key] = value
        pb.setPhysicsEngineParameter(**params, physicsClientId=c)
        self.body = self._load()
        self._index_joints()
        self._choose_links()
        self._disable_default_motors()
        model = source.model
        self.max_torque = torque_caps(model, self.dof_names, self.total_mass, model.extent() if model is not None
                                      else float(np.ptp(self._link_frames(list(range(-1, pb.getNumJoints(
                                          self.body, physicsClientId=c))))[0], axis=0).max()))
        """Per DoF, the PD motors' default cap (SI; engines.base.torque_caps)."""
        self.start_q = {n: 0.0 for n in self.dof_names}
        self.ball = None
        self.ball_body = None
        self.ground = None
        self._pending_projectiles = sorted(scene.projectiles, key=lambda p: p.time)
        self._projectiles = []

    # -- loading -----------------------------------------------------------------------------------------
    def _load(self) -> int:
        path, c = str(self.source.path), self.c
        try:
            if self.source.fmt == "sdf":
                bodies = pb.loadSDF(path, physicsClientId=c)
            else:
                fixed = self.source.model is not None and self.source.model.base == "fixed"
                bodies = [pb.loadURDF(path, useFixedBase=fixed, physicsClientId=c,
                                      flags=pb.URDF_USE_INERTIA_FROM_FILE | pb.URDF_MAINTAIN_LINK_ORDER)]
        except pb.error as e:
            raise UserError(f"PyBullet cannot load model {self.source.given} ({e}); check it with "
                            "'scan2sim validate'") from None
        if not bodies:
            raise UserError(f"PyBullet found no model in {self.source.given}")
        return max(bodies, key=lambda b: pb.getNumJoints(b, physicsClientId=c))

    def _index_joints(self):
        b, c = self.body, self.c
        self._link_index = {pb.getBodyInfo(b, physicsClientId=c)[0].decode(): -1}
        dofs, self._dof_type = {}, {}
        self._joint_limits = {}
        for i in range(pb.getNumJoints(b, physicsClientId=c)):
            info = pb.getJointInfo(b, i, physicsClientId=c)
            self._link_index[info[12].decode()] = i
            if info[2] in (pb.JOINT_REVOLUTE, pb.JOINT_PRISMATIC):
                name = info[1].decode()
                dofs[name] = i
                self._dof_type[name] = "hinge" if info[2] == pb.JOINT_REVOLUTE else "slide"
        model = self.source.model
        if model is not None:
            missing = [d.name for d in model.dofs if d.name not in dofs]
            if missing:
                raise UserError(f"{self.source.path} does not have the DoFs {', '.join(missing[:5])} its model "
                                "describes; re-export the model")
            names = [d.name for d in model.dofs]
        else:
            names = list(dofs)
        self.dof_names = names
        self._dof_idx = np.array([dofs[n] for n in names], dtype=int)
        self._dof_pos_scale = np.array([1.0 if self._dof_type[n] == "hinge" else self.u.length for n in names])
        self._dof_force_scale = np.array([self.u.torque if self._dof_type[n] == "hinge" else self.u.force
                                          for n in names])
        self._dof_col = {n: k for k, n in enumerate(names)}
        world = model.world_joint if model is not None else None
        self.tether_dofs = [d.name for d in world.dofs] if world is not None else [
            n for n in names if "support" in n.lower()]

    def _choose_links(self):
        b, c, model = self.body, self.c, self.source.model
        self._mass = {}
        for name, i in self._link_index.items():
            self._mass[name] = pb.getDynamicsInfo(b, i, physicsClientId=c)[0] / self.u.mass
        self.total_mass = float(sum(self._mass.values()))
        with_shape = {name for name, i in self._link_index.items()
                      if pb.getCollisionShapeData(b, i, physicsClientId=c)}
        if model is not None:
            names = [lk.name for lk in model.links if lk.name in self._link_index]
        else:
            names = [n for n in self._link_index if self._mass[n] > 0 or n in with_shape]
        self.link_names = names
        self._link_idx = [self._link_index[n] for n in names]
        self._row = {self._link_index[n]: k for k, n in enumerate(names)}
        self._with_shape = with_shape
        self._mass_idx = [(i, self._mass[n]) for n, i in self._link_index.items() if self._mass[n] > 0]
        locals_ = {}
        for n, i in self._link_index.items():
            d = pb.getDynamicsInfo(b, i, physicsClientId=c)
            locals_[i] = (d[3], d[4])
        self._base_inertial = locals_[-1]
        # One getLinkStates call per observation serves the link frames and the centre of mass.
        self._state_idx = sorted({i for i in self._link_idx if i >= 0} | {i for i, _ in self._mass_idx if i >= 0})
        at = {i: k for k, i in enumerate(self._state_idx)}
        self._frame_rows = np.array([at.get(i, -1) for i in self._link_idx], dtype=int)
        self._mass_rows = np.array([at.get(i, -1) for i, _ in self._mass_idx], dtype=int)
        self._mass_w = np.array([m for _, m in self._mass_idx])
        self._dof_list = self._dof_idx.tolist()
        self._base_used = bool((self._frame_rows < 0).any() or (self._mass_rows < 0).any())
        # Log row of each PyBullet link index + 1 (index -1 is the base); len(links) = not logged.
        self._row_lookup = np.full(pb.getNumJoints(b, physicsClientId=c) + 1, len(names), dtype=int)
        for i, r in self._row.items():
            self._row_lookup[i + 1] = r

    def _apply_contacts(self) -> None:
        """The Model's contact properties, per link as PyBullet holds them: each one that
        all of a link's collision shapes share; a link none of whose shapes collides
        leaves every collision filter."""
        model, u = self.source.model, self.u
        if model is None:
            return
        for lk in model.links:
            i = self._link_index.get(lk.name)
            if i is None or not lk.collisions:
                continue
            shared = shared_contact(lk.collisions, ("friction", "torsional", "rolling", "restitution", "stiffness",
                                                    "damping"))
            args = {}
            # (PyBullet's SDF loader leaves the sliding friction at 0.5 whatever the file says.)
            for field, key, scale in (("friction", "lateralFriction", 1.0), ("torsional", "spinningFriction", u.length),
                                      ("rolling", "rollingFriction", u.length), ("restitution", "restitution", 1.0)):
                if field in shared:
                    args[key] = float(shared[field]) * scale
            if "stiffness" in shared and "damping" in shared:  # PyBullet takes the two together
                args.update(contactStiffness=float(shared["stiffness"]) * u.mass,
                            contactDamping=float(shared["damping"]) * u.mass)
            if args:
                pb.changeDynamics(self.body, i, physicsClientId=self.c, **args)
            if not any(c.contact.collides for c in lk.collisions):
                pb.setCollisionFilterGroupMask(self.body, i, 0, 0, physicsClientId=self.c)

    def _disable_default_motors(self):
        n = pb.getNumJoints(self.body, physicsClientId=self.c)
        pb.setJointMotorControlArray(self.body, list(range(n)), pb.VELOCITY_CONTROL, forces=[0.0] * n,
                                     physicsClientId=self.c)

    # -- scene -------------------------------------------------------------------------------------------
    def build_scene(self, start_q: dict[str, float], stance_q: list[dict[str, float]] | None = None):
        """Place the body at `start_q`, then add the ground or the ball under the legs
        (`stance_q`: postures over a replay, to find where the tarsi reach)."""
        self.reset(start_q)
        scene, c = self.scene, self.c
        contact = set(scene.contact_links) if scene.contact_links is not None else None
        if contact is not None:
            for name, i in self._link_index.items():
                if name not in contact:
                    # PyBullet pairs collide when (group A & mask B) OR (group B & mask A):
                    # a zero mask alone still collides with everything; the group must go too.
                    pb.setCollisionFilterGroupMask(self.body, i, 0, 0, physicsClientId=c)
        self._apply_contacts()
        for a, b in scene.self_collisions:
            for n in (a, b):
                if n not in self._link_index:
                    raise UserError(f"self-collision pair names link {n!r}, which the model does not have")
            pb.setCollisionFilterPair(self.body, self.body, self._link_index[a], self._link_index[b], 1,
                                      physicsClientId=c)
        if scene.ball is not None:
            self._add_ball(stance_q)
        else:
            self._add_ground()
        self.reset(start_q)
        self._cap_damping()

    def _cap_damping(self):
        """PyBullet applies joint damping as an explicit torque −c q̇, which overshoots when
        c dt exceeds the DoF's effective inertia I (and diverges past 2 I): a scanned insect's
        1e-9 N m s on a leg of ~1e-13 kg m² blew up in three steps. Such DoFs get c = I / dt,
        which removes the joint's velocity in one step -- what an implicit integrator (MuJoCo's)
        does with any damping that large. The capped DoFs are listed in `damping_capped`."""
        model = self.source.model
        self.damping_capped: dict[str, float] = {}
        if model is None:
            return
        c = np.array([d.damping for d in model.dofs], dtype=float)
        if not (c > 0).any():
            return
        cols = np.flatnonzero(c > 0)
        limit = self.effective_inertia(cols) / self.timestep
        for col, damping, cap in zip(cols, c[cols], limit):
            if damping > cap:
                name = self.dof_names[col]
                scale = self.u.torque if self._dof_type[name] == "hinge" else self.u.mass
                pb.changeDynamics(self.body, int(self._dof_idx[col]), jointDamping=float(cap * scale),
                                  physicsClientId=self.c)
                self.damping_capped[name] = float(cap)

    def _lowest_point(self) -> float:
        zs = [pb.getAABB(self.body, i, physicsClientId=self.c)[0][2] for n, i in self._link_index.items()
              if n in self._with_shape]
        return min(zs) / self.u.length if zs else 0.0

    def _add_ground(self):
        self.ground_height = self._lowest_point()
        self.ground = add_floor(self.c, self.ground_height, self.scene.friction, self.u)

    def _add_ball(self, stance_q):
        ball = self.scene.ball
        centre, pitch, fit = place_ball(self, ball, stance_q or [self.start_q])
        self.reset()
        pb.setGravity(*pitched_gravity(gravity(self.u) * self.physics.gravity / 9.81, pitch), physicsClientId=self.c)
        self.ball_body = add_ball(self.c, ball, centre, self.u)
        self.ball = {"radius": ball.radius, "mass": ball.mass, "friction": ball.friction,
                     "position": [float(v) for v in centre], "pitch": pitch, "fit": fit}

    # -- control -----------------------------------------------------------------------------------------
    def lock(self, names: list[str], q: dict[str, float]):
        """PyBullet's joint motors are already constraints: the runner's PD hold locks these."""

    def reset(self, q: dict[str, float] | None = None):
        q = self.start_q if q is None else q
        for name, k in self._dof_col.items():
            pb.resetJointState(self.body, int(self._dof_idx[k]), q.get(name, 0.0) * self._dof_pos_scale[k], 0.0,
                               physicsClientId=self.c)
        if self.ball_body is not None:
            for i in range(3):
                pb.resetJointState(self.ball_body, i, 0.0, 0.0, physicsClientId=self.c)

    def columns(self, names: list[str]) -> np.ndarray:
        return np.array([self._dof_col[n] for n in names], dtype=int)

    def effective_inertia(self, cols) -> np.ndarray:
        """SI inertia each DoF feels at the current posture: 1 / diag(M^-1)."""
        movable = [i for i in range(pb.getNumJoints(self.body, physicsClientId=self.c))
                   if pb.getJointInfo(self.body, i, physicsClientId=self.c)[2] in (pb.JOINT_REVOLUTE, pb.JOINT_PRISMATIC)]
        q = [pb.getJointState(self.body, i, physicsClientId=self.c)[0] for i in movable]
        m = np.asarray(pb.calculateMassMatrix(self.body, q, physicsClientId=self.c))
        extra = m.shape[0] - len(movable)  # six base DoFs for a floating base
        inv = np.diag(np.linalg.inv(m))[extra:]
        at = {j: k for k, j in enumerate(movable)}
        out = []
        for col in np.atleast_1d(cols):
            name = self.dof_names[col]
            scale = self.u.inertia if self._dof_type[name] == "hinge" else self.u.mass
            out.append(1.0 / inv[at[int(self._dof_idx[col])]] / scale)
        return np.asarray(out)

    def _motor(self, cols, kp, kd, max_force):
        """setJointMotorControlArray's joint indices, the DoFs' position scale and the gain
        arguments (plain lists: PyBullet reads them faster than NumPy scalars)."""
        gains = dict(positionGains=np.asarray(kp, float).tolist(), velocityGains=np.asarray(kd, float).tolist(),
                     forces=(resolve_caps(max_force, self.max_torque, cols) * self._dof_force_scale[cols]).tolist(), physicsClientId=self.c)
        return self._dof_idx[cols].tolist(), self._dof_pos_scale[cols], gains

    def set_position_targets(self, cols, q, qd, kp, kd, max_force):
        """PyBullet's own PD (POSITION_CONTROL): kp, kd are its positionGain / velocityGain."""
        idx, s, gains = self._motor(cols, kp, kd, max_force)
        pb.setJointMotorControlArray(self.body, idx, pb.POSITION_CONTROL, targetPositions=(q * s).tolist(),
                                     targetVelocities=(qd * s).tolist(), **gains)

    def run_plan(self, cols, q, qd, kp, kd, max_force):
        """Set the targets, step, observe, with the targets converted for PyBullet once per
        block. Ctrl-C ends the block early: the steps so far are returned and
        `interrupted` holds the exception for the runner to raise once they are logged."""
        from .base import Steps
        idx, s, gains = self._motor(np.asarray(cols, dtype=int), kp, kd, max_force)
        qs, qds = (np.asarray(q) * s).tolist(), (np.asarray(qd) * s).tolist()
        body, control, out = self.body, pb.POSITION_CONTROL, []
        self.interrupted = None
        try:
            for i in range(len(qs)):
                pb.setJointMotorControlArray(body, idx, control, targetPositions=qs[i], targetVelocities=qds[i],
                                             **gains)
                self.step()
                out.append(self.observe())
                if not out[-1].finite():
                    break
        except KeyboardInterrupt as e:
            self.interrupted = e
        return Steps.stack(out) if out else None

    def set_torques(self, cols, tau):
        idx = self._dof_idx[cols].tolist()
        pb.setJointMotorControlArray(self.body, idx, pb.VELOCITY_CONTROL, forces=[0.0] * len(idx),
                                     physicsClientId=self.c)
        pb.setJointMotorControlArray(self.body, idx, pb.TORQUE_CONTROL,
                                     forces=(np.asarray(tau) * self._dof_force_scale[cols]).tolist(),
                                     physicsClientId=self.c)

    def step(self):
        self._throw_projectiles()
        pb.stepSimulation(physicsClientId=self.c)
        self.time += self.timestep

    def _throw_projectiles(self):
        c, L = self.c, self.u.length
        while self._pending_projectiles and self._pending_projectiles[0].time <= self.time + 1e-12:
            p = self._pending_projectiles.pop(0)
            d = np.asarray(p.direction, dtype=float)
            d /= np.linalg.norm(d)
            start = self._com() - d * p.distance
            shape = pb.createCollisionShape(pb.GEOM_SPHERE, radius=p.radius * L, physicsClientId=c)
            body = pb.createMultiBody(p.mass * self.u.mass, shape, basePosition=tuple(start * L), physicsClientId=c)
            pb.resetBaseVelocity(body, tuple(d * p.speed * L), physicsClientId=c)
            self._projectiles.append(body)

    # -- observation -------------------------------------------------------------------------------------
    def _link_frames(self, idx: list[int]):
        pos, quat = np.zeros((len(idx), 3)), np.zeros((len(idx), 4))
        non_base = [i for i in idx if i >= 0]
        states = dict(zip(non_base, pb.getLinkStates(self.body, non_base, computeForwardKinematics=1,
                                                     physicsClientId=self.c))) if non_base else {}
        for k, i in enumerate(idx):
            if i < 0:
                p, o = pb.getBasePositionAndOrientation(self.body, physicsClientId=self.c)
                inv = pb.invertTransform(*self._base_inertial)
                p, o = pb.multiplyTransforms(p, o, *inv)
            else:
                p, o = states[i][4], states[i][5]
            pos[k], quat[k] = p, _xyzw_to_wxyz(o)
        return pos / self.u.length, quat

    def link_points(self, names: list[str]) -> np.ndarray:
        return self._link_frames([self._link_index[n] for n in names])[0]

    def link_poses(self, names: list[str]) -> tuple[np.ndarray, np.ndarray]:
        """Link frame origins (SI) and orientations (w, x, y, z) at the current state."""
        return self._link_frames([self._link_index[n] for n in names])

    def centre_of_mass(self) -> np.ndarray:
        return self._com()

    def _com(self) -> np.ndarray:
        return self._kinematics()[2]

    def _kinematics(self):
        """(link frame positions, quaternions w x y z) of the logged links and the centre
        of mass, SI, from one getLinkStates call."""
        c, L = self.c, self.u.length
        states = pb.getLinkStates(self.body, self._state_idx, computeForwardKinematics=1, physicsClientId=c) \
            if self._state_idx else []
        # One pass over PyBullet's tuples: centre of mass (3), frame position (3), frame xyzw (4).
        table = np.array([s[0] + s[4] + s[5] for s in states]).reshape(-1, 10)
        rows, mrows = self._frame_rows, self._mass_rows
        frames = table[np.maximum(rows, 0), 3:10] if len(table) else np.zeros((len(rows), 7))
        mass_pos = table[np.maximum(mrows, 0), 0:3] if len(table) else np.zeros((len(mrows), 3))
        if self._base_used:
            base_p, base_o = pb.getBasePositionAndOrientation(self.body, physicsClientId=c)
            if (rows < 0).any():
                p, o = pb.multiplyTransforms(base_p, base_o, *pb.invertTransform(*self._base_inertial))
                frames[rows < 0] = (*p, *o)
            mass_pos[mrows < 0] = base_p
        com = self._mass_w @ mass_pos / max(self.total_mass, 1e-300)
        return frames[:, 0:3] / L, frames[:, [6, 3, 4, 5]], com / L

    def observe(self) -> Observation:
        c, b, u = self.c, self.body, self.u
        states = pb.getJointStates(b, self._dof_list, physicsClientId=c) if self._dof_list else ()  # None for []
        joints = np.array([(s[0], s[1], s[3]) for s in states]).reshape(-1, 3)
        q = joints[:, 0] / self._dof_pos_scale
        qd = joints[:, 1] / self._dof_pos_scale
        tau = joints[:, 2] / self._dof_force_scale
        pos, quat, com = self._kinematics()
        nl = len(self.link_names)
        fn, ff, pt = np.zeros((nl, 3)), np.zeros((nl, 3)), np.full((nl, 3), np.nan)
        cps = pb.getContactPoints(bodyA=b, physicsClientId=c)
        if cps:
            # cp: 2 body B, 3 link A, 4 link B, 5/6 points on A/B, 7 normal (B -> A), 9 normal force,
            # 10/11 and 12/13 lateral friction forces and directions; forces act on A.
            t = np.array([(float(cp[2] == b), cp[3], cp[4]) + cp[5] + cp[6] + cp[7]
                          + (cp[9], cp[10]) + cp[11] + (cp[12],) + cp[13] for cp in cps])
            f = t[:, 12:13]
            k = len(t)
            # Both sides of every contact at once: A gets +force at its point, B (when it is
            # this body) -force at its point; per link: normal (3), friction (3), f x point (3), f.
            sides = np.empty((2 * k, 10))
            sides[:k, 0:3] = f * t[:, 9:12]
            sides[:k, 3:6] = t[:, 13:14] * t[:, 14:17] + t[:, 17:18] * t[:, 18:21]
            sides[k:, 0:6] = -sides[:k, 0:6]
            sides[:k, 6:9], sides[k:, 6:9] = f * t[:, 3:6], f * t[:, 6:9]
            sides[:k, 9:10] = sides[k:, 9:10] = f
            lookup = self._row_lookup
            rows = np.concatenate([lookup[t[:, 1].astype(int) + 1],
                                   np.where(t[:, 0] > 0, lookup[t[:, 2].astype(int) + 1], nl)])
            pick = np.zeros((nl + 1, 2 * k))
            pick[rows, np.arange(2 * k)] = 1.0
            acc = (pick @ sides)[:nl]
            fn, ff = acc[:, 0:3], acc[:, 3:6]
            w = acc[:, 9:10]
            np.divide(acc[:, 6:9], w, out=pt, where=w > 0)
        obs = Observation(self.time, q, qd, tau, pos, quat, fn / u.force, ff / u.force, pt / u.length, com)
        if self.ball_body is not None:
            bs = pb.getJointStates(self.ball_body, [0, 1, 2], physicsClientId=c)
            obs.ball_rotation = np.array([s[0] for s in bs])
            obs.ball_angular_velocity = np.asarray(
                pb.getLinkState(self.ball_body, 2, computeLinkVelocity=1, physicsClientId=c)[7])
        return obs

    def physics_notes(self) -> dict:
        return {"pybullet_damping_capped": self.damping_capped} if self.damping_capped else {}

    def close(self):
        if self.c is not None:
            pb.disconnect(self.c)
            self.c = None
