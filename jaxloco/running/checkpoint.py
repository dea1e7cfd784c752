"""Orbax checkpoints of the full training state, written atomically, resumable exactly."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import jax
import orbax.checkpoint as ocp


class CheckpointError(RuntimeError):
    """A checkpoint that is missing, corrupt or does not match the run's configuration."""


class Checkpointer:
    """Keeps the last ``keep`` checkpoints of a run under ``run_dir/checkpoints/<iteration>``.

    Orbax writes each checkpoint into a temporary directory and renames it when complete, so
    a crash mid-write leaves the previous checkpoint as the latest one.
    """

    def __init__(self, run_dir: str | Path, keep: int = 3):
        self.directory = Path(run_dir).absolute() / "checkpoints"
        options = ocp.CheckpointManagerOptions(max_to_keep=keep, create=True)
        self.manager = ocp.CheckpointManager(self.directory, options=options)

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

    def restore(self, target: Any, step: int | None = None) -> Any:
        """Restore into the structure, shapes and dtypes of ``target`` (an abstract state)."""
        step = self.latest_step() if step is None else step
        if step is None:
            raise CheckpointError(f"no checkpoint under {self.directory}")
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, self._payload(target))
        try:
            saved = self.manager.restore(step, args=ocp.args.StandardRestore(abstract))
            if set(saved) != set(abstract):
                raise ValueError("the saved and expected state trees differ")
            flat, treedef = jax.tree_util.tree_flatten_with_path(target)
            leaves = [saved.get(jax.tree_util.keystr(path), leaf) for path, leaf in flat]
            return jax.tree_util.tree_unflatten(treedef, leaves)
        except Exception as err:
            raise CheckpointError(
                f"checkpoint {self.directory / str(step)} does not match this run's training "
                f"state (different env, network or batch config, or a corrupt file): {err}"
            ) from None

    def close(self) -> None:
        self.manager.close()
