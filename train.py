"""Train a jaxloco policy:  python train.py --env h1_flat [name.field=value ...]

Defaults are the full GPU settings; without a GPU, train.py says so and switches to a small
preset that finishes on a CPU in minutes (--preset gpu|cpu forces either).

A new run writes to a new runs/ENV-TIME (or --run-dir, which must be empty unless
--overwrite); --init-from POLICY starts its actor from a trained policy file or run
(fine-tuning). --resume RUN_DIR continues a run from its newest good checkpoint; on a resume
only the iteration budget, time limit, checkpointing and device count may change. A bad
value, a taken run directory or a run that cannot be resumed is one "error:" line on stderr
and exit code 2, with nothing written.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    from jaxloco.running.cli import Parser, refuse

    parser = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default=None,
                        help="task name (see README's env table; default h1_flat)")
    parser.add_argument("overrides", nargs="*", help="dotted config overrides, e.g. "
                        "ppo.num_envs=4096 env.rewards.feet_slide=-0.1")
    parser.add_argument("--preset", choices=("auto", "gpu", "cpu"), default="auto",
                        help="auto: GPU settings on a GPU, the small CPU preset otherwise")
    parser.add_argument("--run-dir", type=Path,
                        help="where to write (default: a new runs/ENV-TIME); must be empty")
    parser.add_argument("--overwrite", action="store_true",
                        help="empty --run-dir first (it must not be in use by another process)")
    parser.add_argument("--resume", type=Path, metavar="RUN_DIR",
                        help="continue a run from its newest good checkpoint")
    parser.add_argument("--init-from", metavar="POLICY",
                        help="fine-tune: start the actor and its observation normaliser from a "
                        "policy file (run.init_from; the critic starts fresh, see "
                        "ppo.critic_warmup_iterations)")
    parser.add_argument("--devices", type=int, default=None,
                        help="train data-parallel on N devices (0: all devices of all hosts)")
    parser.add_argument("--distributed", action="store_true",
                        help="multi-host: start jax.distributed first (JAX_COORDINATOR_ADDRESS, "
                        "JAX_NUM_PROCESSES, JAX_PROCESS_ID or an auto-detected cluster)")
    parser.add_argument("--print-config", action="store_true",
                        help="print the config (JSON, alone on stdout) and exit")
    args = parser.parse_args(argv)
    if args.resume and (args.run_dir or args.overwrite):
        parser.error("--resume continues its own directory: drop --run-dir / --overwrite")
    if args.resume and args.init_from:
        parser.error("--resume continues from the run's own checkpoint: drop --init-from")

    import jax

    if args.distributed:
        from jaxloco.learning.parallel import initialize_distributed

        initialize_distributed()
    if args.devices is not None:
        args.overrides = [*args.overrides, f"run.devices={args.devices}"]
    if args.init_from:
        args.overrides = [*args.overrides, f"run.init_from={args.init_from}"]

    # Import-time notes go to stderr (mujoco-mjx's that Warp is absent, dropped): stdout is
    # the config or the summary.
    from jaxloco.imports import notes_to_stderr

    with notes_to_stderr():
        import envs  # noqa: F401  (registers the task definitions)
        from jaxloco import config as cfglib
        from jaxloco.running import experiment
        from jaxloco.running.checkpoint import CheckpointError
        from jaxloco.running.rundir import RunDirError
        from jaxloco.tasks import get_task

    experiment.enable_compilation_cache()
    refusals = (KeyError, cfglib.ConfigError, RunDirError, CheckpointError)

    try:
        if args.resume:
            config = experiment.load_config(args.resume)
            if args.env is not None and args.env != config.env_name:
                raise cfglib.ConfigError(f"--env {args.env}: {args.resume} is a "
                                         f"{config.env_name} run, and a resume keeps its env")
            config = cfglib.override(config, args.overrides)
        else:
            env_name = args.env or "h1_flat"
            get_task(env_name)
            config = experiment.default_config(env_name)
            gpu = jax.default_backend() == "gpu"
            preset = args.preset if args.preset != "auto" else ("gpu" if gpu else "cpu")
            if preset == "cpu":
                if args.preset == "auto":
                    print(f"No GPU found (JAX backend: {jax.default_backend()}): using the small "
                          "CPU preset; pass --preset gpu for the full settings.", file=sys.stderr)
                config = cfglib.override(config, experiment.CPU_PRESET)
            config = cfglib.override(config, args.overrides)
    except refusals as err:
        return refuse(err)
    if args.print_config:
        try:  # what training would refuse (collider sets, walker or init files) is refused
            # here too, in under a second: nothing compiles
            env = experiment.build_env(cfglib.validate(config))
            if not args.resume:  # a resume never reads its init_from file again
                experiment.initial_policy(config, env)
        except refusals as err:
            return refuse(err)
        print(cfglib.dumps(config))
        return 0
    try:
        summary = experiment.run(config, args.resume or args.run_dir,
                                 resume=args.resume is not None, overwrite=args.overwrite)
    except refusals as err:
        return refuse(err)
    except experiment.TrainingDiverged as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    print(json.dumps({k: v for k, v in summary.items() if k != "final"}, indent=2))
    if summary["this_part"]["stopped"] == "SIGTERM":
        print(f"stopped by SIGTERM after iteration {summary['iterations']}, with a checkpoint: "
              f"continue with python train.py --resume {summary['run_dir']}", file=sys.stderr)
    print(f"policy: {summary['policy']}\nevaluate: make eval POLICY={summary['policy']}"
          f"  (or .venv/bin/python eval.py --policy {summary['policy']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
