"""The training loop: call the compiled step, log each iteration, stop on non-finite
metrics, and checkpoint on the run's cadence, at the end, when out of time and on SIGTERM."""

from __future__ import annotations

import contextlib
import dataclasses
import math
import signal
import threading
import time
from pathlib import Path
from typing import Any, Callable, Iterator

import jax

from jaxloco.running.metrics import Logger, host_metrics
from jaxloco.running.summary import Milestones


class TrainingDiverged(RuntimeError):
    """NaN or inf in the training metrics; the last good checkpoint (if any) is kept."""


def diverged(iteration: int, bad: list[str], latest: int | None, directory: Path,
             checkpoint_every: int) -> TrainingDiverged:
    """The error of a run stopped by non-finite metrics, true about what is left to resume."""
    if latest is None:
        kept = (f"no checkpoint was written before it (the first was due after iteration "
                f"{checkpoint_every}), so there is nothing to resume")
    else:
        kept = f"the last good checkpoint (iteration {latest}) is kept in {directory}"
    return TrainingDiverged(f"non-finite training metrics at iteration {iteration}: {bad[:5]}; "
                            f"{kept}. Try a lower ppo.learning_rate or "
                            "JAX_DEFAULT_MATMUL_PRECISION=highest.")


@dataclasses.dataclass
class Outcome:
    state: Any
    iteration: int
    last_row: dict[str, float]
    """Latest value of every metric (episode statistics: from the latest iteration with any)."""
    env_steps_per_s: float
    train_s: float
    stopped: str = ""
    """Why the loop ended before ``total``: "run.max_minutes" or "SIGTERM"; "" if it did not."""


@contextlib.contextmanager
def sigterm_requests() -> Iterator[list[float]]:
    """While the loop runs, SIGTERM (a scheduler's preemption notice, ``timeout``) appends its
    time to the yielded list instead of ending the process, and the loop stops after the
    training call under way as at its time limit: a checkpoint, the export, summary.json.
    Further SIGTERMs change nothing (``timeout`` sends two, to the process and to its group);
    SIGKILL is the hard stop. Python runs the handler only between device calls. Left as it
    is in a multi-host run (its hosts would have to agree on the iteration to stop at), off
    the main thread, and where SIGTERM is ignored or handled outside Python."""
    requests: list[float] = []
    previous = signal.getsignal(signal.SIGTERM)
    if (jax.process_count() > 1 or threading.current_thread() is not threading.main_thread()
            or previous is None or previous == signal.SIG_IGN):
        yield requests
        return
    signal.signal(signal.SIGTERM, lambda signum, frame: requests.append(time.time()))
    try:
        yield requests
    finally:
        signal.signal(signal.SIGTERM, previous)


def train(step: Callable[[Any], tuple[Any, dict]], state: Any, iteration: int, *,
          total: int, per_call: int, steps_per_iteration: int, checkpoint_every: int,
          limit_s: float, logger: Logger, milestones: Milestones, wall_offset: float,
          save: Callable[[int, Any], None], latest_checkpoint: Callable[[], int | None],
          checkpoint_dir: Path,
          on_call: Callable[[int, dict[str, float]], None] | None = None) -> Outcome:
    """Run ``step`` (``per_call`` iterations per call) from ``iteration`` to ``total``.

    ``save(iteration, state)`` writes a checkpoint: every ``checkpoint_every`` iterations
    (rounded up to whole calls), at the end, when ``limit_s`` seconds (0: no limit) of
    training are spent, and after a SIGTERM (``sigterm_requests``). Wall-clock in the log
    continues from ``wall_offset``.
    """
    with sigterm_requests() as terms:
        start = time.time()
        last_ckpt, sps, last_row = iteration, 0.0, {}
        while iteration < total:
            t0 = time.time()
            state, metrics = step(state)
            rows = host_metrics(metrics)
            sps = per_call * steps_per_iteration / (time.time() - t0)
            for row in rows:
                iteration += 1
                bad = [k for k, v in row.items() if not math.isfinite(v)]
                if bad:
                    raise diverged(iteration, bad, latest_checkpoint(), checkpoint_dir,
                                   checkpoint_every)
                row["perf/env_steps_per_s"] = sps
                wall = wall_offset + time.time() - start
                logger.log(iteration, row, wall)
                milestones.update(row, wall, iteration * steps_per_iteration, iteration)
                last_row = {**last_row, **row}
            logger.progress(iteration, last_row, sps)
            if on_call is not None:
                on_call(iteration, last_row)
            # one reading of the stop requests per call, so that a stop always follows a save
            stop = bool(terms) or (bool(limit_s) and time.time() - start > limit_s)
            if iteration - last_ckpt >= checkpoint_every or iteration >= total or stop:
                save(iteration, state)
                last_ckpt = iteration
            if stop:
                break
    stopped = "" if iteration >= total else "SIGTERM" if terms else "run.max_minutes"
    return Outcome(state, iteration, last_row, sps, time.time() - start, stopped)
