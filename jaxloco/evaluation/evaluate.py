"""Vmapped policy evaluation over a grid of commands, with deterministic actions.

Every env runs one episode with a fixed command (no resampling, no heading controller, no
observation noise unless asked) until it falls or reaches the time limit. Reported per command
and overall: linear and yaw-rate tracking error (while alive), fall rate, mean episode length,
net displacement (start to end) and the per-term reward sums. On terrain, episode i starts on
tile i mod (levels x columns), so every tile gets its share of episodes, and the report adds
success (no fall) and displacement per terrain type and per level.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxloco.deployment.frozen import jax_policy
from jaxloco.deployment.numpy_policy import NumpyPolicy
from jaxloco.evaluation.tiles import (TileSelectionError, column_types,  # noqa: F401
                                      terrain_columns, tile_placement)
from jaxloco.evaluation.report import format_table, summarize  # noqa: F401  (re-exported)

DEFAULT_GRID = {
    "lin_vel_x": (0.0, 0.5, 1.0),
    "lin_vel_y": (0.0,),
    "ang_vel_z": (-0.5, 0.0, 0.5),
}


def grid_for(commands: Any) -> dict[str, tuple[float, ...]]:
    """The evaluation grid of a task's command ranges (a CommandConfig): standing, half and
    full forward speed, both lateral extremes where the task commands lateral velocity, and
    turning at +-0.5 rad/s (within the yaw-rate range). The H1 tasks give DEFAULT_GRID."""
    def axis(*values: float) -> tuple[float, ...]:  # always with 0, sorted, no repeats
        return tuple(sorted({0.0, *values}))

    x_lo, x_hi = commands.lin_vel_x
    w_lo, w_hi = commands.ang_vel_z
    return {"lin_vel_x": axis(x_lo, x_hi / 2, x_hi), "lin_vel_y": axis(*commands.lin_vel_y),
            "ang_vel_z": axis(max(w_lo, -0.5), min(w_hi, 0.5))}


def command_grid(grid: dict[str, tuple[float, ...]] = DEFAULT_GRID) -> np.ndarray:
    """[C, 3] commands: the product of the per-axis values."""
    return np.array(list(itertools.product(grid["lin_vel_x"], grid["lin_vel_y"],
                                           grid["ang_vel_z"])), np.float32)


def trained_config(task: Any, meta: dict[str, Any], name: str) -> Any:
    """Task ``name``'s default config with the terrain, the physics (timestep, joint
    friction, colliding shapes) and the upper-body targets (which joints, their range and
    payloads) that a policy file's ``meta`` records it was trained with (older files: the
    task's defaults); a policy evaluated on another task gets that task's own. A record this
    version cannot read is a ConfigError naming it."""
    from jaxloco import config as cfglib
    from jaxloco.sim.robot import PhysicsConfig
    from jaxloco.sim.terrain import TerrainConfig
    from jaxloco.tasks.velocity import UpperBodyConfig

    config = task.config()
    if meta.get("env") != name:
        return config
    saved = meta.get("terrain")
    if saved and getattr(config, "terrain_enabled", False):
        config = dataclasses.replace(config, terrain=cfglib.from_dict(TerrainConfig, saved))

    def restore(config, field, cls, record, what):
        """``config`` with ``field`` read from the file's ``record``, or a ConfigError."""
        try:
            return dataclasses.replace(config, **{field: cfglib.from_dict(cls, record, field)})
        except (TypeError, ValueError) as err:
            raise cfglib.ConfigError(f"the policy file's {what}: {err}") from None

    physics = meta.get("physics")
    if physics:
        config = restore(config, "physics", PhysicsConfig, physics, "training physics")
    upper = (meta.get("upper_body") or {}).get("config")
    if upper and hasattr(config, "upper_body"):
        config = restore(config, "upper_body", UpperBodyConfig, upper, "upper-body targets")
    return config


def policy_task(meta: dict[str, Any], name: str | None = None) -> tuple[str, Any, Any]:
    """(name, task, config) of the task a policy file is evaluated on: ``name``, by default
    the one its ``meta`` says it trained on, with ``trained_config``'s config. An unknown
    task is a KeyError, a record this version cannot read a ConfigError."""
    from jaxloco.tasks import get_task

    name = name or meta["env"]
    task = get_task(name)
    return name, task, trained_config(task, meta, name)


