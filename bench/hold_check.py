"""Whether the carry task's hold action keeps the box up: every episode a held start (the box
in both hands, the carry phase) at a curriculum stage and at ``--progress`` along the carry
(default 0: a step back from the pick table, facing it), the hold action sent at every step
(legs at their default targets: no balance from a policy), in MJX; JSON out.

    python bench/hold_check.py --env g1_carry_box --envs 8 --seconds 2

For the hold action with its support offsets (``holding.with_support``: the arms' and
waist's PD targets raised by the torques that hold the pose against gravity and the box) and
without them (the pressing pose's targets alone), each episode's box height change at a few
times while it runs (null once it has ended), and when and how it ended (the task's failures:
dropped, fell, into_table; the robot is not balanced) and the torso (waist) joints' largest
excursion from the default pose while it ran. Randomisation as the task has it
(--no-randomization turns it off).

With ``--walker PATH`` (a g1_flat or g1_walker policy file) the task runs in hierarchical
mode: the walker drives the legs and the waist (unless ``--task-joints torso+arms``), the task
joints get the hold action's entries, and the command is zero (standing), or with ``--drive``
a scripted one that carries the box to the target:

    python bench/hold_check.py --walker policies/g1_flat.npz --drive --envs 8 --seconds 8

The scripted driver turns towards the target (yaw rate ``2 x`` its bearing from the base),
walks when it faces it (forward speed ``2 x`` the box's distance to it along the heading, at
most ``--speed``), steps sideways to line the box up, and lets go (arm actions 0: the
default pose's targets, for the rest of the episode) once the box has come within
``--release`` of the target in xy: whether a
frozen walker and a static hold can do the task at all, and so what a task policy has to
learn on top. Each row then also has the success time (null: none) and the box's closest
approach to the target.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from jaxloco.running.rundir import write_json  # noqa: E402  (after the path)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--env", default="g1_carry_box")
    parser.add_argument("--envs", type=int, default=8)
    parser.add_argument("--seconds", type=float, default=2.0)
    parser.add_argument("--stage", type=int, default=0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--progress", type=float, default=0.0,
                        help="where along the carry every held start begins (the task's "
                        "held_progress): 0 a step back from the pick table, 1 at the target")
    parser.add_argument("--no-randomization", action="store_true")
    parser.add_argument("--walker", help="a walking policy file: hierarchical mode")
    parser.add_argument("--task-joints", default="",
                        help="with --walker: the joints the hold drives (the task's "
                        "hierarchy.task_joints by default, e.g. arms; torso+arms adds the waist)")
    parser.add_argument("--drive", action="store_true",
                        help="with --walker: scripted commands that carry the box to the target")
    parser.add_argument("--speed", type=float, default=0.5,
                        help="--drive's top forward speed command, m/s")
    parser.add_argument("--release", type=float, default=0.05,
                        help="--drive lets go when the box is this close to the target, m")
    parser.add_argument("--out", type=Path, help="also write the JSON here")
    parser.add_argument("overrides", nargs="*", metavar="env.KEY=VALUE",
                        help="env config overrides, applied last (e.g. env.physics.impratio=10)")
    args = parser.parse_args()
    bad = [o for o in args.overrides if not o.startswith("env.")]
    if bad:
        parser.error(f"override {bad[0]!r}: only env.KEY=VALUE overrides apply here")

    import jax
    import jax.numpy as jnp
    import numpy as np

    import envs  # noqa: F401  (registers the task definitions)
    from jaxloco import math as jmath
    from jaxloco.running.experiment import override_env
    from jaxloco.tasks import get_task
    from jaxloco.tasks.manipulation import Span

    task = get_task(args.env)
    config = task.config()
    if not hasattr(config, "layout") or not hasattr(config.layout, "held_share"):
        raise SystemExit(f"error: {args.env} has no held starts")
    if args.drive and not args.walker:
        raise SystemExit("error: --drive needs --walker (it steers the walker's command)")
    if args.task_joints and not args.walker:
        raise SystemExit("error: --task-joints needs --walker (end to end, every joint holds)")
    if args.walker:
        if not hasattr(config, "hierarchy"):
            raise SystemExit(f"error: {args.env} has no hierarchical mode for --walker")
        config = dataclasses.replace(config, hierarchy=dataclasses.replace(
            config.hierarchy, walker=args.walker,
            task_joints=args.task_joints or config.hierarchy.task_joints))
    elif getattr(getattr(config, "hierarchy", None), "walker", ""):
        raise SystemExit(f"error: {args.env} runs in hierarchical mode by default; pass "
                         "--walker with its walker file")
    every = Span((args.progress,) * 2, (args.progress,) * 2)
    config = dataclasses.replace(
        config, layout=dataclasses.replace(config.layout, held_share=Span((1.0, 1.0),
                                                                          (1.0, 1.0)),
                                           held_progress=every),
        randomization_enabled=config.randomization_enabled and not args.no_randomization)
    try:
        if args.overrides:
            config = override_env(args.env, config, args.overrides)
        env = task.make(config)
    except ValueError as e:  # a PolicyFileError, a bad --task-joints or override
        raise SystemExit(f"error: {e}") from None
    walker, adr = env.walker, env.box.qpos_adr
    steps = int(round(args.seconds / env.dt))
    marks = sorted({s for s in (steps // 4, steps // 2, steps) if s > 0})
    step = jax.jit(jax.vmap(env.step))
    failures = jax.jit(jax.vmap(lambda s: env.failures(env._quantities(s.pipeline_state),
                                                       s.info["task"])))

    def box_to_target(state):
        """[2] the target minus the box's centre, in xy, world."""
        q = env._quantities(state.pipeline_state)
        return state.info["task"].target[:2] - q["box_pos"][:2], q

    def driver(state, released, hold_action):
        """The scripted carry (module docstring): [3 + task joints] for one env."""
        gap, q = box_to_target(state)
        base_to_target = state.info["task"].target[:2] - q["base_pos"][:2]
        bearing = jnp.arctan2(*jmath.rotate_z(base_to_target, -q["yaw"])[::-1])
        along = jmath.rotate_z(gap, -q["yaw"])        # the box's gap in the base frame
        facing = jnp.abs(bearing) < 0.3
        command = jnp.stack([jnp.where(facing, jnp.clip(2.0 * along[0], 0.0, args.speed), 0.0),
                             jnp.where(facing, jnp.clip(2.0 * along[1], -0.2, 0.2), 0.0),
                             jnp.clip(2.0 * bearing, -1.0, 1.0)]) / walker.scale
        return jnp.concatenate([command, jnp.where(released, 0.0, hold_action[3:])])

    torso = np.flatnonzero(env.robot.group_mask("torso"))
    default = np.asarray(env.robot.default_pose)[torso]

    @jax.jit
    @jax.vmap
    def probe(state):
        """The box's xy distance to the target, and the torso joints' distance from the
        default pose, of one env."""
        bend = jnp.abs(state.pipeline_state.qpos[env.ids.qpos_adr[torso]] - default)
        return jnp.linalg.norm(box_to_target(state)[0]), bend
    rows = []
    solved = env.hold
    for support in (True, False):
        # the env's hold is what its resets start from (``_start_action``); a reset traced
        # afresh for each variant reads this one
        env.hold = solved if support else dataclasses.replace(solved, support=None)
        hold_action = jnp.asarray(env.nominal_action)  # hierarchical: [command, task joints]
        policy = jax.jit(jax.vmap(lambda s, r, a=hold_action: driver(s, r, a)) if args.drive
                         else lambda s, r, a=hold_action: jnp.broadcast_to(a, (args.envs,
                                                                                a.shape[0])))
        reset = jax.jit(jax.vmap(lambda k: env.reset_at_stage(k, args.stage)))
        state = reset(jax.random.split(jax.random.PRNGKey(args.seed), args.envs))
        z0 = np.asarray(state.pipeline_state.qpos[:, adr + 2])
        ended = np.full(args.envs, np.nan)
        how: list[list[str] | None] = [None] * args.envs
        success_s: list[float | None] = [None] * args.envs
        # where each start began (the task may move one to the carry's end or start)
        started = [round(float(p), 3) for p in np.asarray(state.info["task"].progress)]
        row = {"support": support, "env": args.env, "stage": args.stage,
               "progress": args.progress, "progress_started": started,
               "randomization": config.randomization_enabled,
               "walker": args.walker, "drive": args.drive,
               "task_joints": config.hierarchy.task_joints if walker is not None else None,
               "overrides": args.overrides}
        closest, bent = map(np.asarray, probe(state))
        released = closest < args.release  # --drive has let go (latched)
        for t in range(1, steps + 1):
            live = np.isnan(ended)
            state = step(state, policy(state, jnp.asarray(released)))
            gap, bend = map(np.asarray, probe(state))
            closest = np.where(live, np.minimum(closest, gap), closest)
            released |= gap < args.release
            bent = np.where(live[:, None], np.maximum(bent, bend), bent)
            now = (np.asarray(state.done) > 0) & np.isnan(ended)
            if now.any():
                failed = {k: np.asarray(v) for k, v in failures(state).items()}
                success = np.asarray(state.info["task"].succeeded)
                for i in np.flatnonzero(now):
                    how[i] = [k for k, v in failed.items() if v[i]]
                    success_s[i] = t * env.dt if success[i] else None
            ended[now] = t * env.dt
            if t in marks:
                dz = np.asarray(state.pipeline_state.qpos[:, adr + 2]) - z0
                row[f"box_dz_m_at_{t * env.dt:.2f}s"] = [
                    None if e <= t * env.dt else round(float(x), 3) for x, e in
                    zip(dz, np.nan_to_num(ended, nan=np.inf))]
        row["ended_s"] = [None if np.isnan(e) else round(float(e), 2) for e in ended]
        row["ended_by"] = how
        # the torso joints' largest excursion from the default pose while the episode ran
        row["torso_max_rad"] = {env.robot.joint_names[j]: [round(float(x), 3) for x in b]
                                for j, b in zip(torso, bent.T)}
        if walker is not None:
            row["success_s"] = [None if x is None else round(float(x), 2) for x in success_s]
            row["closest_box_to_target_m"] = [round(float(x), 3) for x in closest]
        print(json.dumps(row), flush=True)
        rows.append(row)
    write_json(args.out, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
