"""A loco-manipulation task's episodes in native MuJoCo (``eval.py --backend mujoco`` on
g1_carry_box, g1_push_cart, g1_open_door).

The scene is the robot's stock Menagerie model (every collision shape) with the task's
objects added (``native_task_model``): there, tables and the cart's body block the robot too
(in the MJX training model they touch only objects, and the task ends an episode that walks
into one). Each episode's layout is drawn by the MJX env's own reset at the curriculum stage
evaluated (default the last) and copied over: the objects' joints, the fixtures' and
markers' poses, and the object properties (mass, inertia, friction, joint damping, springs
and ranges) that the task writes into its model, after every step too (the door's latch is
its hinge's range). The numpy policy and its PD law run at every physics step (a
hierarchical file composes the joint action with its walker, ``NumpyPolicy.compose``).

The task's own functions judge the native state: its quantities (``_quantities``, run on the
native arrays re-indexed to the training model's geoms and sites, the stock hand meshes
counted as the hand), observation, phase and success rules and failures. They are JAX
functions, jitted once; the simulation itself is native MuJoCo.
"""

from __future__ import annotations

import types

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from jaxloco.deployment.numpy_policy import NumpyPolicy
from jaxloco.evaluation.sim2sim import NativeRobot, stock_spec
from jaxloco.sim import objects

MAX_CONTACTS = 256
"""Native contacts handed to the task's rules per step (the closest, if there are more)."""


def native_task_model(env) -> mujoco.MjModel:
    """The robot's stock scene with ``env``'s objects, made to collide fully. The stock G1 has
    no hand collision shape (its rubber hands are visual), so the training model's hand shapes
    (``Robot.colliders["hands"]``, added by the robot's ``prepare``) collide here, with
    everything; fixtures block the robot; the objects' touch tolerance is their contact margin
    (so that a touch is seen before it presses)."""
    spec = stock_spec(env.robot.name)
    if env.robot.prepare is not None:
        env.robot.prepare(spec)  # names the stock shapes; adds shapes that collide with nothing
    hands = set(env.robot.colliders.get("hands", ()))
    env.add_to_scene(spec)
    tol = env.config.phase.contact_tolerance
    for geom in spec.geoms:
        bits = (geom.contype, geom.conaffinity)
        if geom.name in hands:
            geom.contype, geom.conaffinity = 1, 1
        elif bits == objects.FIXTURE_BITS:
            geom.contype, geom.conaffinity = 3, 1
        elif geom.contype == objects.BODY_CONTYPE:  # back to the stock model's own rule
            geom.contype, geom.conaffinity = 0, 0
        if bits in (objects.OBJECT_BITS, objects.HANDLE_BITS):
            geom.margin = geom.gap = tol
    return spec.compile()


class _Indexing:
    """The native model's arrays in the training model's indexing (bodies, joints and
    actuators line up; geoms and sites are matched by name; a stock hand mesh counts as the
    hand shape of its body)."""

    def __init__(self, env, model: mujoco.MjModel):
        train = env.mj_model
        if (train.nq, train.nv, train.nbody) != (model.nq, model.nv, model.nbody) or any(
                train.body(b).name != model.body(b).name for b in range(train.nbody)):
            raise ValueError("the native scene's bodies and joints do not line up with the "
                             "training model's")
        named = lambda m, kind, n: [mujoco.mj_id2name(m, kind, i) for i in range(n)]  # noqa: E731
        native_geoms = {name: i for i, name in enumerate(
            named(model, mujoco.mjtObj.mjOBJ_GEOM, model.ngeom)) if name}
        native_sites = {name: i for i, name in enumerate(
            named(model, mujoco.mjtObj.mjOBJ_SITE, model.nsite)) if name}
        self.geom = np.array([native_geoms.get(n, -1) for n in
                              named(train, mujoco.mjtObj.mjOBJ_GEOM, train.ngeom)])
        self.site = np.array([native_sites.get(n, -1) for n in
                              named(train, mujoco.mjtObj.mjOBJ_SITE, train.nsite)])
        # native geom -> training geom, for the contacts
        to_train = -np.ones(model.ngeom, np.int64)
        to_train[self.geom[self.geom >= 0]] = np.flatnonzero(self.geom >= 0)
        for hand in env._hands:
            body = train.geom_bodyid[hand]
            mine = (model.geom_bodyid == body) & (to_train < 0)
            to_train[mine] = hand
        self.to_train = to_train

    def arrays(self, model: mujoco.MjModel, d: mujoco.MjData, actuators: np.ndarray) -> dict:
        def take(a, idx):
            return np.where((idx >= 0).reshape((-1,) + (1,) * (a.ndim - 1)),
                            a[np.maximum(idx, 0)], 0.0)

        n = min(d.ncon, MAX_CONTACTS)
        geom, dist = -np.ones((MAX_CONTACTS, 2), np.int64), np.full(MAX_CONTACTS, 1e9)
        if d.ncon:
            con = d.contact[: d.ncon]
            order = np.argsort(con.dist)[:n]
            geom[:n] = self.to_train[con.geom[order]]
            dist[:n] = con.dist[order]
        return {
            "qpos": d.qpos.copy(), "qvel": d.qvel.copy(), "qacc": d.qacc.copy(),
            "ctrl": d.ctrl[actuators].copy(), "xipos": d.xipos.copy(), "cvel": d.cvel.copy(),
            "subtree_com": d.subtree_com.copy(), "mocap_pos": d.mocap_pos.copy(),
            "site_xpos": take(d.site_xpos, self.site),
            "geom_xpos": take(d.geom_xpos, self.geom),
            "geom_xmat": take(d.geom_xmat.reshape(-1, 3, 3), self.geom),
            "contact_geom": geom, "contact_dist": dist,
        }


