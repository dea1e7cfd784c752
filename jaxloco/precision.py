"""Matmul precision per part of the graph: physics and learner are set apart.

On NVIDIA GPUs (Ampere and later) XLA runs float32 matmuls as TF32 unless told otherwise:
several times the FP32 throughput, with a 10-bit mantissa. The MLPs of PPO tolerate that far
better than a contact solver might, so the env's physics and the PPO networks each take
their own setting (``env.physics.matmul_precision``, ``ppo.matmul_precision``), applied
where their computation is traced. "" leaves the global setting (the
``JAX_DEFAULT_MATMUL_PRECISION`` variable, or XLA's default) in charge.
"""

from __future__ import annotations

import contextlib

import jax

from jaxloco.config import ConfigError

NAMES = ("", "default", "high", "highest", "tensorfloat32", "float32", "bfloat16")


def check(name: str, field: str) -> None:
    """Raise ConfigError naming ``field`` if ``name`` is not a precision this accepts."""
    if name not in NAMES:
        raise ConfigError(f"{field} = {name!r} is not one of "
                         f"{', '.join(repr(n) for n in NAMES)}")


def scope(name: str) -> contextlib.AbstractContextManager:
    """A context in which traced matmuls use ``name`` ("" : no change)."""
    return jax.default_matmul_precision(name) if name else contextlib.nullcontext()
