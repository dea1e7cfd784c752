"""Evaluation report: per-command and overall metrics from per-episode sums (numpy only,
shared by the MJX evaluation and the native MuJoCo sim-to-sim run)."""

from __future__ import annotations

from typing import Any

import numpy as np


def summarize(acc: dict[str, Any], commands: np.ndarray, per: int, dt: float,
              tiles: dict[str, np.ndarray] | None = None) -> dict[str, Any]:
    """Per-command and overall metrics from the per-episode accumulators.

    tiles: per episode its terrain "level" (int) and "type" (name), when on terrain; adds
    per-type and per-level episodes, success (did not fall) and distance.

    distance_m (column "disp m") is the net horizontal displacement from the episode's start
    to its end, not the path length: under a turning command it is shorter than the path.
    """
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
    report = {"overall": block(np.ones_like(index, bool)), "per_command": rows}
    if tiles is not None:
        def outcome(sel: np.ndarray) -> dict[str, float]:
            return {"episodes": int(sel.sum()),
                    "success_rate": float(1.0 - np.mean(acc["fell"][sel])),
                    "distance_m": float(np.mean(acc["distance"][sel]))}

        report["per_terrain_type"] = {str(t): outcome(tiles["type"] == t)
                                      for t in dict.fromkeys(tiles["type"].tolist())}
        report["per_level"] = [dict(level=int(lv), **outcome(tiles["level"] == lv))
                               for lv in np.unique(tiles["level"])]
    return report


def format_table(report: dict[str, Any]) -> str:
    head = (f"{'v_x':>5} {'v_y':>5} {'w_z':>5} | {'lin err':>7} {'yaw err':>7} {'falls':>6} "
            f"{'len s':>6} {'disp m':>7}")
    lines = [head, "-" * len(head)]
    for r in report["per_command"] + [dict(report["overall"], command=None)]:
        c = r["command"]
        label = f"{c[0]:5.2f} {c[1]:5.2f} {c[2]:5.2f}" if c else f"{'all':>17}"
        lines.append(f"{label} | {r['lin_vel_error']:7.3f} {r['ang_vel_error']:7.3f} "
                     f"{r['fall_rate']:6.1%} {r['episode_length_s']:6.1f} {r['distance_m']:7.2f}")
    if "per_terrain_type" in report:
        lines += ["", f"{'terrain':>24} | {'episodes':>8} {'success':>8} {'disp m':>7}"]
        rows = [(name.replace("_", " "), r) for name, r in report["per_terrain_type"].items()]
        rows += [(f"level {r['level']}", r) for r in report["per_level"]]
        for label, r in rows:
            lines.append(f"{label:>24} | {r['episodes']:8d} {r['success_rate']:8.1%} "
                         f"{r['distance_m']:7.2f}")
    return "\n".join(lines)
