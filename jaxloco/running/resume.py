"""What a resume may change, what it did change (kept in config.json), and the restore that
falls back to the newest checkpoint that restores and verifies."""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp

from jaxloco import config as cfglib
from jaxloco.running import checkpoint
from jaxloco.running.metrics import to_host
from jaxloco.running.rundir import write_atomic

RESUMABLE = ("ppo.num_iterations", "run.max_minutes", "run.checkpoint_every",
             "run.keep_checkpoints", "run.devices")
"""The fields a resume may change: the budget, the time limit, checkpointing and the
devices (a run's global batch is the same on any number). Every other field changes the
training state, how it is checkpointed, or what an iteration and env_steps mean."""


def _flat(tree: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(tree, dict):
        out = {}
        for key, value in tree.items():
            out.update(_flat(value, f"{prefix}.{key}" if prefix else str(key)))
        return out
    return {prefix: tree}


def changes(saved: Any, config: Any) -> dict[str, list[Any]]:
    """{dotted field: [saved value, new value]} of every field ``config`` changes."""
    old, new = _flat(cfglib.to_dict(saved)), _flat(cfglib.to_dict(config))
    return {k: [old.get(k), new.get(k)] for k in sorted(set(old) | set(new))
            if old.get(k) != new.get(k)}


def check_changes(saved: Any, config: Any, newest_step: int) -> dict[str, list[Any]]:
    """The changes a resume of ``saved`` into ``config`` makes; ConfigError naming the first
    field a resume may not change, or a budget the checkpoint has already reached."""
    changed = changes(saved, config)
    if "env_name" in changed:
        raise cfglib.ConfigError(f"env_name = {config.env_name!r}: this is a {saved.env_name!r} "
                                 "run, and a resume keeps its env")
    for name, (old, new) in changed.items():
        if name not in RESUMABLE:
            raise cfglib.ConfigError(
                f"{name} cannot change on resume ({old!r} -> {new!r}): it changes the training "
                f"state or what env_steps counts; a resume may change {', '.join(RESUMABLE)}")
    if config.ppo.num_iterations <= newest_step:
        raise cfglib.ConfigError(
            f"ppo.num_iterations = {config.ppo.num_iterations}: the run's latest checkpoint is "
            f"at iteration {newest_step}; set ppo.num_iterations=N with N > {newest_step} "
            "to train further")
    return changed


def write_config(run_dir: Path, config: Any, resumes: list[dict[str, Any]]) -> None:
    """config.json: the config the run trains with now, and the history of its resumes."""
    # Keys in the tree's own order: a reward table's order is its order of summation, so a
    # resumed run that read it back sorted would add its terms up in other float roundings.
    write_atomic(run_dir / "config.json",
                 json.dumps({**cfglib.to_dict(config), "resumes": resumes}, indent=2))


def read_config(run_dir: Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """(config dict, resumes) of a run directory; ConfigError if it holds none."""
    path = Path(run_dir) / "config.json"
    if not path.is_file():
        raise cfglib.ConfigError(f"{run_dir} is not a run directory: no config.json")
    try:
        data = json.loads(path.read_text())
    except ValueError as err:
        raise cfglib.ConfigError(f"{path} is not valid JSON: {err}") from None
    return data, data.pop("resumes", [])


def verify(step: int, state: Any) -> str | None:
    """Why a restored state cannot be resumed, or None: it must hold the iteration its name
    says and a finite learner (networks, optimiser, normalisers, step size)."""
    iteration = int(to_host(state.iteration))
    if iteration != step:
        return f"holds iteration {iteration}, not {step}"
    learner = {"params": state.params, "opt_state": state.opt_state, "lr": state.lr,
               "policy_norm": state.policy_norm, "critic_norm": state.critic_norm}
    for path, leaf in jax.tree_util.tree_flatten_with_path(learner)[0]:
        finite = to_host(jnp.all(jnp.isfinite(leaf)))
        if jnp.issubdtype(leaf.dtype, jnp.floating) and not finite:
            return f"holds non-finite values in {jax.tree_util.keystr(path)}"
    return None


def restore(ckpt: checkpoint.Checkpointer, trainer: Any, state: Any, lean: bool
            ) -> tuple[Any, int, dict[int, str]]:
    """Restore the newest usable checkpoint into ``state``'s layout (a lean checkpoint is
    rebuilt with fresh envs). Returns (state, iteration, {skipped step: reason}); says on
    stderr which checkpoints it skipped and why."""
    target = checkpoint.lean_state(trainer.env, state) if lean else state
    step, restored, skipped = ckpt.restore_newest(target, verify)
    for bad, reason in skipped.items():
        print(f"warning: skipped checkpoint {bad}, which {reason}", file=sys.stderr)
    if lean:
        restored = checkpoint.rebuild_state(trainer, restored)
    return restored, step, skipped


def record(run_dir: Path, config: Any, resumes: list[dict[str, Any]],
           changed: dict[str, list[Any]], step: int, skipped: dict[int, str],
           fresh_envs: bool) -> list[dict]:
    """Add this resume (where it started, what it changed, which checkpoints it skipped,
    whether its envs start afresh: a lean checkpoint holds none) to config.json, which from
    now on holds the changed config. Returns the history."""
    entry = {"iteration": step, "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
             "changed": changed, "fresh_envs": fresh_envs}
    if skipped:
        entry["skipped_checkpoints"] = {str(k): v for k, v in skipped.items()}
    resumes = [*resumes, entry]
    write_config(run_dir, config, resumes)
    return resumes


def wall_offset(rows: list[dict[str, float]]) -> float:
    """Training wall-clock of the kept rows of earlier parts (0 for none)."""
    wall = rows[-1]["wall_s"] if rows else 0.0
    return wall if math.isfinite(wall) else 0.0
