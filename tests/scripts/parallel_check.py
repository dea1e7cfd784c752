"""Run by tests/test_parallel.py in a fresh process with 4 host CPU devices.

A 4-device run of 4 iterations, and the same run stopped at its iteration-2 checkpoint and
resumed on 1 device. So iterations 3 and 4 run on 1 device and on 4 from the same state, with
the same global batch: the minibatches are drawn from the global batch (ppo.update), so with 2
minibatches per epoch every gradient is over the same rows and only summation order differs.
That one comparison shows both that 1 and 4 devices train alike and that a checkpoint from N
devices resumes on M (2 compiles in all: the stopped run reuses the 4-device program from the
test's compilation cache). Episodes last 0.1 s (5 steps), so they end inside every 4-step
rollout and the auto-reset and episode statistics are compared too.
Prints one JSON line of the largest differences and the fewest episodes ended in a row.
"""

import json
import os
import sys
from pathlib import Path

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=4")
sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import jax  # noqa: E402
import numpy as np  # noqa: E402

from jaxloco import config as cfglib  # noqa: E402
import envs  # noqa: E402,F401  (registers the task definitions)
from jaxloco.running import experiment  # noqa: E402

TINY = ("ppo.num_envs=8", "ppo.unroll_length=4", "ppo.num_minibatches=2", "ppo.num_epochs=2",
        "ppo.actor_hidden=(32,16)", "ppo.critic_hidden=(32,16)", "run.checkpoint_every=2",
        "ppo.iterations_per_call=2", "env.episode_length_s=0.1")


def rows(run_dir):
    return [json.loads(l) for l in (run_dir / "metrics.jsonl").read_text().splitlines()]


def metric_keys(a, b):
    keys = [k for k in a[0] if k.startswith(("train/", "episode/", "rollout/"))
            and k != "train/grad_norm"]
    assert all(set(keys) <= set(r) for r in a + b), "a metric is missing from a row"
    return keys


def max_diff(a, b):
    """(largest relative difference of a metric over the rows, that metric's name)."""
    return max((abs(ra[k] - rb[k]) / (1e-3 + abs(ra[k])), k)
               for ra, rb in zip(a, b) for k in metric_keys(a, b))


def weights_diff(pa, pb):
    a, b = np.load(pa), np.load(pb)
    return max(float(np.max(np.abs(a[k] - b[k]))) for k in a.files if k.startswith("actor/"))


def main(out: Path):
    assert jax.device_count() == 4, jax.devices()
    experiment.enable_compilation_cache()  # the test's own cache: "half" reuses d4's compile
    base = cfglib.override(experiment.default_config("h1_flat"), TINY)
    d4 = out / "d4"
    experiment.run(cfglib.override(base, ["run.devices=4", "ppo.num_iterations=4"]), d4,
                   quiet=True)
    # The same run's iteration-2 checkpoint, resumed on 1 device to iteration 4.
    half = out / "half"
    experiment.run(cfglib.override(base, ["run.devices=4", "ppo.num_iterations=2"]), half,
                   quiet=True)
    cfg = cfglib.override(experiment.load_config(half), ["run.devices=1", "ppo.num_iterations=4"])
    experiment.run(cfg, half, resume=True, quiet=True)
    a, b = rows(d4), rows(half)
    same_start, _ = max_diff(a[:2], b[:2])
    diff, key = max_diff(a[2:], b[2:])
    result = {
        "rel_metric_diff_first_two": same_start,
        "rel_metric_diff_1_vs_4": diff, "worst_metric_1_vs_4": key,
        "weight_diff_1_vs_4": weights_diff(d4 / "policy.npz", half / "policy.npz"),
        "iterations_resumed": [r["iteration"] for r in b],
        "fewest_episodes_ended": min(r["episode/count"] for run in (d4, half)
                                     for r in rows(run)),
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main(Path(sys.argv[1]))
