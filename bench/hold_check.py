"""Whether the carry task's hold action keeps the box up: every episode a held start (the box
in both hands, the carry phase) at a curriculum stage and at ``--progress`` along the carry
(default 0: a step back from the pick table, facing it), the hold action sent at every step
(legs at their default targets: no balance from a policy), in MJX; JSON out.

    python bench/hold_check.py --env g1_carry_box --envs 8 --seconds 2

For the hold action with its support offsets (``holding.with_support``: the arms' and
waist's PD targets raised by the torques that hold the pose against gravity and the box) and
without them (the pressing pose's targets alone), each episode's box height change at a few
times while it runs (null once it has ended), and when and how it ended (the task's failures:
dropped, fell, into_table; the robot is not balanced). Randomisation as the task has it
(--no-randomization turns it off). End-to-end configs only (the hold action is a joint
action).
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
    parser.add_argument("--out", type=Path, help="also write the JSON here")
    args = parser.parse_args()

    import jax
    import jax.numpy as jnp
    import numpy as np

    import envs  # noqa: F401  (registers the task definitions)
    from jaxloco.tasks import get_task
    from jaxloco.tasks.manipulation import Span

    task = get_task(args.env)
    config = task.config()
    if not hasattr(config, "layout") or not hasattr(config.layout, "held_share"):
        raise SystemExit(f"error: {args.env} has no held starts")
    every = Span((args.progress,) * 2, (args.progress,) * 2)
    config = dataclasses.replace(
        config, layout=dataclasses.replace(config.layout, held_share=Span((1.0, 1.0),
                                                                          (1.0, 1.0)),
                                           held_progress=every),
        randomization_enabled=config.randomization_enabled and not args.no_randomization)
    env = task.make(config)
    if env.walker is not None:
        raise SystemExit(f"error: {args.env} runs in hierarchical mode; hold_check needs an "
                         "end-to-end config")
    robot, adr = env.robot, env.box.qpos_adr
    steps = int(round(args.seconds / env.dt))
    marks = sorted({s for s in (steps // 4, steps // 2, steps) if s > 0})
    step = jax.jit(jax.vmap(env.step))
    failures = jax.jit(jax.vmap(lambda s: env.failures(env._quantities(s.pipeline_state),
                                                       s.info["task"])))
    rows = []
    solved = env.hold
    for support in (True, False):
        # the env's hold is what its resets start from (``_start_action``); a reset traced
        # afresh for each variant reads this one
        env.hold = solved if support else dataclasses.replace(solved, support=None)
        one = env.hold.action(np.asarray(robot.default_pose), robot.action_scale,
                              robot.num_joints)
        action = jnp.broadcast_to(jnp.asarray(one), (args.envs, robot.num_joints))
        reset = jax.jit(jax.vmap(lambda k: env.reset_at_stage(k, args.stage)))
        state = reset(jax.random.split(jax.random.PRNGKey(args.seed), args.envs))
        z0 = np.asarray(state.pipeline_state.qpos[:, adr + 2])
        ended = np.full(args.envs, np.nan)
        how: list[list[str] | None] = [None] * args.envs
        # where each start began (the task may move one to the carry's end or start)
        started = [round(float(p), 3) for p in np.asarray(state.info["task"].progress)]
        row = {"support": support, "env": args.env, "stage": args.stage,
               "progress": args.progress, "progress_started": started,
               "randomization": config.randomization_enabled}
        for t in range(1, steps + 1):
            state = step(state, action)
            now = (np.asarray(state.done) > 0) & np.isnan(ended)
            if now.any():
                failed = {k: np.asarray(v) for k, v in failures(state).items()}
                for i in np.flatnonzero(now):
                    how[i] = [k for k, v in failed.items() if v[i]]
            ended[now] = t * env.dt
            if t in marks:
                dz = np.asarray(state.pipeline_state.qpos[:, adr + 2]) - z0
                row[f"box_dz_m_at_{t * env.dt:.2f}s"] = [
                    None if e <= t * env.dt else round(float(x), 3) for x, e in
                    zip(dz, np.nan_to_num(ended, nan=np.inf))]
        row["ended_s"] = [None if np.isnan(e) else round(float(e), 2) for e in ended]
        row["ended_by"] = how
        print(json.dumps(row), flush=True)
        rows.append(row)
    write_json(args.out, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
