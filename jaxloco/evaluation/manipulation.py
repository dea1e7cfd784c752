"""Vmapped evaluation of a multi-phase loco-manipulation task (``jaxloco.tasks.carry``).

Every env runs one episode at the last curriculum stage (the full randomisation range), with
deterministic actions and no observation noise, until it succeeds, fails or times out.
Reported overall and per box-mass bin: success rate, time to success, drops, falls (base
height, tilt, torso contact), walks into a table, time-outs, and how far the episodes got
(the share that reached each phase).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxloco.deployment.numpy_policy import NumpyPolicy
from jaxloco.evaluation.evaluate import jax_policy

MASS_BINS = (1.0, 2.75, 4.5, 6.25, 8.0)


def eval_config(config: Any, noise: bool = False) -> Any:
    """The task config with (by default) no observation noise."""
    return dataclasses.replace(config, noise=dataclasses.replace(config.noise, enabled=noise))


def evaluate_episodes(env: Any, policy: NumpyPolicy, episodes: int, seed: int = 0,
                      steps: int | None = None, record: int = 0,
                      stage: int | None = None) -> dict[str, Any]:
    """Run ``episodes`` episodes in one vmapped scan at curriculum ``stage`` (default: the
    last). record: keep the qpos (and fixture poses) of the first ``record`` episodes."""
    act = jax_policy(policy)
    steps = steps or env.episode_steps
    last = env.config.stages.num_stages - 1
    stage = last if stage is None else stage
    if not 0 <= stage <= last:
        raise ValueError(f"stage {stage} is outside 0..{last}")
    n = episodes
    recorded = jnp.arange(min(record, n))

    @jax.jit
    def run(rng):
        state = jax.vmap(lambda key: env.reset_at_stage(key, stage))(jax.random.split(rng, n))
        zeros = jnp.zeros(n)
        acc = {"alive": jnp.ones(n), "steps": zeros, "terminated": zeros}

        def body(carry, _):
            s, a = carry
            nxt = jax.vmap(env.step)(s, act(s.obs["state"]))
            alive = a["alive"]
            a = {"alive": alive * (1.0 - nxt.done), "steps": a["steps"] + alive,
                 "terminated": a["terminated"] + alive * nxt.info["termination"]}
            s = jax.tree.map(lambda x, y: jnp.where(
                (alive > 0).reshape((-1,) + (1,) * (x.ndim - 1)), x, y), nxt, s)
            return (s, a), s.pipeline_state.qpos[recorded]

        (state, acc), traj = jax.lax.scan(body, (state, acc), None, length=steps)
        data, info = state.pipeline_state, state.info["task"]
        q = jax.vmap(env._quantities)(data)
        fell = jax.vmap(lambda qq, ii: env._fell(qq, ii))(q, info)
        into_table = jax.vmap(env._in_table)(q, info)
        out = {"steps": acc["steps"], "terminated": acc["terminated"],
               "succeeded": info.succeeded, "dropped": info.dropped, "fell": fell,
               "into_table": into_table, "max_phase": info.max_phase,
               "success_time": info.success_time, "box_mass": info.box_mass,
               "mocap_pos": data.mocap_pos[recorded], "mocap_quat": data.mocap_quat[recorded]}
        return out, traj

    out, traj = jax.tree.map(np.asarray, run(jax.random.PRNGKey(seed)))
    report = summarize(out, env.dt, len(env.PHASE_NAMES), env.PHASE_NAMES)
    report["stage"] = stage
    if record:
        report["qpos"] = [traj[: max(int(out["steps"][i]), 1), i] for i in range(len(recorded))]
        report["mocap"] = [(out["mocap_pos"][i], out["mocap_quat"][i])
                           for i in range(len(recorded))]
    return report


def summarize(out: dict[str, np.ndarray], dt: float, num_phases: int,
              phase_names: tuple[str, ...]) -> dict[str, Any]:
    """Overall and per-mass-bin outcomes from per-episode arrays (numpy only)."""
    succeeded = out["succeeded"].astype(bool)
    dropped = out["dropped"].astype(bool) & ~succeeded
    fell = out["fell"].astype(bool) & ~succeeded & ~dropped
    table = out["into_table"].astype(bool) & ~succeeded & ~dropped & ~fell
    ended = out["terminated"] > 0

    def block(sel: np.ndarray) -> dict[str, Any]:
        k = int(sel.sum())
        if k == 0:
            return {"episodes": 0}
        ok = succeeded[sel]
        return {
            "episodes": k,
            "success_rate": float(ok.mean()),
            "time_to_success_s": (float(out["success_time"][sel][ok].mean()) if ok.any()
                                  else None),
            "drop_rate": float(dropped[sel].mean()),
            "fall_rate": float(fell[sel].mean()),
            "into_table_rate": float(table[sel].mean()),
            "timeout_rate": float((~ended[sel]).mean()),
            "episode_length_s": float(out["steps"][sel].mean() * dt),
            "reached": {name: float((out["max_phase"][sel] >= p).mean())
                        for p, name in enumerate(phase_names[:num_phases])},
        }

    mass = out["box_mass"]
    bins = []
    for lo, hi in zip(MASS_BINS[:-1], MASS_BINS[1:]):
        sel = (mass >= lo) & ((mass < hi) | (hi == MASS_BINS[-1]))
        bins.append({"mass_kg": [lo, hi], **block(sel)})
    return {"overall": block(np.ones_like(succeeded)), "per_mass": bins}


def format_table(report: dict[str, Any]) -> str:
    head = (f"{'box kg':>11} | {'episodes':>8} {'success':>8} {'t succ s':>8} {'drops':>6} "
            f"{'falls':>6} {'table':>6} {'t-outs':>6}")
    lines = [head, "-" * len(head)]
    rows = [(f"{r['mass_kg'][0]:.2f}-{r['mass_kg'][1]:.2f}", r) for r in report["per_mass"]]
    for label, r in rows + [("all", report["overall"])]:
        if not r["episodes"]:
            lines.append(f"{label:>11} | {0:8d}")
            continue
        t = r["time_to_success_s"]
        lines.append(f"{label:>11} | {r['episodes']:8d} {r['success_rate']:8.1%} "
                     f"{(f'{t:.1f}' if t is not None else '-'):>8} {r['drop_rate']:6.1%} "
                     f"{r['fall_rate']:6.1%} {r['into_table_rate']:6.1%} "
                     f"{r['timeout_rate']:6.1%}")
    reached = report["overall"].get("reached", {})
    if reached:
        lines += ["", "phase reached: " + ", ".join(f"{k} {v:.0%}" for k, v in reached.items())]
    return "\n".join(lines)