def _as_data(arrays: dict):
    """The attributes a task's ``_quantities`` reads of an mjx.Data."""
    contact = types.SimpleNamespace(geom=arrays["contact_geom"], dist=arrays["contact_dist"])
    fields = {k: v for k, v in arrays.items() if not k.startswith("contact_")}
    return types.SimpleNamespace(**fields, _impl=types.SimpleNamespace(contact=contact))


def _object_rows(env, index: _Indexing) -> dict:
    """The rows of the fields a task may write into its model (``_task_model``: per episode,
    or per step as the door's latch) that belong to its objects (bodies outside the robot's
    tree), in both models."""
    train = env.mj_model
    robot_root = train.body_rootid[env.ids.base_body]
    bodies = np.flatnonzero((train.body_rootid != robot_root) & (np.arange(train.nbody) > 0))
    geoms = np.flatnonzero(np.isin(train.geom_bodyid, bodies) & (index.geom >= 0))
    dofs = np.flatnonzero(np.isin(train.dof_bodyid, bodies))
    joints = np.flatnonzero(np.isin(train.jnt_bodyid, bodies))
    same = lambda rows: {"train": rows, "native": rows}  # noqa: E731
    return {"body_mass": same(bodies), "body_inertia": same(bodies),
            "geom_friction": {"train": geoms, "native": index.geom[geoms]},
            "dof_damping": same(dofs), "jnt_stiffness": same(joints), "jnt_range": same(joints)}


def _task_model_rows(env, rows: dict):
    """A jitted function: task info -> the object rows of the env's task model."""
    @jax.jit
    def values(info):
        task_model = env._task_model(env.mjx_model, info)
        return {field: getattr(task_model, field)[r["train"]] for field, r in rows.items()}

    return values


def _write_rows(model: mujoco.MjModel, rows: dict, values: dict) -> None:
    for field, r in rows.items():
        getattr(model, field)[r["native"]] = np.asarray(values[field])


def stage_draw(env, stage: int | None = None):
    """(the curriculum stage, default the last, a jitted draw of a fresh episode at it from a
    key): the layouts the native episodes start from."""
    stage = env.checked_stage(stage)
    return stage, jax.jit(lambda key: env.reset_at_stage(key, stage))


