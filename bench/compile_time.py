"""Where the compile time and the run time of one training iteration go; JSON out.

    python bench/compile_time.py --env h1_flat --num-envs 8192
    python bench/compile_time.py --options '{}' '{"xla_gpu_autotune_level": 0}'

Each part is traced and lowered, then compiled by XLA, on its own (one device):

- env_step: a lax.scan of the vmapped env step (what bench/throughput.py's raw rate runs);
- env_reset_block: the vmapped ``reset_from`` of one auto-reset block (capacity envs) as
  auto-resets run it; for a task with light auto-resets (``RobotEnv.light_autoreset``)
  also env_reset_block_placed, the same placed with MJX's kinematics, com and contacts
  instead, and for every task env_reset_block_full_forward, with the full ``mjx.forward``;
- rollout: the unroll with policy, critic and auto-reset (trainer.rollout);
- update: GAE and the epochs x minibatches of PPO updates on one unroll (trainer.update);
- train_step: the whole jitted call (``iterations_per_call`` iterations in a lax.scan),
  once per entry of --options (XLA compiler options, e.g. the GPU autotuning level), each
  also timed per call, so a compile-time saving is weighed against the run time it costs.

rollout_s and update_s are the run times of one call of those parts; their sum against
train_step's time per iteration shows what fusing them into one graph saves. The persistent
compilation cache is off, but within one process XLA reuses what it autotuned for the earlier
parts, so train_step compiles faster here than in a fresh process (bench/throughput.py's
train_compile_s is that cold figure).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from jaxloco.running.rundir import write_json  # noqa: E402  (after the path)


def _compile(fn, *args, options: dict | None = None) -> tuple[object, dict]:
    t0 = time.time()
    lowered = fn.lower(*args)
    t1 = time.time()
    compiled = lowered.compile(options) if options else lowered.compile()
    t2 = time.time()
    return compiled, {"lower_s": t1 - t0, "compile_s": t2 - t1}


def _run_time(compiled, args_fn, calls: int) -> float:
    """Median seconds per call (after one warm-up call); args_fn() gives fresh arguments."""
    import jax

    times = []
    for i in range(calls + 1):
        args = args_fn()
        jax.block_until_ready(args)
        t0 = time.time()
        jax.block_until_ready(compiled(*args))
        if i:
            times.append(time.time() - t0)
    return sorted(times)[len(times) // 2]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--env", default="h1_flat")
    parser.add_argument("--num-envs", type=int, default=8192)
    parser.add_argument("--precision", default="default", choices=["default", "high", "highest"])
    parser.add_argument("--options", nargs="+", default=["{}"],
                        help="XLA compiler options for train_step, one JSON dict each")
    parser.add_argument("--parts", nargs="+",
                        default=["env_step", "env_reset_block", "rollout", "update"],
                        help="parts compiled on their own before train_step")
    parser.add_argument("--calls", type=int, default=3)
    parser.add_argument("overrides", nargs="*", help="config overrides, as for train.py")
    parser.add_argument("--out", type=Path, help="also write the JSON here")
    args = parser.parse_args()
    options = [json.loads(o) for o in args.options]

    import jax
    import jax.numpy as jnp

    from jaxloco import config as cfglib
    import envs  # noqa: F401  (registers the task definitions)
    from jaxloco.running import experiment
    from jaxloco.learning.ppo import make_train

    jax.config.update("jax_default_matmul_precision", args.precision)
    jax.config.update("jax_enable_compilation_cache", False)
    config = cfglib.override(experiment.default_config(args.env), args.overrides)
    ppo = dataclasses.replace(config.ppo, num_envs=args.num_envs)
    env = experiment.build_env(config)
    trainer = make_train(ppo, env)
    device = jax.devices()[0]
    result = {"env": args.env, "num_envs": args.num_envs, "precision": args.precision,
              "device": device.device_kind, "platform": device.platform,
              "jax": jax.__version__, "iterations_per_call": ppo.iterations_per_call,
              "parts": {}, "train_step": []}

    def report(name, row):
        result["parts"][name] = row
        print(json.dumps({name: row}), flush=True)

    init = jax.jit(trainer.init)
    state = init(jax.random.PRNGKey(0))
    key = jax.random.PRNGKey(1)
    n = args.num_envs
    if "env_step" in args.parts:
        from throughput import random_steps  # bench/ is this script's import path

        steps = jax.jit(random_steps(env, n, ppo.unroll_length))
        compiled, row = _compile(steps, state.env_state, key)
        row["run_s"] = _run_time(compiled, lambda: (state.env_state, key), args.calls)
        report("env_step", row)
    if "env_reset_block" in args.parts and hasattr(env, "reset_from"):
        import inspect

        from mujoco import mjx

        capacity = trainer.reset_capacity
        block = jax.tree.map(lambda x: x[:capacity], state.env_state)
        keys = jax.random.split(key, capacity)
        place = inspect.getattr_static(type(env), "_place")  # the staticmethod itself
        light = env.light_autoreset
        # The block as auto-resets run it; then placed with MJX's kinematics, com and
        # contacts (a task without light auto-resets); then with the full mjx.forward.
        variants = [("env_reset_block", light, place),
                    ("env_reset_block_full_forward", False, staticmethod(mjx.forward))]
        if light:
            variants.insert(1, ("env_reset_block_placed", False, place))
        for name, use_light, placement in variants:
            type(env)._place, env.light_autoreset = placement, use_light
            try:
                compiled, row = _compile(jax.jit(jax.vmap(env.reset_from)), block, keys)
            finally:
                type(env)._place, env.light_autoreset = place, light
            row.update(capacity=capacity,
                       run_s=_run_time(compiled, lambda: (block, keys), args.calls))
            report(name, row)
    traj = None
    if "rollout" in args.parts or "update" in args.parts:
        compiled, row = _compile(jax.jit(trainer.rollout), state, key)
        row["run_s"] = _run_time(compiled, lambda: (state, key), args.calls)
        traj = compiled(state, key)[3]
        if "rollout" in args.parts:
            report("rollout", row)
    if "update" in args.parts:
        compiled, row = _compile(jax.jit(trainer.update), state, traj, key)
        row["run_s"] = _run_time(compiled, lambda: (state, traj, key), args.calls)
        report("update", row)
    del traj

    for opts in options:
        compiled, row = _compile(trainer.train_step, state, options=opts)
        # train_step donates its input: each call gets a fresh copy of the initial state.
        fresh = lambda: (jax.tree.map(jnp.copy, state),)
        per_call = _run_time(compiled, fresh, args.calls)
        row.update(options=opts, run_s=per_call,
                   run_s_per_iteration=per_call / ppo.iterations_per_call,
                   train_env_steps_per_s=trainer.steps_per_iteration
                   * ppo.iterations_per_call / per_call)
        result["train_step"].append(row)
        print(json.dumps({"train_step": row}), flush=True)
        del compiled
    parts = result["parts"]
    if "rollout" in parts and "update" in parts and result["train_step"]:
        split = parts["rollout"]["run_s"] + parts["update"]["run_s"]
        result["learner_share"] = parts["update"]["run_s"] / split
        if "env_step" in parts:
            result["rollout_over_env_step"] = parts["rollout"]["run_s"] / parts["env_step"]["run_s"]
    print(json.dumps(result, indent=1))
    write_json(args.out, result, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
