/* The MuJoCo engine's planned step loop (MuJoCoEngine.plan_raw) in C: per step, the PD
   actuators' ctrl written into the data, one mj_step, and copies of what only the step
   knows (joint state, sensor data, contact geoms, actuator forces) and of the body poses
   its forward pass computed. In Python the same loop costs several microseconds a step in
   array copies; here it is well under one. mj_step comes
   in as a pointer from the MuJoCo library Python loaded, so this file links to nothing
   and the structs are those of the headers it was built with (the build is keyed on
   MuJoCo's version). Results are bit-identical to the Python loop
   (tests/test_headless_paths.py). */

#define _DEFAULT_SOURCE /* madvise's MADV_DONTFORK, sysconf: not in strict C11 */

#include <stdint.h>
#include <string.h>
#include <sys/mman.h>
#include <unistd.h>

#include <mujoco/mujoco.h>

typedef void (*step_fn)(const mjModel*, mjData*);

/* Row i's body poses, centres of mass and the given joints' axes, from d. */
static void copy_poses(const mjModel* m, const mjData* d, size_t i, mjtNum* xpos, mjtNum* xquat,
                       mjtNum* xipos, const int* joints, int njoints, mjtNum* xaxis) {
  int nb = m->nbody;
  memcpy(xpos + i * nb * 3, d->xpos, sizeof(mjtNum) * nb * 3);
  memcpy(xquat + i * nb * 4, d->xquat, sizeof(mjtNum) * nb * 4);
  memcpy(xipos + i * nb * 3, d->xipos, sizeof(mjtNum) * nb * 3);
  for (int k = 0; k < njoints; k++) {
    memcpy(xaxis + (i * njoints + k) * 3, d->xaxis + 3 * joints[k], sizeof(mjtNum) * 3);
  }
}

/* Runs steps [start, n) of a block and returns the step it stopped before: n, or the
   first step at which a projectile is due (time + 1e-12 >= throw_at), so that the caller
   throws it and calls again from there. Arrays have a leading step axis of the block;
   targets holds ctrl[ctrl_lo : ctrl_lo + ctrl_n] per step.

   With xpos (not NULL), each row also gets the kinematics of the state it records: a
   step's forward pass computes them for the state it starts from, which is the previous
   row's, so they are copied one step late, and the last row's come from one
   mj_kinematics at the end (which the next mj_step recomputes before using). Only for
   integrators that leave the first stage's kinematics in d (not RK4). */
int scan2sim_plan(step_fn step, step_fn kinematics, mjModel* m, mjData* d, int start, int n,
                  int ctrl_lo, int ctrl_n, const mjtNum* targets, int slots,
                  mjtNum* time, mjtNum dt, mjtNum throw_at,
                  mjtNum* qpos, mjtNum* qvel, mjtNum* sens, int* geom, mjtNum* act,
                  mjtNum* xpos, mjtNum* xquat, mjtNum* xipos, const int* joints, int njoints, mjtNum* xaxis) {
  int nq = m->nq, nv = m->nv, ns = m->nsensordata;
  int i = start;
  for (; i < n; i++) {
    if (*time + 1e-12 >= throw_at) {
      break;
    }
    memcpy(d->ctrl + ctrl_lo, targets + (size_t)i * ctrl_n, sizeof(mjtNum) * ctrl_n);
    step(m, d);
    *time += dt;
    if (xpos && i > start) {
      copy_poses(m, d, (size_t)i - 1, xpos, xquat, xipos, joints, njoints, xaxis);
    }
    memcpy(qpos + (size_t)i * nq, d->qpos, sizeof(mjtNum) * nq);
    memcpy(qvel + (size_t)i * nv, d->qvel, sizeof(mjtNum) * nv);
    memcpy(sens + (size_t)i * ns, d->sensordata, sizeof(mjtNum) * ns);
    int nc = d->ncon < slots ? d->ncon : slots;
    for (int k = 0; k < nc; k++) {
      geom[((size_t)i * slots + k) * 2] = d->contact[k].geom[0];
      geom[((size_t)i * slots + k) * 2 + 1] = d->contact[k].geom[1];
    }
    if (m->nu) {
      memcpy(act + (size_t)i * nv, d->qfrc_actuator, sizeof(mjtNum) * nv);
    }
  }
  if (xpos && i > start) {
    kinematics(m, d);
    copy_poses(m, d, (size_t)i - 1, xpos, xquat, xipos, joints, njoints, xaxis);
  }
  return i;
}


/* The kinematics of recorded states where the step loop did not copy them (RK4 runs):
   for each of n states, MuJoCo's mj_kinematics on a scratch mjData, and copies of the
   body poses, centres of mass and (for the treadmill ball) the axes of the given joints. */
void scan2sim_kinematics(step_fn kinematics, mjModel* m, mjData* d, int n, const mjtNum* qpos,
                         mjtNum* xpos, mjtNum* xquat, mjtNum* xipos,
                         const int* joints, int njoints, mjtNum* xaxis) {
  int nq = m->nq;
  for (int i = 0; i < n; i++) {
    memcpy(d->qpos, qpos + (size_t)i * nq, sizeof(mjtNum) * nq);
    kinematics(m, d);
    copy_poses(m, d, (size_t)i, xpos, xquat, xipos, joints, njoints, xaxis);
  }
}


/* Gives madvise's advice (MADV_DONTFORK before a fork, MADV_DOFORK after it) on the pages
   wholly inside d's buffers (the pages at their ends hold other allocations too). Kept
   out of a fork, the pages that the steps write next are not first copied
   (copy-on-write) for a child that never reads them. Returns the bytes advised, or -1
   where the system refused; 0 without MADV_DONTFORK. */
long scan2sim_fork_advice(const mjData* d, int dontfork) {
#ifdef MADV_DONTFORK
  uintptr_t page = (uintptr_t)sysconf(_SC_PAGESIZE);
  long total = 0;
  void* start[2] = {d->buffer, d->arena};
  size_t size[2] = {(size_t)d->nbuffer, (size_t)d->narena};
  for (int k = 0; k < 2; k++) {
    uintptr_t lo = ((uintptr_t)start[k] + page - 1) / page * page;
    uintptr_t hi = ((uintptr_t)start[k] + size[k]) / page * page;
    if (hi > lo) {
      if (madvise((void*)lo, hi - lo, dontfork ? MADV_DONTFORK : MADV_DOFORK) != 0) {
        return -1;
      }
      total += (long)(hi - lo);
    }
  }
  return total;
#else
  (void)d;
  (void)dontfork;
  return 0;
#endif
}
