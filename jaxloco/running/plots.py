"""Learning-curve PNGs from a run's metrics.jsonl (or a results folder's metrics.jsonl.gz)."""

from __future__ import annotations

from pathlib import Path

PANELS = (
    ("episode/return", "episode return"),
    ("episode/length_s", "episode length (s)"),
    ("episode/fall_rate", "fall rate"),
    ("rollout/lin_vel_error", "lin. velocity error (m/s)"),
    ("rollout/ang_vel_error", "yaw-rate error (rad/s)"),
    ("perf/env_steps_per_s", "env steps/s"),
)


def plot_run(run_dir: str | Path, out: str | Path | None = None) -> Path:
    """Write ``curves.png`` (return, length, falls, tracking errors, speed, reward terms)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxloco.running.metrics import log_path, read_rows

    run_dir = Path(run_dir)
    path = log_path(run_dir)
    rows = read_rows(path)
    if not rows:
        raise ValueError(f"{path} is empty or missing")
    terms = sorted({k for r in rows for k in r if k.startswith("episode/reward/")})
    fig, axes = plt.subplots(3, 3, figsize=(14, 10))
    def series(key, x="env_steps", scale=1e-6):
        # Episode statistics exist only for iterations in which an episode ended (older
        # logs wrote zeros there: skip those rows too).
        kept = [r for r in rows if key in r and (not key.startswith("episode/")
                                                 or r.get("episode/count", 1) > 0)]
        return [r[x] * scale for r in kept], [r[key] for r in kept]

    for ax, (key, title) in zip(axes.flat, PANELS):
        ax.plot(*series(key))
        ax.set_title(title)
        ax.set_xlabel("env steps (M)")
    for ax in axes.flat[len(PANELS):len(PANELS) + 1]:
        for key in terms:
            ax.plot(*series(key), label=key.removeprefix("episode/reward/"))
        ax.set_title("per-episode reward terms")
        ax.legend(fontsize=6)
    if any("rollout/terrain_level" in r for r in rows):
        axes.flat[-2].plot(*series("rollout/terrain_level"))
        axes.flat[-2].set_title("mean terrain level")
    else:
        axes.flat[-2].axis("off")
    axes.flat[-1].plot(*series("episode/return", "wall_s", 1 / 60))
    axes.flat[-1].set_title("return vs wall-clock")
    axes.flat[-1].set_xlabel("minutes")
    fig.tight_layout()
    out = Path(out) if out else run_dir / "curves.png"
    fig.savefig(out, dpi=80)
    plt.close(fig)
    return out


def main(argv: list[str] | None = None) -> int:
    """python -m jaxloco.running.plots RUN_DIR [OUT.png]"""
    import sys

    args = sys.argv[1:] if argv is None else argv
    if not args:
        print(main.__doc__)
        return 2
    try:
        print(plot_run(args[0], args[1] if len(args) > 1 else None))
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
