"""Raw env steps/s vs training env steps/s on the same env and batch, in one run; JSON out.

    python bench/throughput.py --env h1_flat --num-envs 4096 8192
    python bench/throughput.py --env h1_flat h1_rough --num-envs 8192   # rough / flat ratio
    python bench/throughput.py --env h1_rough --num-envs 8192 --devices 1 2 4 8 --no-raw
    python bench/throughput.py --precision default highest   # TF32 vs full fp32 learner
    python bench/throughput.py --precision default -- env.physics.matmul_precision=default
        # and physics

raw: a jitted lax.scan of the vmapped env step with uniform random actions in [-1, 1]
(no learning, no resets). train: the full PPO iteration (rollout with auto-reset, GAE,
5 x 4 minibatch updates, normaliser). ratio = train / raw: what the learner costs on top of
physics. train_compile_s: tracing, lowering and compiling the jitted training call
(train_lower_s of it before XLA starts). With several envs, each row
also gets ``*_over_<first env>``: its raw and training rates divided by the first env's at the
same batch size and precision, measured in the same process.

--resets light placed: the training rate with each auto-reset placement (RobotEnv.
light_autoreset), beside one raw rate.

--reset-capacity C1 C2 ...: the training rate with each auto-reset block size (envs per block
per device; the default is an eighth of the envs), beside one raw rate; each row after the
first size's gets train_over_capacity_C1, its training rate over the first size's.

--devices D1 D2 ...: weak scaling. --num-envs is then the batch per device; each count D trains
D x num_envs envs data-parallel on a mesh of the first D devices, and
scaling_efficiency = rate(D) / (D x rate(first count) / first count).
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from jaxloco.running.rundir import write_json  # noqa: E402  (after the path)


def random_steps(env, num_envs: int, steps: int):
    """(state, rng) -> state after ``steps`` vmapped env steps with uniform random actions in
    [-1, 1] (no resets): the raw physics rate's program. Un-jitted."""
    import jax

    v_step = jax.vmap(env.step)

    def roll(state, rng):
        def body(carry, _):
            s, k = carry
            k, k_a = jax.random.split(k)
            a = jax.random.uniform(k_a, (num_envs, env.action_size), minval=-1.0, maxval=1.0)
            return (v_step(s, a), k), None
        (state, _), _ = jax.lax.scan(body, (state, rng), None, length=steps)
        return state

    return roll


