"""A training run: config tree, run directory, logging, checkpoints and export.

``train.py`` is a thin shell over ``run``; tests call ``run`` directly with tiny configs.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from pathlib import Path
from typing import Any, Callable

import jax
import numpy as np

from jaxloco import config as cfglib
from jaxloco.running.checkpoint import Checkpointer
from jaxloco.deployment.export import export_policy
from jaxloco.locomotion import EnvConfig
from jaxloco.learning.ppo import PPOConfig, make_train


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """Everything outside the env and the learner."""

    seed: int = 0
    checkpoint_every: int = 50
    """Iterations between checkpoints (rounded up to whole calls)."""
    keep_checkpoints: int = 3
    max_minutes: float = 0.0
    """Stop (with a checkpoint) after this much training wall-clock; 0 means no limit."""
    devices: int = 1
    """Devices to train on, data-parallel (0: every device of every host)."""
    checkpoint_envs: bool = True
    """Checkpoints hold every env's physics state (exact resume; ~100 kB per env). false:
    only the learner and each env's curriculum state (terrain level and type, command
    range); a resume starts fresh episodes on those levels. Megabytes instead of about a
    gigabyte at 8192 envs."""


@dataclasses.dataclass(frozen=True)
class ExperimentConfig:
    env_name: str = "h1_flat"
    env: EnvConfig = EnvConfig()
    ppo: PPOConfig = PPOConfig()
    run: RunConfig = RunConfig()


# The preset a CPU-only machine switches to: minutes, not hours.
CPU_PRESET = (
    "ppo.num_envs=64", "ppo.unroll_length=16", "ppo.num_iterations=12",
    "ppo.iterations_per_call=4", "ppo.num_minibatches=4", "ppo.num_epochs=2",
    "run.checkpoint_every=4",
)


def enable_compilation_cache(path: str | None = None) -> str | None:
    """Keep compiled XLA programs on disk so that a rerun, a resume or an eval of the same
    config skips most of its compile. The folder is ``path`` if given, else
    JAXLOCO_COMPILATION_CACHE (default ~/.cache/jaxloco/xla); an empty value or "off" leaves
    the cache off. The folder is trusted code: keep it private."""
    import os

    if path is None:
        path = os.environ.get("JAXLOCO_COMPILATION_CACHE",
                              str(Path.home() / ".cache" / "jaxloco" / "xla"))
    if not path or path.lower() == "off":
        return None
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    return path


class TrainingDiverged(RuntimeError):
    """NaN or inf in the training metrics; the last good checkpoint is kept."""


def build_env(config: ExperimentConfig):
    import envs

    task = envs.get_task(config.env_name)
    return task.make(config.env)


def default_config(env_name: str) -> ExperimentConfig:
    import envs

    task = envs.get_task(env_name)
    return task.experiment_config()


def _write_json(path: Path, data: Any) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True))
    tmp.replace(path)


def load_config(run_dir: Path) -> ExperimentConfig:
    path = run_dir / "config.json"
    if not path.is_file():
        raise cfglib.ConfigError(f"{run_dir} is not a run directory: no config.json")
    return cfglib.from_dict(ExperimentConfig, json.loads(path.read_text()))


class _Logger:
    """JSONL + TensorBoard + a one-line progress bar with env steps/s and ETA."""

    def __init__(self, run_dir: Path, total_iterations: int, steps_per_iteration: int,
                 quiet: bool = False):
        self.jsonl = open(run_dir / "metrics.jsonl", "a")
        try:
            from tensorboardX import SummaryWriter
            self.tb = SummaryWriter(str(run_dir / "tb"))
        except ImportError:  # logging to TensorBoard is optional
            self.tb = None
        self.total, self.per_iter, self.quiet = total_iterations, steps_per_iteration, quiet
        self.start = time.time()
        self.start_iter: int | None = None

    def log(self, iteration: int, metrics: dict[str, float], wall: float) -> None:
        if self.start_iter is None:
            self.start_iter = iteration - 1
        row = {"iteration": iteration, "env_steps": iteration * self.per_iter,
               "wall_s": wall, **metrics}
        self.jsonl.write(json.dumps(row) + "\n")
        if self.tb is not None:
            for k, v in metrics.items():
                self.tb.add_scalar(k, v, iteration * self.per_iter)

    def progress(self, iteration: int, metrics: dict[str, float], sps: float) -> None:
        self.jsonl.flush()  # once per call: a killed run keeps its log up to the last call
        if self.quiet:
            return
        done = iteration / self.total
        bar = "#" * int(30 * done) + "-" * (30 - int(30 * done))
        left = (self.total - iteration) * self.per_iter / max(sps, 1e-9)
        msg = (f"\r[{bar}] {iteration}/{self.total} it | {sps:,.0f} env steps/s | "
               f"ETA {left / 60:5.1f} min | return {metrics.get('episode/return', 0):7.2f} | "
               f"len {metrics.get('episode/length_s', 0):5.1f}s | "
               f"falls {metrics.get('episode/fall_rate', 0):.2f} | "
               f"vel err {metrics.get('rollout/lin_vel_error', 0):.2f}"
               + (f" | level {metrics['rollout/terrain_level']:.2f}"
                  if "rollout/terrain_level" in metrics else ""))
        sys.stdout.write(msg)
        sys.stdout.flush()

    def close(self) -> None:
        if not self.quiet:
            sys.stdout.write("\n")
        self.jsonl.close()
        if self.tb is not None:
            self.tb.close()


def to_host(x: jax.Array) -> np.ndarray:
    """Numpy copy of a replicated array, also when the mesh spans several processes."""
    if isinstance(x, jax.Array) and not x.is_fully_addressable:
        return np.asarray(x.addressable_data(0))
    return np.asarray(x)


def _host_metrics(metrics: dict[str, jax.Array]) -> list[dict[str, float]]:
    """Stacked [K] metrics of one call -> K rows of floats."""
    arrays = {k: to_host(v) for k, v in metrics.items()}
    k = len(next(iter(arrays.values())))
    rows = [{name: float(a[i]) for name, a in arrays.items()} for i in range(k)]
    for row in rows:
        if row.get("episode/count", 1) == 0:  # no episode ended: no episode statistics
            for name in [n for n in row if n.startswith("episode/") and n != "episode/count"]:
                del row[name]
    return rows


MILESTONES = {
    "fall_rate<=0.02": lambda r: r.get("episode/count", 0) > 0 and r["episode/fall_rate"] <= 0.02,
    "lin_vel_error<0.2": lambda r: r.get("rollout/lin_vel_error", 1e9) < 0.2,
}


def _milestones(reached: dict[str, float], row: dict[str, float], wall: float,
                env_steps: int) -> None:
    """Record the first wall-clock (s) and env step at which each milestone holds."""
    for name, test in MILESTONES.items():
        if name not in reached and test(row):
            reached[name] = wall
            reached[name + ":env_steps"] = env_steps


def run(config: ExperimentConfig, run_dir: Path, resume: bool = False, quiet: bool = False,
        on_call: Callable[[int, dict[str, float]], None] | None = None) -> dict[str, Any]:
    """Train (or resume) a run in ``run_dir``; returns a summary dict.

    Each call of the jitted step runs ``ppo.iterations_per_call`` iterations. Checkpoints
    hold the full TrainState (networks, optimiser, normalisers, envs, rng, iteration), so a
    resumed run on the same device continues exactly as if it had not stopped; with
    ``run.checkpoint_envs=false`` they hold the learner and the curricula only, and a resume
    starts fresh episodes.
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    env = build_env(config)
    mesh = None
    if config.run.devices != 1:
        from jaxloco.learning.parallel import data_mesh

        mesh = data_mesh(config.run.devices or None)
    trainer = make_train(config.ppo, env, mesh)
    ckpt = Checkpointer(run_dir, keep=config.run.keep_checkpoints)
    compile_start = time.time()
    init = jax.jit(trainer.init)
    state = trainer.place(init(jax.random.PRNGKey(config.run.seed)))
    lean = not config.run.checkpoint_envs
    if resume:
        if lean:
            state = trainer.rebuild(ckpt.restore(trainer.lean(state)))
        else:
            state = ckpt.restore(state)
        print(f"resumed {run_dir} at iteration {int(to_host(state.iteration))}")
    else:
        _write_json(run_dir / "config.json", cfglib.to_dict(config))
    total = config.ppo.num_iterations
    per_call = config.ppo.iterations_per_call
    if total % per_call:
        raise cfglib.ConfigError(f"ppo.num_iterations ({total}) must be a multiple of "
                                 f"ppo.iterations_per_call ({per_call})")
    logger = _Logger(run_dir, total, trainer.steps_per_iteration, quiet)
    iteration = int(to_host(state.iteration))
    compiled = trainer.train_step.lower(state).compile()
    compile_s = time.time() - compile_start
    wall_offset = 0.0
    if resume and (run_dir / "metrics.jsonl").is_file():
        rows = [json.loads(l) for l in (run_dir / "metrics.jsonl").read_text().splitlines() if l]
        rows = [r for r in rows if r["iteration"] <= iteration]
        wall_offset = rows[-1]["wall_s"] if rows else 0.0
        (run_dir / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    start = time.time()
    last_ckpt = iteration
    sps = 0.0
    last_row: dict[str, float] = {}
    milestones: dict[str, float] = {}
    limit_s = config.run.max_minutes * 60

    def export() -> Path:
        host = jax.tree.map(to_host, (state.params, state.policy_norm))
        done = int(to_host(state.iteration))
        return export_policy(run_dir / "policy.npz", host[0], host[1], env, config.env_name,
                             config.ppo.normalize_observations,
                             extra={"iteration": done,
                                    "env_steps": done * trainer.steps_per_iteration})

    try:
        while iteration < total and not (limit_s and time.time() - start > limit_s):
            t0 = time.time()
            state, metrics = compiled(state)
            rows = _host_metrics(metrics)
            dt = time.time() - t0
            sps = per_call * trainer.steps_per_iteration / dt
            for row in rows:
                iteration += 1
                bad = [k for k, v in row.items() if not math.isfinite(v)]
                if bad:
                    raise TrainingDiverged(
                        f"non-finite training metrics at iteration {iteration}: {bad[:5]}; the "
                        f"last good checkpoint (iteration {ckpt.latest_step()}) is kept in "
                        f"{ckpt.directory}. Try a lower ppo.learning_rate or "
                        "JAX_DEFAULT_MATMUL_PRECISION=highest.")
                row["perf/env_steps_per_s"] = sps
                wall = wall_offset + time.time() - start
                logger.log(iteration, row, wall)
                _milestones(milestones, row, wall, iteration * trainer.steps_per_iteration)
                last_row = {**last_row, **row}  # episode stats: the latest that exist
            logger.progress(iteration, last_row, sps)
            if on_call is not None:
                on_call(iteration, last_row)
            out_of_time = limit_s and time.time() - start > limit_s
            if (iteration - last_ckpt >= config.run.checkpoint_every or iteration >= total
                    or out_of_time):
                ckpt.save(iteration, trainer.lean(state) if lean else state)
                last_ckpt = iteration
                export()  # a killed run still leaves the policy of its last checkpoint
    finally:
        logger.close()
        ckpt.close()
    policy_path = export()
    summary = {"iterations": iteration, "env_steps": iteration * trainer.steps_per_iteration,
               "compile_s": compile_s, "train_s": time.time() - start,
               "env_steps_per_s": sps, "policy": str(policy_path), "milestones": milestones,
               "final": last_row}
    _write_json(run_dir / "summary.json", summary)
    try:
        from jaxloco.running.plots import plot_run
        plot_run(run_dir)
    except Exception as err:  # a plot must never lose a finished run
        print(f"warning: could not plot learning curves: {err}")
    return summary
