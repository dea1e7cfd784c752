"""Vmapped evaluation of a multi-phase loco-manipulation task (``jaxloco.tasks.manipulation``:
carry a box, push a cart).

Every env runs one episode at a curriculum stage (default the last: the full randomisation
range), with deterministic actions and no observation noise, until it succeeds, fails or
times out.
Reported overall and per bin of the task's ``BIN`` quantity (box or cart mass): success rate,
time to success, each of the task's ``FAILURES`` (a drop, a fall, walking into a table or the
cart...; an episode counts under the first that applies), time-outs, and how far the
episodes got (the share that reached each phase).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxloco.deployment.numpy_policy import NumpyPolicy
from jaxloco.deployment.frozen import jax_policy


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
    stage = env.checked_stage(stage)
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
        failures = jax.vmap(env.failures)(q, info)
        out = {"steps": acc["steps"], "terminated": acc["terminated"],
               "succeeded": info.succeeded, "max_phase": info.max_phase,
               "success_time": info.success_time, "bin": getattr(info, env.BIN[0]),
               "held": getattr(info, "held", jnp.zeros(n, bool)),
               "progress": getattr(info, "progress", -jnp.ones(n)),
               **{f"failed/{k}": v for k, v in failures.items()},
               "mocap_pos": data.mocap_pos[recorded], "mocap_quat": data.mocap_quat[recorded]}
        return out, traj

    out, traj = jax.tree.map(np.asarray, run(jax.random.PRNGKey(seed)))
    report = summarize(out, env.dt, env.PHASE_NAMES, env.FAILURES, env.BIN[1:])
    report["stage"] = stage
    if record:
        report["qpos"] = [traj[: max(int(out["steps"][i]), 1), i] for i in range(len(recorded))]
        report["mocap"] = [(out["mocap_pos"][i], out["mocap_quat"][i])
                           for i in range(len(recorded))]
    return report


def summarize(out: dict[str, np.ndarray], dt: float, phase_names: tuple[str, ...],
              failures: tuple[str, ...], binning: tuple[str, tuple[float, ...]]
              ) -> dict[str, Any]:
    """Overall and per-bin outcomes from per-episode arrays (numpy only): ``failed/NAME``
    for each of ``failures`` (an episode counts under the first that applies, and not at
    all when it succeeded), ``bin`` the quantity binned by ``binning`` (label, edges)."""
    succeeded = out["succeeded"].astype(bool)
    counted = succeeded.copy()
    failed = {}
    for name in failures:
        failed[name] = out[f"failed/{name}"].astype(bool) & ~counted
        counted |= failed[name]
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
            **{f"{name}_rate": float(failed[name][sel].mean()) for name in failures},
            "timeout_rate": float((~ended[sel]).mean()),
            "episode_length_s": float(out["steps"][sel].mean() * dt),
            "reached": {name: float((out["max_phase"][sel] >= p).mean())
                        for p, name in enumerate(phase_names)},
        }

    label, edges = binning
    value, bins = out["bin"], []
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (value >= lo) & ((value < hi) | (hi == edges[-1]))
        bins.append({"range": [lo, hi], **block(sel)})
    report = {"overall": block(np.ones_like(succeeded)), "bin": label, "per_bin": bins,
              "failures": list(failures)}
    held = out.get("held", np.zeros_like(succeeded)).astype(bool)
    if held.any():  # a stage with starts in hand (the carry task's): both kinds apart
        report["held_start"], report["table_start"] = block(held), block(~held)
        # and the held starts by how far along the carry they began (0: at the pick table)
        progress = out.get("progress", np.zeros_like(succeeded, dtype=float))
        report["held_by_progress"] = [
            {"range": [lo, hi], **block(held & (progress >= lo) & ((progress < hi) | (hi == 1)))}
            for lo, hi in PROGRESS_THIRDS]
    return report


PROGRESS_THIRDS = ((0.0, 1 / 3), (1 / 3, 2 / 3), (2 / 3, 1.0))


def format_table(report: dict[str, Any]) -> str:
    failures = report["failures"]
    names = [f[:10] for f in failures]
    head = (f"{report['bin']:>14} | {'episodes':>8} {'success':>8} {'t succ s':>8} "
            + " ".join(f"{n:>10}" for n in names) + f" {'t-outs':>8}")
    lines = [head, "-" * len(head)]
    rows = [(f"{r['range'][0]:.2f}-{r['range'][1]:.2f}", r) for r in report["per_bin"]]
    starts = [(k.replace("_", " "), report[k]) for k in ("table_start", "held_start")
              if k in report]
    thirds = [(f"held {r['range'][0]:.2f}-{r['range'][1]:.2f}", r)
              for r in report.get("held_by_progress", [])]
    for label, r in rows + [("all", report["overall"])] + starts + thirds:
        if not r["episodes"]:
            lines.append(f"{label:>14} | {0:8d}")
            continue
        t = r["time_to_success_s"]
        lines.append(f"{label:>14} | {r['episodes']:8d} {r['success_rate']:8.1%} "
                     f"{(f'{t:.1f}' if t is not None else '-'):>8} "
                     + " ".join(f"{r[f + '_rate']:10.1%}" for f in failures)
                     + f" {r['timeout_rate']:8.1%}")
    for label, r in [("", report["overall"])] + [(f" ({k}s)", r) for k, r in starts]:
        reached = r.get("reached", {})
        if reached:
            lines += ([""] if not label else []) + [
                f"phase reached{label}: " + ", ".join(f"{k} {v:.0%}" for k, v in reached.items())]
    return "\n".join(lines)