def raw_rate(env, num_envs: int, steps: int, repeats: int) -> dict:
    import jax

    roll = jax.jit(random_steps(env, num_envs, steps))
    state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), num_envs))
    t0 = time.time()
    compiled = roll.lower(state, jax.random.PRNGKey(1)).compile()
    compile_s = time.time() - t0
    out = compiled(state, jax.random.PRNGKey(1))
    jax.block_until_ready(out)
    times = []
    for i in range(repeats):
        t0 = time.time()
        out = compiled(state, jax.random.PRNGKey(2 + i))
        jax.block_until_ready(out)
        times.append(time.time() - t0)
    best = sorted(times)[len(times) // 2]
    return {"raw_env_steps_per_s": num_envs * steps / best, "raw_compile_s": compile_s}


def train_rate(env, ppo_config, calls: int, devices: int | None = None) -> dict:
    import jax

    from jaxloco.learning.parallel import data_mesh
    from jaxloco.learning.ppo import make_train

    trainer = make_train(ppo_config, env, data_mesh(devices) if devices else None)
    state = trainer.place(jax.jit(trainer.init)(jax.random.PRNGKey(0)))
    t0 = time.time()
    lowered = trainer.train_step.lower(state)
    lower_s = time.time() - t0
    compiled = lowered.compile()
    compile_s = time.time() - t0
    state, _ = compiled(state)  # warm-up call
    jax.block_until_ready(state)
    times = []
    for _ in range(calls):
        t0 = time.time()
        state, _ = compiled(state)
        jax.block_until_ready(state)
        times.append(time.time() - t0)
    best = sorted(times)[len(times) // 2]
    steps = trainer.steps_per_iteration * ppo_config.iterations_per_call
    return {"train_env_steps_per_s": steps / best, "train_compile_s": compile_s,
            "train_lower_s": lower_s,
            "iterations_per_call": ppo_config.iterations_per_call,
            "reset_capacity": trainer.reset_capacity}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--env", nargs="+", default=["h1_flat"])
    parser.add_argument("--num-envs", type=int, nargs="+", default=[4096, 8192])
    parser.add_argument("--raw-steps", type=int, default=100, help="env steps per raw call")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--train-calls", type=int, default=2)
    parser.add_argument("--precision", nargs="+", default=["default"],
                        choices=["default", "high", "highest"],
                        help="jax_default_matmul_precision values to compare (the global "
                        "setting: it reaches the physics only where env.physics.matmul_precision "
                        "is \"\", and the networks where ppo.matmul_precision is \"\")")
    parser.add_argument("--no-train", action="store_true", help="raw env rate only")
    parser.add_argument("--no-raw", action="store_true", help="training rate only")
    parser.add_argument("--devices", type=int, nargs="+", default=None,
                        help="weak scaling over these device counts (num-envs per device)")
    parser.add_argument("--train-envs", type=int, nargs="*", default=None,
                        help="batch sizes that also get the training rate (default: all)")
    parser.add_argument("--compilation-cache", type=Path, default=None,
                        help="write the compiled programs to this persistent cache folder "
                        "(compile times are cold only while it is empty); default: no cache")
    parser.add_argument("--resets", nargs="+", default=[None], choices=["light", "placed"],
                        help="auto-reset placements to compare in training: light (poses.Poses, "
                        "a velocity task's default) or placed (MJX kinematics, com and "
                        "contacts); the raw rate is measured once for both")
    parser.add_argument("--reset-capacity", type=int, nargs="+", default=[None],
                        help="auto-reset block sizes (envs per block per device, "
                        "ppo.reset_capacity) to compare in training; default: the config's")
    parser.add_argument("overrides", nargs="*", help="config overrides, as for train.py")
    parser.add_argument("--out", type=Path, help="also write the JSON here")
    args = parser.parse_args()
    if any(c is not None and c < 1 for c in args.reset_capacity):
        raise SystemExit(f"error: --reset-capacity {args.reset_capacity}: block sizes >= 1")

    import dataclasses

    import jax

    from jaxloco import config as cfglib
    import envs  # noqa: F401  (registers the task definitions)
    from jaxloco.running import experiment

    if args.compilation_cache:
        experiment.enable_compilation_cache(str(args.compilation_cache))
    device = jax.devices()[0]
    if "light" in args.resets:  # before anything is measured, not after the first env's rows
        for env_name in args.env:
            config = cfglib.override(experiment.default_config(env_name), args.overrides)
            if not experiment.build_env(config).light_autoreset:
                raise SystemExit(f"error: {env_name} has no light auto-resets; compare it with "
                                 "--resets placed")
    results, raw = [], {}

    def find(**want):
        """The first row measured so far with these values."""
        return next((r for r in results if all(r.get(k) == v for k, v in want.items())), None)

    counts = args.devices or [None]
    for precision, env_name, n, d, resets, capacity in itertools.product(
            args.precision, args.env, args.num_envs, counts, args.resets, args.reset_capacity):
        jax.config.update("jax_default_matmul_precision", precision)
        config = cfglib.override(experiment.default_config(env_name), args.overrides)
        total = n * (d or 1)
        ppo = dataclasses.replace(config.ppo, num_envs=total)
        if capacity is not None:
            ppo = dataclasses.replace(ppo, reset_capacity=capacity)
        env = experiment.build_env(config)
        if resets is not None:
            env.light_autoreset = resets == "light"
        row = {"env": env_name, "resets": "light" if env.light_autoreset else "placed",
               "num_envs": total, "precision": precision,
               "physics_matmul_precision": config.env.physics.matmul_precision or precision,
               "learner_matmul_precision": config.ppo.matmul_precision or precision,
               "device": device.device_kind, "platform": device.platform,
               "physics_iterations": config.env.physics.iterations,
               "physics_ls_iterations": config.env.physics.ls_iterations,
               "reset_capacity_asked": capacity}
        if d is not None:
            row.update(devices=d, envs_per_device=n)
        if not args.no_raw:
            key = (precision, env_name, total)
            if key not in raw:  # resets do not run in the raw program
                raw[key] = raw_rate(env, total, args.raw_steps, args.repeats)
            row.update(raw[key])
        if not args.no_train and (args.train_envs is None or n in args.train_envs):
            row.update(train_rate(env, ppo, args.train_calls, d))
            if "raw_env_steps_per_s" in row:
                row["train_over_raw"] = row["train_env_steps_per_s"] / row["raw_env_steps_per_s"]
        like = {"precision": precision, "resets": row["resets"]}
        base = find(env=args.env[0], num_envs=total, reset_capacity_asked=capacity, **like)
        if base is not None and env_name != args.env[0]:
            for key in ("raw_env_steps_per_s", "train_env_steps_per_s"):
                if key in row and key in base:
                    row[f"{key.split('_env')[0]}_over_{args.env[0]}"] = row[key] / base[key]
        first = find(devices=counts[0], env=env_name, envs_per_device=n,
                     reset_capacity_asked=capacity, **like)
        if capacity != args.reset_capacity[0] and "train_env_steps_per_s" in row:
            c0 = find(env=env_name, num_envs=total, devices=d,
                      reset_capacity_asked=args.reset_capacity[0], **like)
            if c0 is not None and "train_env_steps_per_s" in c0:
                row[f"train_over_capacity_{c0['reset_capacity']}"] = (
                    row["train_env_steps_per_s"] / c0["train_env_steps_per_s"])
        if d is not None and first is not None and "train_env_steps_per_s" in row:
            per_device = first["train_env_steps_per_s"] / counts[0]
            row["scaling_efficiency"] = row["train_env_steps_per_s"] / (d * per_device)
        print(json.dumps(row), flush=True)
        results.append(row)
        write_json(args.out, results)  # row by row: a run cut short keeps what it measured
    return 0


if __name__ == "__main__":
    sys.exit(main())
