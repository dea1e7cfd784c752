"""Where a velocity policy keeps a joint group while it walks: per joint, the mean and the
largest distance from the default pose and the mean PD target, over every control step of
a few episodes in MJX, in the env it was trained in as eval.py builds it (the file's terrain,
physics and upper-body targets, the task's randomisation, no observation noise); JSON out.

    python bench/posture.py --policy policies/g1_walker.npz --group torso \\
        --command 0 0 0 --command 0.5 0 0 --envs 4 --seconds 3

A target past the joint's range that the joint sits at (its position pinned at the limit,
the target far beyond it) is a posture the policy holds on purpose, not one a load forces.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from jaxloco.running.rundir import write_json  # noqa: E402  (after the path)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", type=Path, required=True, help="a velocity policy file")
    parser.add_argument("--group", default="torso",
                        help="the robot's joint group (or a union, torso+arms) to report")
    parser.add_argument("--command", type=float, nargs=3, action="append",
                        metavar=("VX", "VY", "WZ"), help="default: standing, 0 0 0")
    parser.add_argument("--envs", type=int, default=4, help="episodes per command")
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()

    import jax
    import jax.numpy as jnp
    import numpy as np

    import envs  # noqa: F401  (registers the task definitions)
    from jaxloco.deployment.numpy_policy import NumpyPolicy, PolicyFileError
    from jaxloco.evaluation import evaluate as ev

    try:
        policy = NumpyPolicy.load(args.policy)
    except (OSError, PolicyFileError) as e:
        raise SystemExit(f"error: {args.policy}: {e}") from None
    try:
        name, task, trained = ev.policy_task(policy.meta)
        if not hasattr(trained, "commands"):
            raise SystemExit(f"error: {name} is not a velocity task (no command to walk at)")
        env = task.make(ev.eval_env_config(trained))
    except KeyError as e:  # an unknown task
        raise SystemExit(f"error: {args.policy}: {e.args[0]}") from None
    except ValueError as e:  # a record this version cannot read, a bad config
        raise SystemExit(f"error: {args.policy}: {e}") from None
    try:
        joints = np.flatnonzero(env.robot.group_mask(args.group, "--group"))
    except ValueError as e:
        raise SystemExit(f"error: {e}") from None
    commands = np.repeat(np.asarray(args.command or [[0.0, 0.0, 0.0]], np.float32),
                         args.envs, axis=0)
    n, steps = len(commands), int(round(args.seconds / env.dt))
    act = ev.jax_policy(policy)
    default = np.asarray(env.robot.default_pose)[joints]
    scale = np.broadcast_to(np.asarray(env.robot.action_scale, np.float32),
                            (env.robot.num_joints,))[joints]
    adr = np.asarray(env.ids.qpos_adr)[joints]

    @jax.jit
    def run(rng):
        state = jax.vmap(env.with_command)(jax.vmap(env.reset)(jax.random.split(rng, n)),
                                           jnp.asarray(commands))

        def body(s, _):
            s = jax.vmap(env.step)(s, act(s.obs["state"]))
            return s, (s.pipeline_state.qpos[:, adr], s.info["sim"].last_action[:, joints],
                       s.done)
        return jax.lax.scan(body, state, None, length=steps)[1]

    qpos, action, done = map(np.asarray, run(jax.random.PRNGKey(args.seed)))
    # the steps before each episode's end (a fall), the last one included
    live = (np.cumsum(done, axis=0) - done) == 0
    bend = np.abs(qpos - default)
    target = default + scale * action
    rows = {}
    for k, j in enumerate(joints):
        rows[env.robot.joint_names[j]] = {
            "mean_from_default_rad": round(float(bend[..., k][live].mean()), 3),
            "max_from_default_rad": round(float(bend[..., k][live].max()), 3),
            "mean_position_rad": round(float(qpos[..., k][live].mean()), 3),
            "mean_target_rad": round(float(target[..., k][live].mean()), 3),
            "range_rad": [round(float(x), 3) for x in env.mj_model.jnt_range[
                env.mj_model.joint(env.robot.joint_names[j]).id]]}
    report = {"policy": str(args.policy), "env": name, "group": args.group,
              "commands": np.unique(commands, axis=0).tolist(), "episodes": n,
              "seconds": args.seconds, "ended_early": int(done.any(axis=0).sum()),
              "joints": rows}
    for joint, row in rows.items():
        print(f"{joint:24s} mean |q - q0| {row['mean_from_default_rad']:.3f}  max "
              f"{row['max_from_default_rad']:.3f}  mean q {row['mean_position_rad']:+.3f}  "
              f"mean target {row['mean_target_rad']:+.3f}  range {row['range_rad']}")
    write_json(args.out, report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
