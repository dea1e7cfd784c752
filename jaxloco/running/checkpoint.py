"""Orbax checkpoints of the training state: written atomically, restored with a fallback to
the newest one that restores and verifies, and optionally lean (learner and curricula only).
"""

from __future__ import annotations

import logging
import shutil
import sys
from pathlib import Path
from typing import Any, Callable

import jax
import orbax.checkpoint as ocp


class CheckpointError(RuntimeError):
    """A checkpoint that is missing, corrupt or does not match the run's configuration."""


def saved_steps(run_dir: str | Path) -> list[int]:
    """Iterations of the complete checkpoints of a run, newest first, read from the folder
    names alone (orbax renames a checkpoint to its iteration only once it is complete)."""
    directory = Path(run_dir) / "checkpoints"
    if not directory.is_dir():
        return []
    return sorted((int(p.name) for p in directory.iterdir() if p.is_dir() and p.name.isdigit()),
                  reverse=True)


class Checkpointer:
    """Keeps the last ``keep`` checkpoints of a run under ``run_dir/checkpoints/<iteration>``.

    Orbax writes each checkpoint into a temporary directory and renames it when complete, so
    a crash mid-write leaves the previous checkpoint as the latest one; the temporary
    directory it leaves behind is removed when the run is next opened (the run's lock says
    no other process is writing).
    """

    def __init__(self, run_dir: str | Path, keep: int = 3):
        self.run_dir = Path(run_dir).absolute()
        self.directory = self.run_dir / "checkpoints"
        self.keep = keep
        self.manager = self._open()

    def _open(self) -> ocp.CheckpointManager:
        options = ocp.CheckpointManagerOptions(max_to_keep=self.keep, create=True,
                                               cleanup_tmp_directories=True)
        return ocp.CheckpointManager(self.directory, options=options,
                                     item_handlers=ocp.StandardCheckpointHandler())

    @staticmethod
    def _payload(state: Any) -> dict[str, Any]:
        """Leaves keyed by their tree path; zero-size arrays (which orbax refuses) left out."""
        leaves = jax.tree_util.tree_flatten_with_path(state)[0]
        return {jax.tree_util.keystr(path): leaf for path, leaf in leaves if leaf.size > 0}

    def save(self, step: int, state: Any) -> None:
        self.manager.save(step, args=ocp.args.StandardSave(self._payload(state)), force=True)
        self.manager.wait_until_finished()

    def latest_step(self) -> int | None:
        return self.manager.latest_step()

    def _mismatch(self, step: int, abstract: dict[str, Any]) -> str | None:
        """The first leaf (in the state's own order) whose saved shape or dtype differs from
        ``abstract``, in words."""
        saved = self.manager.item_metadata(step)
        if saved is None:
            return "has no readable metadata"
        for key in [*abstract, *(k for k in saved if k not in abstract)]:
            if key not in abstract:
                return f"holds leaf {key}, which this run's training state does not have"
            if key not in saved:
                return f"lacks leaf {key} of this run's training state"
            have, want = saved[key], abstract[key]
            if tuple(have.shape) != tuple(want.shape) or have.dtype != want.dtype:
                return (f"does not match this run's config (env, network or batch sizes): leaf "
                        f"{key} is {have.dtype}{list(have.shape)} in the checkpoint, "
                        f"{want.dtype}{list(want.shape)} in this run's training state")
        return None

    def _restore(self, target: Any, step: int) -> tuple[Any, str | None]:
        """(state, None), or (None, why checkpoint ``step`` cannot be restored)."""
        _contain_orbax_noise()
        payload = self._payload(target)
        abstract = {k: ocp.utils.to_shape_dtype_struct(v) for k, v in payload.items()}
        try:
            mismatch = self._mismatch(step, abstract)
        except Exception as err:
            return None, f"is unreadable: {_first_line(err)}"
        if mismatch:
            return None, mismatch
        try:
            saved = self.manager.restore(step, args=ocp.args.StandardRestore(abstract))
        except Exception as err:
            return None, f"is corrupt: {_first_line(err)}"
        # Orbax hands back arrays on an equivalent sharding of another type, which would
        # lower the training step to another program (a compile, and a cache miss).
        flat, treedef = jax.tree_util.tree_flatten_with_path(target)
        leaves = [jax.device_put(saved[key], leaf.sharding)
                  if (key := jax.tree_util.keystr(path)) in saved else leaf for path, leaf in flat]
        return jax.tree_util.tree_unflatten(treedef, leaves), None

    def restore(self, target: Any, step: int | None = None) -> Any:
        """Restore into the structure, shapes, dtypes and shardings of ``target``."""
        step = self.latest_step() if step is None else step
        if step is None:
            raise CheckpointError(f"no checkpoint under {self.directory}")
        state, reason = self._restore(target, step)
        if reason is not None:
            raise CheckpointError(f"checkpoint {self.directory / str(step)} {reason}")
        return state

    def restore_newest(self, target: Any, verify: Callable[[int, Any], str | None]
                       ) -> tuple[int, Any, dict[int, str]]:
        """The newest checkpoint that restores into ``target`` and passes ``verify`` (which
        returns why a restored state is bad, or None). Returns (step, state, {skipped step:
        reason}); the skipped newer ones are moved to ``run_dir/skipped_checkpoints`` so
        that the resumed run can write those iterations again. Raises CheckpointError, one
        line with every reason, when none does."""
        skipped: dict[int, str] = {}
        for step in sorted(self.manager.all_steps(), reverse=True):
            state, reason = self._restore(target, step)
            if reason is None:
                reason = verify(step, state)
            if reason is None:
                self._set_aside(skipped)
                return step, state, skipped
            skipped[step] = reason
        if not skipped:
            raise CheckpointError(f"no checkpoint under {self.directory}: nothing to resume")
        if len(set(skipped.values())) == 1:
            why = f"checkpoints {', '.join(map(str, skipped))} each {next(iter(skipped.values()))}"
        else:
            why = "; ".join(f"checkpoint {k} {v}" for k, v in skipped.items())
        raise CheckpointError(f"no checkpoint in {self.directory} can be resumed: {why}")

    def _set_aside(self, steps: dict[int, str]) -> None:
        if not steps:
            return
        self.manager.close()
        aside = self.run_dir / "skipped_checkpoints"
        aside.mkdir(exist_ok=True)
        for step in steps:
            dest, n = aside / str(step), 1
            while dest.exists():
                n += 1
                dest = aside / f"{step}-{n}"
            shutil.move(str(self.directory / str(step)), dest)
        self.manager = self._open()

    def close(self) -> None:
        self.manager.close()


