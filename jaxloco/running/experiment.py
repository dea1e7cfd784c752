"""A training run: its config tree, and ``run``, the sequence of a run's steps.

Each step is its own part of ``jaxloco.running``: the run directory and its lock
(``rundir``), the resume that falls back to the newest good checkpoint and records what it
changed (``resume``, ``checkpoint``), the metrics log (``metrics``), milestones and the
summary (``summary``) and the loop with its NaN guard (``loop``). ``train.py`` is a thin
shell over ``run``; tests call ``run`` directly with tiny configs.
"""

from __future__ import annotations

import dataclasses
import json
import stat
import time
from pathlib import Path
from typing import Any, Callable

import jax

from jaxloco import config as cfglib
from jaxloco.config import FieldError
from jaxloco.deployment.export import export_policy
from jaxloco.learning.ppo import PPOConfig, make_train
from jaxloco.running import loop, rundir, warm_start
from jaxloco.running import resume as resuming
from jaxloco.running.checkpoint import CheckpointError, Checkpointer, lean_state, saved_steps
from jaxloco.running.loop import TrainingDiverged  # noqa: F401  (train.py catches it here)
from jaxloco.running.metrics import Logger, cut_log, to_host
from jaxloco.running.summary import Milestones, summarize, write_summary
from jaxloco.tasks import get_task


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
    init_from: str = ""
    """A policy file (``policy.npz``) whose actor, action std and observation normaliser start
    this run instead of fresh ones: fine-tuning a trained policy on changed physics, rewards
    or randomisation (``jaxloco.running.warm_start``; the critic starts fresh, see
    ``ppo.critic_warmup_iterations``). "" starts from scratch. Read when the run starts; a
    resume continues from the run's own checkpoint."""
    checkpoint_envs: bool = True
    """Checkpoints hold every env's physics state (exact resume; ~100 kB per env). false:
    only the learner and each env's curriculum state (terrain level and type, command
    range); a resume starts fresh episodes on those levels. Megabytes instead of about a
    gigabyte at 8192 envs."""

    def validate(self) -> None:
        """Ranges, checked where the config is parsed."""
        for name in ("checkpoint_every", "keep_checkpoints"):
            if getattr(self, name) < 1:
                raise FieldError(name, getattr(self, name), "an integer >= 1")
        if self.max_minutes < 0:
            raise FieldError("max_minutes", self.max_minutes, "a number >= 0 (0: no limit)")
        if self.devices < 0:
            raise FieldError("devices", self.devices, "an integer >= 0 (0: every device)")


@dataclasses.dataclass(frozen=True)
class ExperimentConfig:
    env_name: str = "h1_flat"
    env: Any = None
    """The task's env config, an instance of its own config class (``default_config``)."""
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


def build_env(config: ExperimentConfig):
    """The env of a run's config (its task from the registry). What a task refuses to be
    built from (a ValueError: colliders it needs, a walker policy file that is missing or not
    a walker) is a ConfigError."""
    try:
        return get_task(config.env_name).make(config.env)
    except ValueError as err:
        raise cfglib.ConfigError(f"env {config.env_name}: {err}") from None


def initial_policy(config: ExperimentConfig, env: Any) -> warm_start.Start | None:
    """What ``run.init_from`` starts the run from, checked against the env and the learner
    (ConfigError on a mismatch), or None without one."""
    if not config.run.init_from:
        return None
    return warm_start.load(config.run.init_from, env, config.ppo.actor_hidden,
                           config.ppo.normalize_observations)


def default_config(env_name: str) -> ExperimentConfig:
    """A task's full GPU settings: its env config and its PPO fields."""
    task = get_task(env_name)
    return ExperimentConfig(env_name=env_name, env=task.config(),
                            ppo=dataclasses.replace(PPOConfig(), **task.ppo))


def override_env(env_name: str, env_config: Any, overrides: list[str]) -> Any:
    """``env_config`` (a config of task ``env_name``) with ``env.KEY=VALUE`` overrides, set on
    the whole experiment config so that errors name the field as the command line does."""
    root = dataclasses.replace(default_config(env_name), env=env_config)
    return cfglib.override(root, overrides).env


