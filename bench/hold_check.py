"""Whether the carry task's hold action keeps the box up: every episode a held start (the box
in both hands, the carry phase) at a curriculum stage, the hold action sent at every step
(legs at their default targets: no balance from a policy), in MJX; JSON out.

    python bench/hold_check.py --env g1_carry_box --envs 8 --seconds 2

For the hold action with its support offsets (``holding.with_support``: the arms' and
waist's PD targets raised by the torques that hold the pose against gravity and the box) and
without them (the pressing pose's targets alone), each episode's box height change at a few
times and when it ended (a fall, a drop or walking into a table: the robot is not balanced).
Randomisation as the task has it (--no-randomization turns it off).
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
    config = dataclasses.replace(
        config, layout=dataclasses.replace(config.layout, held_share=Span((1.0, 1.0),
                                                                          (1.0, 1.0))),
        randomization_enabled=config.randomization_enabled and not args.no_randomization)
    env = task.make(config)
    robot, adr = env.robot, env.box.qpos_adr
    steps = int(round(args.seconds / env.dt))
    marks = sorted({s for s in (steps // 4, steps // 2, steps) if s > 0})
    reset = jax.jit(jax.vmap(lambda k: env.reset_at_stage(k, args.stage)))
    step = jax.jit(jax.vmap(env.step))
    rows = []
    for support in (True, False):
        hold = env.hold if support else dataclasses.replace(env.hold, support=None)
        one = hold.action(np.asarray(robot.default_pose), robot.action_scale, robot.num_joints)
        action = jnp.broadcast_to(jnp.asarray(one), (args.envs, robot.num_joints))
        state = reset(jax.random.split(jax.random.PRNGKey(args.seed), args.envs))
        sim = state.info["sim"]  # the reset sent the task's own hold action: send this one
        sim = sim.replace(last_action=action, action_history=jnp.broadcast_to(
            action[:, None], sim.action_history.shape))
        state = state.replace(info={**state.info, "sim": sim})
        z0 = np.asarray(state.pipeline_state.qpos[:, adr + 2])
        ended = np.full(args.envs, np.nan)
        row = {"support": support, "env": args.env, "stage": args.stage,
               "randomization": config.randomization_enabled}
        for t in range(1, steps + 1):
            state = step(state, action)
            done = np.asarray(state.done) > 0
            ended[np.isnan(ended) & done] = t * env.dt
            if t in marks:
                dz = np.asarray(state.pipeline_state.qpos[:, adr + 2]) - z0
                row[f"box_dz_m_at_{t * env.dt:.2f}s"] = np.round(dz.astype(float), 3).tolist()
        row["ended_s"] = [None if np.isnan(e) else round(float(e), 2) for e in ended]
        print(json.dumps(row), flush=True)
        rows.append(row)
    write_json(args.out, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
