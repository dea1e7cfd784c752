"""Milestones and summary.json, over every part of a run (a resumed run included)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Callable

from jaxloco.running.rundir import write_atomic

Row = dict[str, float]

MILESTONES: dict[str, tuple[Callable[[Row], bool], bool]] = {
    # name: (test of one iteration's metrics, whether it is an episode statistic)
    "fall_rate<=0.02": (lambda r: r["episode/fall_rate"] <= 0.02, True),
    "lin_vel_error<0.2": (lambda r: r.get("rollout/lin_vel_error", 1e9) < 0.2, False),
    # loco-manipulation: the share of the episodes ended at the last curriculum stage that
    # succeeded (checked only in iterations where enough episodes ended, at any stage)
    "success_final>=0.5": (lambda r: r.get("rollout/episode_success_final", 0) >= 0.5, True),
    "success_final>=0.8": (lambda r: r.get("rollout/episode_success_final", 0) >= 0.8, True),
}


def min_episodes(num_envs: int) -> int:
    """Episodes that must end in one iteration before its episode statistics can reach a
    milestone: a fall rate of two time-outs says nothing about a policy."""
    return max(10, math.ceil(0.01 * num_envs))


class Milestones:
    """The first training wall-clock (s), env step and iteration at which each milestone
    holds, with the episodes that ended in that iteration.

    Episode statistics are not read for ``settle`` iterations after each iteration in
    ``fresh_envs`` (the run's start, and every resume that starts its envs afresh): the
    episodes that end then began at the reset, at a random step of their length
    (``desynchronize``), and are mostly time-outs of a fraction of an episode, so a fall rate
    of 0 in them says nothing about the policy."""

    def __init__(self, num_envs: int, rows: list[Row] = (), settle: int = 0,
                 fresh_envs: tuple[int, ...] = (0,)):
        self.min_episodes = min_episodes(num_envs)
        self.settle = settle
        self.fresh_envs = list(fresh_envs)
        self.reached: dict[str, float] = {}
        for row in rows:  # the earlier part of a resumed run
            self.update(row, row["wall_s"], row["env_steps"], row["iteration"])

    def settled(self, iteration: int) -> bool:
        """Whether the episodes ending in ``iteration`` all began after the last env reset."""
        return not any(r < iteration <= r + self.settle for r in self.fresh_envs)

    def update(self, row: Row, wall: float, env_steps: int, iteration: int) -> None:
        episodes = row.get("episode/count", 0)
        settled = self.settled(iteration)
        for name, (test, episodic) in MILESTONES.items():
            if name in self.reached or (episodic and (episodes < self.min_episodes
                                                      or not settled)):
                continue
            if test(row):
                self.reached.update({name: wall, f"{name}:env_steps": env_steps,
                                     f"{name}:iteration": iteration,
                                     f"{name}:episodes": episodes})


def write_summary(run_dir: Path, data: dict[str, Any]) -> None:
    write_atomic(run_dir / "summary.json", json.dumps(data, indent=2, sort_keys=True))


def summarize(*, run_dir: Path, iterations: int, steps_per_iteration: int,
              wall_offset: float, train_s: float, compile_s: float, sps: float, policy: Path,
              milestones: Milestones, final: Row, resumes: list[dict[str, Any]],
              stopped: str = "") -> dict[str, Any]:
    """summary.json's content. train_s is the training wall-clock of every part (the
    iterations a resume trained again counted once); ``this_part`` is this process's own;
    ``stopped`` why this part ended before the iteration budget ("run.max_minutes",
    "SIGTERM"), "" if it did not."""
    return {"run_dir": str(run_dir), "iterations": iterations,
            "env_steps": iterations * steps_per_iteration, "train_s": wall_offset + train_s,
            "compile_s": compile_s, "env_steps_per_s": sps, "policy": str(policy),
            "milestones": milestones.reached,
            "milestone_min_episodes": milestones.min_episodes,
            "resumed_at": [r["iteration"] for r in resumes],
            "this_part": {"train_s": train_s, "compile_s": compile_s, "stopped": stopped},
            "final": final}