def eval_env_config(env_config: Any, noise: bool = False) -> Any:
    """The env config with fixed commands and (by default) no observation noise."""
    commands = dataclasses.replace(env_config.commands, heading_command=False,
                                   resample_time=1e9, standing_share=0.0)
    obs_noise = dataclasses.replace(env_config.noise, enabled=noise)
    return dataclasses.replace(env_config, commands=commands, noise=obs_noise)


def evaluate(env: Any, policy: NumpyPolicy, commands: np.ndarray, episodes_per_command: int,
             seed: int = 0, steps: int | None = None, record: int = 0,
             levels: Sequence[int] | None = None,
             terrain_types: Sequence[str] | None = None) -> dict[str, Any]:
    """Run len(commands) * episodes_per_command episodes in one vmapped scan. The env's task
    sets each episode's command (``env.with_command``).

    record: keep the qpos trajectory of the first episode of the first ``record`` commands
    (report["qpos"]: list of [T, nq] arrays, cut where the episode ended).
    levels, terrain_types: on a terrain, the difficulty levels and the sub-terrain types
    (names of ``jaxloco.sim.terrain.TYPES``) to place episodes on (default: all). A selection the
    env cannot honour raises TileSelectionError before anything is compiled.
    """
    act = jax_policy(policy)
    steps = steps or env.episode_steps
    cmd = jnp.asarray(np.repeat(commands, episodes_per_command, axis=0))
    n = cmd.shape[0]

    terrain = getattr(env, "terrain", None)
    if terrain is None and (levels is not None or terrain_types is not None):
        raise TileSelectionError("terrain levels and types need an env with terrain; this "
                                 "one is flat")
    if terrain is not None:
        tiles_level, columns = tile_placement(n, env.config.terrain.num_levels,
                                              env.config.terrain.num_cols, levels,
                                              terrain_columns(terrain, terrain_types))
        reset = lambda keys: jax.vmap(env.reset_on_tile)(keys, jnp.asarray(tiles_level),
                                                         jnp.asarray(columns))
    else:
        reset = jax.vmap(env.reset)

    @jax.jit
    def run(rng):
        state = jax.vmap(env.with_command)(reset(jax.random.split(rng, n)), cmd)
        start = state.pipeline_state.qpos[:, :2]
        zeros = jnp.zeros(n)
        acc = {"alive": jnp.ones(n), "steps": zeros, "fell": zeros, "lin_err": zeros,
               "ang_err": zeros, "terms": {k: zeros for k in state.metrics
                                           if k.startswith("reward/")}}

        def body(carry, _):
            s, a = carry
            nxt = jax.vmap(env.step)(s, act(s.obs["state"]))
            alive = a["alive"]
            a = {
                "alive": alive * (1.0 - nxt.done),
                "steps": a["steps"] + alive,
                "fell": a["fell"] + alive * nxt.info["termination"],
                "lin_err": a["lin_err"] + alive * nxt.metrics["lin_vel_error"],
                "ang_err": a["ang_err"] + alive * nxt.metrics["ang_vel_error"],
                "terms": {k: v + alive * nxt.metrics[k] for k, v in a["terms"].items()},
            }
            # A finished env is frozen: keep stepping the old state, its numbers masked.
            s = jax.tree.map(lambda x, y: jnp.where(
                (alive > 0).reshape((-1,) + (1,) * (x.ndim - 1)), x, y), nxt, s)
            return (s, a), s.pipeline_state.qpos[recorded]

        (state, acc), traj = jax.lax.scan(body, (state, acc), None, length=steps)
        acc["distance"] = jnp.linalg.norm(state.pipeline_state.qpos[:, :2] - start, axis=-1)
        return acc, traj

    recorded = jnp.arange(min(record, len(commands))) * episodes_per_command
    acc, traj = jax.tree.map(np.asarray, run(jax.random.PRNGKey(seed)))
    tiles = None
    if terrain is not None:
        tiles = {"level": tiles_level, "type": column_types(terrain)[columns]}
    report = summarize(acc, commands, episodes_per_command, env.dt, tiles)
    if record:
        report["qpos"] = [traj[: int(acc["steps"][i]), k] for k, i in enumerate(recorded)]
    return report