def _first_line(err: Exception) -> str:
    text = str(err).strip().splitlines()
    return (text[0] if text else type(err).__name__)[:300]


_CONTAINED = False


def _contain_orbax_noise() -> None:
    """Keep a failed restore to its one CheckpointError: orbax leaves reads in flight whose
    failures surface later as "exception never retrieved" log records and unraisable
    exceptions of closed event loops (about 100 lines of tracebacks per failed restore)."""
    global _CONTAINED
    if _CONTAINED:
        return
    _CONTAINED = True
    previous = sys.unraisablehook

    def hook(unraisable):
        code = getattr(unraisable.object, "cr_code", None)
        closed = "Event loop is closed" in str(unraisable.exc_value)
        if not (closed or "orbax" in getattr(code, "co_filename", "")):
            previous(unraisable)

    sys.unraisablehook = hook
    logging.getLogger("asyncio").addFilter(
        lambda record: "exception was never retrieved" not in record.getMessage())


def lean_state(env: Any, state: Any) -> Any:
    """The state without the envs' physics: the learner (networks, optimiser, normalisers,
    rng, iteration) and each env's curriculum state (terrain level and type, command range).
    Megabytes instead of the ~100 kB per env of a full MJX state; ``rebuild_state`` turns it
    back into a TrainState."""
    return state.replace(env_state=jax.vmap(env.curriculum_state)(state.env_state), episode={})


def rebuild_state(trainer: Any, lean: Any) -> Any:
    """A TrainState from a ``lean_state``: fresh (desynchronised) envs on their saved
    curriculum state, empty episode sums, laid out like the trainer's state."""
    env, n = trainer.env, trainer.config.num_envs

    def rebuild(lean):
        keys = jax.random.split(jax.random.fold_in(lean.rng, lean.iteration), 2 * n)
        env_state = jax.vmap(env.reset_with_curriculum)(keys[:n], lean.env_state)
        env_state, episode = trainer.start_envs(env_state, keys[n:])
        return lean.replace(env_state=env_state, episode=episode)

    placed = {} if trainer.shardings is None else {"out_shardings": trainer.shardings}
    return jax.jit(rebuild, **placed)(lean)
