"""Vmapped policy evaluation over a grid of commands, with deterministic actions.

Every env runs one episode with a fixed command (no resampling, no heading controller, no
observation noise unless asked) until it falls or reaches the time limit. Reported per
command and overall: linear and yaw-rate tracking error (while alive), fall rate, mean
episode length, distance walked and the per-term reward sums.
"""

from __future__ import annotations

import dataclasses
import itertools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxloco.numpy_policy import NumpyPolicy

DEFAULT_GRID = {
    "lin_vel_x": (0.0, 0.5, 1.0),
    "lin_vel_y": (0.0,),
    "ang_vel_z": (-0.5, 0.0, 0.5),
}


def command_grid(grid: dict[str, tuple[float, ...]] = DEFAULT_GRID) -> np.ndarray:
    """[C, 3] commands: the product of the per-axis values."""
    return np.array(list(itertools.product(grid["lin_vel_x"], grid["lin_vel_y"],
                                           grid["ang_vel_z"])), np.float32)


def eval_env_config(env_config: Any, noise: bool = False) -> Any:
    """The env config with fixed commands and (by default) no observation noise."""
    commands = dataclasses.replace(env_config.commands, heading_command=False,
                                   resample_time=1e9, standing_share=0.0)
    obs_noise = dataclasses.replace(env_config.noise, enabled=noise)
    return dataclasses.replace(env_config, commands=commands, noise=obs_noise)


def jax_policy(policy: NumpyPolicy):
    """The numpy policy's exact function, in JAX, for the vmapped rollout."""
    weights = [(jnp.asarray(w), jnp.asarray(b)) for w, b in policy.weights]
    mean, std, clip = jnp.asarray(policy.obs_mean), jnp.asarray(policy.obs_std), policy.obs_clip

    def act(obs: jax.Array) -> jax.Array:
        x = jnp.clip((obs - mean) / std, -clip, clip)
        for i, (w, b) in enumerate(weights):
            x = x @ w + b
            if i < len(weights) - 1:
                x = jax.nn.elu(x)
        return x

    return act


def evaluate(env: Any, policy: NumpyPolicy, commands: np.ndarray, episodes_per_command: int,
             seed: int = 0, steps: int | None = None) -> dict[str, Any]:
    """Run len(commands) * episodes_per_command episodes in one vmapped scan."""
    act = jax_policy(policy)
    steps = steps or env.episode_steps
    cmd = jnp.asarray(np.repeat(commands, episodes_per_command, axis=0))
    n = cmd.shape[0]

    @jax.jit
    def run(rng):
        state = jax.vmap(env.reset)(jax.random.split(rng, n))
        info = state.info["loco"].replace(command=cmd)
        obs = state.obs["state"].at[:, 9:12].set(cmd)  # the command slot of the observation
        state = state.replace(info={**state.info, "loco": info}, obs={**state.obs, "state": obs})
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
            return (s, a), None

        (state, acc), _ = jax.lax.scan(body, (state, acc), None, length=steps)
        acc["distance"] = jnp.linalg.norm(state.pipeline_state.qpos[:, :2] - start, axis=-1)
        return acc

    acc = jax.tree.map(np.asarray, run(jax.random.PRNGKey(seed)))
    return summarize(acc, commands, episodes_per_command, env.dt)


def summarize(acc: dict[str, Any], commands: np.ndarray, per: int, dt: float) -> dict[str, Any]:
    """Per-command and overall metrics from the per-episode accumulators."""
    steps = np.maximum(acc["steps"], 1)

    def block(sel: np.ndarray) -> dict[str, float]:
        return {
            "episodes": int(sel.sum()),
            "lin_vel_error": float(np.sum(acc["lin_err"][sel]) / np.sum(steps[sel])),
            "ang_vel_error": float(np.sum(acc["ang_err"][sel]) / np.sum(steps[sel])),
            "fall_rate": float(np.mean(acc["fell"][sel])),
            "episode_length_s": float(np.mean(acc["steps"][sel]) * dt),
            "distance_m": float(np.mean(acc["distance"][sel])),
            **{f"sum/{k.removeprefix('reward/')}": float(np.mean(v[sel]))
               for k, v in acc["terms"].items()},
        }

    index = np.repeat(np.arange(len(commands)), per)
    rows = []
    for c, command in enumerate(commands):
        rows.append({"command": [float(x) for x in command], **block(index == c)})
    return {"overall": block(np.ones_like(index, bool)), "per_command": rows}


def format_table(report: dict[str, Any]) -> str:
    head = (f"{'v_x':>5} {'v_y':>5} {'w_z':>5} | {'lin err':>7} {'yaw err':>7} {'falls':>6} "
            f"{'len s':>6} {'dist m':>7}")
    lines = [head, "-" * len(head)]
    for r in report["per_command"] + [dict(report["overall"], command=None)]:
        c = r["command"]
        label = f"{c[0]:5.2f} {c[1]:5.2f} {c[2]:5.2f}" if c else f"{'all':>17}"
        lines.append(f"{label} | {r['lin_vel_error']:7.3f} {r['ang_vel_error']:7.3f} "
                     f"{r['fall_rate']:6.1%} {r['episode_length_s']:6.1f} {r['distance_m']:7.2f}")
    return "\n".join(lines)