def load_config(run_dir: str | Path) -> ExperimentConfig:
    """The config a run directory trains with now (its resumes applied), validated."""
    data, _ = resuming.read_config(Path(run_dir))
    return config_from_dict(data)


def config_from_dict(data: dict[str, Any]) -> ExperimentConfig:
    """``cfglib.to_dict`` output back as an ExperimentConfig, its env part rebuilt with its
    task's own config class (so a task with fields of its own round-trips), validated."""
    config = cfglib.from_dict(ExperimentConfig, data)
    try:
        env_class = get_task(config.env_name).config_class
    except KeyError as err:
        raise cfglib.ConfigError(err.args[0]) from None
    return dataclasses.replace(config, env=cfglib.from_dict(env_class, data.get("env") or {},
                                                            "env"))


def device_mesh(config: ExperimentConfig):
    """The data-parallel mesh of ``run.devices`` (None for one device), after checking that
    the batch splits evenly over it."""
    if config.run.devices == 1:
        return None
    from jaxloco.learning.parallel import data_mesh

    available = len(jax.devices())
    n = config.run.devices or available
    if n > available:
        raise FieldError("run.devices", n, f"at most the {available} devices JAX sees")
    ppo = config.ppo
    if ppo.num_envs % n:
        raise FieldError("ppo.num_envs", ppo.num_envs, f"a multiple of run.devices = {n}")
    batch = ppo.num_envs // n * ppo.unroll_length
    if batch % ppo.num_minibatches:
        raise FieldError("ppo.num_minibatches", ppo.num_minibatches,
                         f"a divisor of the batch of one of {n} devices, {batch}")
    return data_mesh(n)


def export(run_dir: Path, state: Any, env: Any, config: ExperimentConfig,
           steps_per_iteration: int, lineage: dict[str, Any] | None = None) -> Path:
    """``run_dir/policy.npz`` of a state (done at every checkpoint, so that a killed run
    still leaves the policy of its last checkpoint). lineage: the ``init_from`` record of a
    fine-tuned run (``warm_start.Start.provenance``)."""
    params, norm = jax.tree.map(to_host, (state.params, state.policy_norm))
    done = int(to_host(state.iteration))
    extra = {"iteration": done, "env_steps": done * steps_per_iteration,
             "obs_count": float(norm.count), **(lineage or {})}
    return export_policy(run_dir / "policy.npz", params, norm, env, config.env_name,
                         config.ppo.normalize_observations, extra=extra)


def _lineage(run_dir: Path, start: warm_start.Start | None, resumed: bool) -> dict[str, Any]:
    """``{"init_from": ...}`` for a fine-tuned run's exports: from the file it starts from,
    or on a resume from the run's own last export; {} for a run from scratch."""
    if start is not None:
        return {"init_from": start.provenance}
    if resumed:
        try:
            from jaxloco.deployment.numpy_policy import NumpyPolicy

            record = NumpyPolicy.load(run_dir / "policy.npz").meta.get("init_from")
            return {"init_from": record} if record else {}
        except ValueError:  # no export yet, or an unreadable one: nothing to carry over
            return {}
    return {}


def run(config: ExperimentConfig, run_dir: str | Path | None = None, resume: bool = False,
        overwrite: bool = False, quiet: bool = False,
        on_call: Callable[[int, dict[str, float]], None] | None = None) -> dict[str, Any]:
    """Train (or resume) a run in ``run_dir``; returns the summary (also in summary.json).

    run_dir None: a new ``runs/ENV-TIME``. A fresh run needs an empty directory
    (``overwrite`` empties it); a resume continues from the newest checkpoint that restores
    and verifies and may change only ``resume.RESUMABLE`` fields. Every refusal (ConfigError,
    RunDirError, CheckpointError) comes before anything is written. Checkpoints hold the
    full TrainState, so a resumed run continues exactly as if it had not stopped; with
    ``run.checkpoint_envs=false`` they hold the learner and the curricula only, and a resume
    starts fresh episodes.
    """
    cfglib.validate(config)
    if run_dir is None and jax.process_count() > 1:  # each host would name its own
        raise cfglib.ConfigError("a multi-host run needs --run-dir, the same on every host")
    history = _check_resume(config, run_dir) if resume else None
    if run_dir is not None and jax.process_index() == 0:  # before minutes of env building
        rundir.check(run_dir, fresh=not resume, overwrite=overwrite)
    env, trainer, programs = _built(config)
    start = None if resume else initial_policy(config, env)
    run_dir = Path(run_dir) if run_dir is not None else rundir.new_run_dir(config.env_name)
    if not quiet:  # after every check: a refused run prints nothing but its error
        devices = trainer.mesh.size if trainer.mesh is not None else 1
        print(f"training {config.env_name}: {config.ppo.num_envs} envs x "
              f"{config.ppo.unroll_length} steps x {config.ppo.num_iterations} iterations on "
              f"{devices} {jax.devices()[0].platform} device(s) -> {run_dir}", flush=True)
    with rundir.claim(run_dir, fresh=not resume, overwrite=overwrite,
                      primary=jax.process_index() == 0):
        return _train(config, run_dir, env, trainer, history, quiet, on_call, start,
                      programs)