def evaluate_native_episodes(policy: NumpyPolicy, env, episodes: int, seed: int = 0,
                             record: int = 0, stage: int | None = None) -> tuple[dict, object]:
    """Run ``episodes`` episodes of ``env``'s task in native MuJoCo at curriculum ``stage``
    (default the last; no observation noise, no randomisation of the robot). Returns (the report of
    ``evaluation.manipulation.summarize``, a function giving the scene for a video)."""
    from jaxloco.evaluation import manipulation as man

    model = native_task_model(env)
    sim = NativeRobot(policy, model)
    d = sim.data
    index = _Indexing(env, model)
    rows = _object_rows(env, index)
    task_rows = _task_model_rows(env, rows)
    stage, draw = stage_draw(env, stage)
    no_offset = types.SimpleNamespace(rand=types.SimpleNamespace(joint_offset=0.0))
    torso = (policy.meta.get("termination") or {}).get("torso_contact", False)

    def judge(arrays, info, t, last_action, torso_down):
        q = env._quantities(_as_data(arrays))
        # the stock torso's own (mesh) shapes on the floor end it as well
        q["torso_lowest"] = jnp.where(torso_down, -1.0, q["torso_lowest"])
        info, success = env.update_info(q, info, t)
        failed = env.failures(q, info)
        obs = env._observe(q, info, no_offset, last_action, None)["state"]
        return q, info, success, failed, obs

    judge = jax.jit(judge)
    first = jax.jit(lambda arrays, info, last_action: env._observe(
        env._quantities(_as_data(arrays)), info, no_offset, last_action, None)["state"])

    failures = env.FAILURES
    out = {k: np.zeros(episodes) for k in ("steps", "terminated", "succeeded", "max_phase",
                                           "success_time", "bin", "held", "progress")}
    out.update({f"failed/{k}": np.zeros(episodes) for k in failures})
    recorded, mocaps = [], []
    for e, key in enumerate(jax.random.split(jax.random.PRNGKey(seed), episodes)):
        s = draw(key)
        info = s.info["task"]
        mujoco.mj_resetData(model, d)
        # the MJX reset's layout: qpos (bodies and joints line up), mocap poses, the task's
        # per-episode object properties (written again after every step, as MJX does)
        d.qpos[:] = np.asarray(s.pipeline_state.qpos)
        d.mocap_pos[:] = np.asarray(s.pipeline_state.mocap_pos)
        d.mocap_quat[:] = np.asarray(s.pipeline_state.mocap_quat)
        _write_rows(model, rows, task_rows(info))
        mujoco.mj_forward(model, d)
        sim.last_action[:] = np.asarray(s.info["sim"].last_action)  # a held start's hold
        arrays = index.arrays(model, d, sim.act)
        obs = np.asarray(first(arrays, info, jnp.asarray(sim.last_action)))
        q, traj = None, []
        for t in range(env.episode_steps):
            action = policy.act(obs)
            if policy.walker is not None:
                action = policy.compose(action, _walker_parts(policy, d, sim))
            target = policy.joint_targets(action)
            for _ in range(sim.decimation):
                d.ctrl[sim.act] = policy.pd_torque(target, d.qpos[sim.qadr], d.qvel[sim.vadr])
                mujoco.mj_step(model, d)
            sim.last_action = action
            mujoco.mj_kinematics(model, d)
            mujoco.mj_comPos(model, d)
            mujoco.mj_comVel(model, d)
            if e < record:
                traj.append(d.qpos.copy())
            out["steps"][e] += 1
            if not np.all(np.isfinite(d.qpos)):
                out["failed/fell"][e] = out["terminated"][e] = 1
                break
            torso_down = torso and sim.torso_on_ground()
            q, info, success, failed, obs = judge(index.arrays(model, d, sim.act), info,
                                                  jnp.float32((t + 1) * env.dt),
                                                  jnp.asarray(action), torso_down)
            obs = np.asarray(obs)
            _write_rows(model, rows, task_rows(info))   # e.g. the door's latch
            failed = {k: bool(v) for k, v in failed.items()}
            if bool(success) or any(failed.values()):
                out["terminated"][e] = 1
                for k, v in failed.items():
                    out[f"failed/{k}"][e] = v
                break
        out["succeeded"][e] = bool(info.succeeded)
        out["success_time"][e] = float(info.success_time)
        out["max_phase"][e] = int(info.max_phase)
        out["bin"][e] = float(getattr(info, env.BIN[0]))
        out["held"][e] = bool(getattr(info, "held", False))
        out["progress"][e] = float(getattr(info, "progress", -1.0))
        if e < record:
            recorded.append(np.array(traj))
            mocaps.append((d.mocap_pos.copy(), d.mocap_quat.copy()))
    report = man.summarize(out, env.dt, env.PHASE_NAMES, failures, env.BIN[1:])
    report["stage"] = stage
    if record:
        report["qpos"], report["mocap"] = recorded, mocaps
    return report, lambda: native_task_model(env)


def _walker_parts(policy: NumpyPolicy, d: mujoco.MjData, sim: NativeRobot) -> dict:
    """A hierarchical policy's walker observation from the native state (the velocity task's
    parts; a height scan on this flat floor is the base height less its offset)."""
    parts = sim.proprioception()
    scan = policy.walker.meta.get("height_scan")
    if scan is not None:
        from jaxloco.sim.terrain import scan_offsets

        points = len(scan_offsets(tuple(scan["size"]), scan["resolution"]))
        parts["height_scan"] = np.clip(np.full(points, d.qpos[2] - scan["offset"]),
                                       -scan["clip"], scan["clip"])
    return parts
