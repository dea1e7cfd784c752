"""Does the matmul precision change what PPO learns? Same config and seed, one run per
precision, in one process; JSON out.

    python bench/precision_learning.py --env h1_flat --iterations 300 --precision default highest
    python bench/precision_learning.py --precision highest -- ppo.num_envs=4096   # overrides

For each precision (``jax_default_matmul_precision``: "default" is TF32 on NVIDIA GPUs,
"highest" full fp32) this trains ``--iterations`` iterations with train.py's defaults and
reports the compile time, the training env steps/s, the env steps and wall-clock at which
each milestone of train.py was first reached, and the mean of the key metrics over the last
``--tail`` iterations. Env steps are the fair axis for learning (the same for both);
wall-clock folds in the speed.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from jaxloco.running.rundir import write_json  # noqa: E402  (after the path)

KEYS = ("episode/fall_rate", "episode/length_s", "episode/return", "rollout/lin_vel_error",
        "rollout/ang_vel_error", "rollout/terrain_level", "train/kl", "train/action_std")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--env", default="h1_flat")
    parser.add_argument("--iterations", type=int, default=300)
    parser.add_argument("--precision", nargs="+", default=["default", "highest"],
                        choices=["default", "high", "highest"])
    parser.add_argument("--tail", type=int, default=50, help="iterations averaged at the end")
    parser.add_argument("--run-root", type=Path, help="keep the runs here (default: a temp dir)")
    parser.add_argument("overrides", nargs="*", help="config overrides, as for train.py")
    parser.add_argument("--out", type=Path, help="also write the JSON here")
    args = parser.parse_args()

    import jax
    import numpy as np

    from jaxloco import config as cfglib
    import envs  # noqa: F401  (registers the task definitions)
    from jaxloco.running import experiment

    experiment.enable_compilation_cache()  # as train.py: reuses a bench's compile of the step
    root = args.run_root or Path(tempfile.mkdtemp(prefix="precision_"))
    device = jax.devices()[0]
    results = []
    for precision in args.precision:
        jax.config.update("jax_default_matmul_precision", precision)
        config = cfglib.override(experiment.default_config(args.env),
                                 [*args.overrides, f"ppo.num_iterations={args.iterations}",
                                  "run.checkpoint_every=1000000"])
        run_dir = root / f"{args.env}-{precision}"
        summary = experiment.run(config, run_dir, quiet=True)
        rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
        tail = rows[-args.tail:]
        # Episode statistics exist only in iterations where some episode ended.
        last = {k: float(np.mean([r[k] for r in tail if k in r])) for k in KEYS
                if any(k in r for r in tail)}
        row = {"env": args.env, "precision": precision, "device": device.device_kind,
               "num_envs": config.ppo.num_envs, "seed": config.run.seed,
               "iterations": summary["iterations"], "env_steps": summary["env_steps"],
               "compile_s": summary["compile_s"], "train_s": summary["train_s"],
               "env_steps_per_s": summary["env_steps"] / summary["train_s"],
               "milestones": summary["milestones"], f"last_{len(tail)}_iterations": last}
        print(json.dumps(row), flush=True)
        results.append(row)
    write_json(args.out, results, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
