"""A run's metrics: device arrays to rows, the metrics.jsonl log (cut back to the checkpoint a
resume starts from), TensorBoard, and the one-line progress bar."""

from __future__ import annotations

import gzip
import json
import sys
from pathlib import Path

import jax
import numpy as np

from jaxloco.running.rundir import write_atomic


def to_host(x: jax.Array) -> np.ndarray:
    """Numpy copy of a replicated array, also when the mesh spans several processes."""
    if isinstance(x, jax.Array) and not x.is_fully_addressable:
        return np.asarray(x.addressable_data(0))
    return np.asarray(x)


def host_metrics(metrics: dict[str, jax.Array]) -> list[dict[str, float]]:
    """Stacked [K] metrics of one call -> K rows of floats."""
    arrays = {k: to_host(v) for k, v in metrics.items()}
    k = len(next(iter(arrays.values())))
    rows = [{name: float(a[i]) for name, a in arrays.items()} for i in range(k)]
    for row in rows:
        if row.get("episode/count", 1) == 0:  # no episode ended: no episode statistics
            for name in [n for n in row if n.startswith("episode/") and n != "episode/count"]:
                del row[name]
    return rows


def log_path(run_dir: Path) -> Path:
    """A run's metrics.jsonl, or its gzip-compressed copy where only that is there (a
    ``results/`` folder keeps ``metrics.jsonl.gz``)."""
    path = Path(run_dir) / "metrics.jsonl"
    packed = path.with_name(path.name + ".gz")
    return packed if not path.is_file() and packed.is_file() else path


def read_rows(path: Path) -> list[dict[str, float]]:
    """The rows of a metrics.jsonl (or .jsonl.gz); a last line cut short by a kill is dropped."""
    if not path.is_file():
        return []
    text = (gzip.decompress(path.read_bytes()).decode() if path.suffix == ".gz"
            else path.read_text())
    rows = []
    for line in text.splitlines():
        try:
            rows.append(json.loads(line))
        except ValueError:
            continue
    return rows


def cut_log(run_dir: Path, iteration: int) -> list[dict[str, float]]:
    """Keep the rows up to ``iteration`` (the checkpoint a resume starts from): the ones
    after it are trained again. Returns the kept rows."""
    path = run_dir / "metrics.jsonl"
    rows = [r for r in read_rows(path) if r.get("iteration", 0) <= iteration]
    write_atomic(path, "".join(json.dumps(r) + "\n" for r in rows))
    return rows


class Logger:
    """JSONL + TensorBoard + a one-line progress bar with env steps/s and ETA.

    start_iteration: the iteration training continues from; TensorBoard drops its events
    after that step (purge_step), so a resumed run's curves do not overlap the old ones."""

    def __init__(self, run_dir: Path, total_iterations: int, steps_per_iteration: int,
                 start_iteration: int = 0, quiet: bool = False):
        self.jsonl = open(run_dir / "metrics.jsonl", "a")
        try:
            from tensorboardX import SummaryWriter
            purge = start_iteration * steps_per_iteration + 1 if start_iteration else None
            self.tb = SummaryWriter(str(run_dir / "tb"), purge_step=purge)
        except ImportError:  # logging to TensorBoard is optional
            self.tb = None
        self.total, self.per_iter, self.quiet = total_iterations, steps_per_iteration, quiet

    def log(self, iteration: int, metrics: dict[str, float], wall: float) -> None:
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