# The env, trainer and compiled programs of this process's last few runs, by what they are
# built from. A run with the same program (another seed, a resume, a rerun: the tests do this
# dozens of times) reuses them; building and tracing MJX again costs more than the compile
# that the persistent cache saves (h1_flat's tiny CPU run: 15 s of a warm-cache run).
_BUILT: dict[tuple, tuple[Any, Any, dict, Any]] = {}
_BUILT_KEEP = 4
_JAX_SETTINGS = (  # a setting this jax version lacks reads as None
    "jax_default_matmul_precision", "jax_enable_x64", "jax_threefry_partitionable",
    "jax_debug_nans", "jax_debug_infs", "jax_numpy_dtype_promotion")


def _files_read(tree: Any) -> list[tuple[str, int, int]]:
    """(resolved path, mtime in ns, size) of every existing file that a string in ``tree``
    names (a walker policy, say): a file replaced between two runs is a new program."""
    found = []
    for leaf in jax.tree.leaves(tree):
        if not isinstance(leaf, str) or not leaf:
            continue
        try:
            path = Path(leaf).resolve()
            info = path.stat()
        except (OSError, ValueError):
            continue
        if stat.S_ISREG(info.st_mode):  # from the one stat: no second look at the path
            found.append((str(path), info.st_mtime_ns, info.st_size))
    return found


def _built(config: ExperimentConfig) -> tuple[Any, Any, dict]:
    """(env, trainer, compiled programs by input signature) for ``config``: reused when an
    earlier run in this process had the same registered task, env and learner configs
    (with the same files behind any path in them) on the same devices under the same global
    JAX settings. Not part of it: the run-only fields (seed, checkpoints, budget, init_from)
    and ``ppo.num_iterations``, the loop's budget, which ``make_train`` does not read (so a
    resume that extends a run reuses its program)."""
    try:
        task = get_task(config.env_name)
    except KeyError:
        task = None  # build_env below says what is wrong
    env_config = cfglib.to_dict(config.env)
    key = (config.env_name, id(task), json.dumps(env_config, sort_keys=True),
           tuple(_files_read(env_config)),
           json.dumps({**cfglib.to_dict(config.ppo), "num_iterations": None}, sort_keys=True),
           config.run.devices, tuple(jax.devices()),
           tuple(getattr(jax.config, name, None) for name in _JAX_SETTINGS))
    if key in _BUILT:
        _BUILT[key] = _BUILT.pop(key)  # most recently used last
    else:
        env = build_env(config)
        # the task is kept with its entry, so that its id in the key is not reused
        _BUILT[key] = (env, make_train(config.ppo, env, device_mesh(config)), {}, task)
        while len(_BUILT) > _BUILT_KEEP:
            _BUILT.pop(next(iter(_BUILT)))
    return _BUILT[key][:3]


def _signature(tree: Any) -> tuple:
    """What a compiled program's inputs must match: the tree, shapes, dtypes, shardings."""
    leaves, treedef = jax.tree.flatten(tree)
    return treedef, tuple((x.shape, x.dtype, x.sharding) for x in leaves)


