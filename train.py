"""Train a jaxloco policy:  python train.py --env h1_flat [name.field=value ...]

Defaults are the full GPU settings; without a GPU, train.py says so and switches to a small
preset that finishes on a CPU in minutes (--preset gpu|cpu forces either).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="h1_flat", help="task name (see README's env table)")
    parser.add_argument("overrides", nargs="*", help="dotted config overrides, e.g. "
                        "ppo.num_envs=4096 env.rewards.feet_slide=-0.1")
    parser.add_argument("--preset", choices=("auto", "gpu", "cpu"), default="auto",
                        help="auto: GPU settings on a GPU, the small CPU preset otherwise")
    parser.add_argument("--run-dir", type=Path, help="where to write (default runs/ENV-TIME)")
    parser.add_argument("--resume", type=Path, metavar="RUN_DIR",
                        help="continue a run from its latest checkpoint")
    parser.add_argument("--devices", type=int, default=None,
                        help="train data-parallel on N devices (0: all devices of all hosts)")
    parser.add_argument("--distributed", action="store_true",
                        help="multi-host: start jax.distributed first (JAX_COORDINATOR_ADDRESS, "
                        "JAX_NUM_PROCESSES, JAX_PROCESS_ID or an auto-detected cluster)")
    parser.add_argument("--print-config", action="store_true", help="print the config and exit")
    args = parser.parse_args(argv)

    import jax

    if args.distributed:
        from jaxloco.learning.parallel import initialize_distributed

        initialize_distributed()
    if args.devices is not None:
        args.overrides = [*args.overrides, f"run.devices={args.devices}"]

    import envs
    from jaxloco import config as cfglib
    from jaxloco.running import experiment

    experiment.enable_compilation_cache()

    try:
        if args.resume:
            config = experiment.load_config(args.resume)
            config = cfglib.override(config, args.overrides)
            run_dir = args.resume
        else:
            envs.get_task(args.env)
            config = experiment.default_config(args.env)
            gpu = jax.default_backend() == "gpu"
            preset = args.preset if args.preset != "auto" else ("gpu" if gpu else "cpu")
            if preset == "cpu":
                if args.preset == "auto":
                    print(f"No GPU found (JAX backend: {jax.default_backend()}): using the small "
                          "CPU preset; pass --preset gpu for the full settings.")
                config = cfglib.override(config, experiment.CPU_PRESET)
            config = cfglib.override(config, args.overrides)
            run_dir = args.run_dir or Path("runs") / f"{args.env}-{time.strftime('%Y%m%d-%H%M%S')}"
    except (KeyError, cfglib.ConfigError) as err:
        print(f"error: {err.args[0] if isinstance(err, KeyError) else err}", file=sys.stderr)
        return 2
    if args.print_config:
        print(cfglib.dumps(config))
        return 0
    n_dev = config.run.devices or jax.device_count()
    print(f"training {config.env_name}: {config.ppo.num_envs} envs x {config.ppo.unroll_length} "
          f"steps x {config.ppo.num_iterations} iterations on {n_dev} "
          f"{jax.devices()[0].platform} device(s) -> {run_dir}")
    try:
        summary = experiment.run(config, run_dir, resume=args.resume is not None)
    except (experiment.TrainingDiverged, cfglib.ConfigError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    print(json.dumps({k: v for k, v in summary.items() if k != "final"}, indent=2))
    print(f"policy: {summary['policy']}\nevaluate: python eval.py --env {config.env_name} "
          f"--policy {summary['policy']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
