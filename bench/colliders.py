"""What leg collisions cost: raw env steps/s of a task with each choice of collider sets
(env.physics.colliders), all in one process and timed in interleaved rounds (A B C, A B C,
...) so that every choice sees the same machine conditions; JSON out.

    python bench/colliders.py --env h1_rough --sets none knees shins knees,shins
    python bench/colliders.py --env g1_rough --sets none shins shins,thighs --num-envs 8192
    python bench/colliders.py --env g1_flat --field self_collisions --sets none wrists_hips
    python bench/colliders.py --env g1_rough --field hfield_contacts --sets mjx closest

--field self_collisions compares choices of env.physics.self_collisions (the robot's
self-collision pairs) instead, the task's other settings as they are; --field hfield_contacts
compares the height-field colliders of spheres and capsules (MJX's prism tests,
jaxloco's closest points).

--capsule-baseline REV also runs each choice with the capsule height-field collider of git
revision REV (its jaxloco/sim/hfield_contact.py loaded beside this one), the rows interleaved
with the others', to measure a change of that collider in one process:

    python bench/colliders.py --env h1_rough --sets none knees,upper_shins --num-envs 128 \
        --rounds 5 --capsule-baseline 1004e1a

raw: a jitted lax.scan of the vmapped env step with uniform random actions (no learning,
no resets), as bench/throughput.py's raw rate. Each row gives the median over the rounds
and ``over_first``: its rate divided by the first choice's (list "none", feet only, first)
with the same capsule collider.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from jaxloco.running.rundir import write_json  # noqa: E402  (after the path)


def baseline_capsules(rev: str):
    """``capsule_collider`` of git revision ``rev``'s jaxloco/sim/hfield_contact.py, for the
    A/B (a revision from before the factory: its ``capsule_hfield``, whatever the cells)."""
    import subprocess
    import types

    where = f"{rev}:jaxloco/sim/hfield_contact.py"
    source = subprocess.run(["git", "show", where], cwd=Path(__file__).resolve().parents[1],
                            check=True, capture_output=True, text=True).stdout
    module = types.ModuleType("hfield_contact_baseline")
    exec(compile(source, where, "exec"), module.__dict__)
    if hasattr(module, "capsule_collider"):
        return module.capsule_collider
    return lambda cells: module.capsule_hfield


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--env", default="h1_rough")
    parser.add_argument("--sets", nargs="+", default=["none", "knees,shins"],
                        help="collider choices: comma-separated set names, 'none' for feet only")
    parser.add_argument("--field", choices=("colliders", "self_collisions", "hfield_contacts"),
                        default="colliders", help="the env.physics field the sets are for")
    parser.add_argument("--num-envs", type=int, default=8192)
    parser.add_argument("--raw-steps", type=int, default=100)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--capsule-baseline", metavar="REV",
                        help="also run each choice with this git revision's capsule collider")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()

    import jax

    import envs  # noqa: F401  (registers the task definitions)
    from bench.throughput import random_steps
    from jaxloco import config as cfglib
    from jaxloco.running import experiment
    from jaxloco.sim import hfield_contact

    device = jax.devices()[0]
    ours = hfield_contact.capsule_collider
    colliders = {"": ours}
    if args.capsule_baseline:
        colliders[args.capsule_baseline] = baseline_capsules(args.capsule_baseline)
    runs = []
    for sets in args.sets:
        if args.field == "hfield_contacts":
            value = sets
        else:  # a tuple of set names
            value = "()" if sets == "none" else f"({sets})"
        config = cfglib.override(experiment.default_config(args.env),
                                 [f"env.physics.{args.field}={value}"])
        for rev, capsules in colliders.items():
            hfield_contact.capsule_collider = capsules  # what use() puts in MJX's table
            try:
                env = experiment.build_env(config)
                roll = jax.jit(random_steps(env, args.num_envs, args.raw_steps))
                state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0),
                                                                      args.num_envs))
                t0 = time.time()
                compiled = roll.lower(state, jax.random.PRNGKey(1)).compile()
                compile_s = time.time() - t0
            finally:
                hfield_contact.capsule_collider = ours
            jax.block_until_ready(compiled(state, jax.random.PRNGKey(1)))
            runs.append({"sets": sets, "capsules": rev or "working tree", "compiled": compiled,
                         "state": state, "times": [], "compile_s": compile_s})
    for r in range(args.rounds):
        for run in runs:
            t0 = time.time()
            jax.block_until_ready(run["compiled"](run["state"], jax.random.PRNGKey(2 + r)))
            run["times"].append(time.time() - t0)
    rows = []
    for run in runs:
        median = sorted(run["times"])[len(run["times"]) // 2]
        rows.append({"env": args.env, args.field: run["sets"], "capsules": run["capsules"],
                     "num_envs": args.num_envs, "raw_steps": args.raw_steps,
                     "raw_env_steps_per_s": args.num_envs * args.raw_steps / median,
                     "raw_compile_s": run["compile_s"], "rounds": args.rounds,
                     "device": device.device_kind, "platform": device.platform})
    for row in rows:  # against the first choice with the same capsule collider
        first = next(r for r in rows if r["capsules"] == row["capsules"])
        row["over_first"] = row["raw_env_steps_per_s"] / first["raw_env_steps_per_s"]
        print(json.dumps(row), flush=True)
    write_json(args.out, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