def _check_resume(config: ExperimentConfig, run_dir: str | Path | None
                  ) -> tuple[list, dict]:
    """(earlier resumes, this resume's changes), read without writing; refuses a directory
    without a checkpoint and a change that a resume may not make."""
    if run_dir is None:
        raise cfglib.ConfigError("a resume needs the run directory to continue")
    _, resumes = resuming.read_config(Path(run_dir))
    steps = saved_steps(run_dir)
    if not steps:
        raise CheckpointError(f"{run_dir} has no checkpoint to resume from; start it again "
                              "without --resume (with --overwrite to replace it)")
    return resumes, resuming.check_changes(load_config(run_dir), config, steps[0])


def _train(config: ExperimentConfig, run_dir: Path, env: Any, trainer: Any,
           history: tuple[list, dict] | None, quiet: bool,
           on_call: Callable[[int, dict[str, float]], None] | None,
           start: warm_start.Start | None, programs: dict) -> dict[str, Any]:
    """``run``'s steps inside the claimed run directory. history: (earlier resumes, this
    resume's changes) of a resume, None for a fresh run. start: what ``run.init_from``
    starts a fresh run from (``warm_start.load``), or None. programs: the compiled programs
    of earlier runs of this trainer (filled here)."""
    lean = not config.run.checkpoint_envs
    lineage = _lineage(run_dir, start, history is not None)
    per_iter = trainer.steps_per_iteration
    ckpt = Checkpointer(run_dir, keep=config.run.keep_checkpoints)
    try:
        compile_start = time.time()
        if "init" not in programs:
            programs["init"] = jax.jit(trainer.init)
        state = programs["init"](jax.random.PRNGKey(config.run.seed))
        if start is not None:
            state = warm_start.apply(state, start, config.ppo.normalize_observations,
                                     config.ppo.max_std)
        state = trainer.place(state)
        if trainer.mesh is None:  # committed to its device, as a restored state is: one
            state = jax.device_put(state, jax.devices()[0])  # program (and cache entry) for both
        if history is not None:
            state, iteration, skipped = resuming.restore(ckpt, trainer, state, lean)
            resumes = resuming.record(run_dir, config, *history, iteration, skipped, lean)
            rows = cut_log(run_dir, iteration)
            print(f"resumed {run_dir} at iteration {iteration}")
        else:
            iteration, resumes, rows = 0, [], []
            resuming.write_config(run_dir, config, resumes)
        signature = _signature(state)
        if signature not in programs:
            programs[signature] = trainer.train_step.lower(state).compile()
        compiled = programs[signature]
        compile_s = time.time() - compile_start
        # resumes recorded before "fresh_envs" was: as this one (a lean run stays lean)
        fresh = (0, *(r["iteration"] for r in resumes if r.get("fresh_envs", lean)))
        milestones = Milestones(config.ppo.num_envs, rows,
                                settle=-(-env.episode_steps // config.ppo.unroll_length),
                                fresh_envs=fresh)
        wall_offset = resuming.wall_offset(rows)

        def save(done: int, state: Any) -> None:
            ckpt.save(done, lean_state(env, state) if lean else state)
            export(run_dir, state, env, config, per_iter, lineage)

        logger = Logger(run_dir, config.ppo.num_iterations, per_iter, iteration, quiet)
        try:
            out = loop.train(compiled, state, iteration, total=config.ppo.num_iterations,
                             per_call=config.ppo.iterations_per_call,
                             steps_per_iteration=per_iter,
                             checkpoint_every=config.run.checkpoint_every,
                             limit_s=config.run.max_minutes * 60, logger=logger,
                             milestones=milestones, wall_offset=wall_offset, save=save,
                             latest_checkpoint=ckpt.latest_step,
                             checkpoint_dir=ckpt.directory, on_call=on_call)
        finally:
            logger.close()
    finally:
        ckpt.close()
    policy = export(run_dir, out.state, env, config, per_iter, lineage)
    summary = summarize(run_dir=run_dir, iterations=out.iteration, steps_per_iteration=per_iter,
                        wall_offset=wall_offset, train_s=out.train_s, compile_s=compile_s,
                        sps=out.env_steps_per_s, policy=policy, milestones=milestones,
                        final=out.last_row, resumes=resumes, stopped=out.stopped)
    write_summary(run_dir, summary)
    try:
        from jaxloco.running.plots import plot_run
        plot_run(run_dir)
    except Exception as err:  # a plot must never lose a finished run
        print(f"warning: could not plot learning curves: {err}")
    return summary
