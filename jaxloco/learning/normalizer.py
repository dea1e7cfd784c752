"""Running observation mean and variance (Chan et al.'s parallel update), inside the graph."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class Normalizer:
    count: jax.Array  # []
    mean: jax.Array   # [D]
    var: jax.Array    # [D]

    @classmethod
    def create(cls, size: int) -> "Normalizer":
        return cls(count=jnp.zeros(()), mean=jnp.zeros(size), var=jnp.ones(size))

    def update(self, batch: jax.Array, axis_name: str | None = None) -> "Normalizer":
        """Fold in a batch [..., D]; with ``axis_name``, statistics are pooled over devices."""
        x = batch.reshape(-1, batch.shape[-1])
        n = jnp.asarray(x.shape[0], jnp.float32)
        total = jnp.sum(x, axis=0)
        if axis_name is not None:
            n = jax.lax.psum(n, axis_name)
            total = jax.lax.psum(total, axis_name)
        mean_b = total / n
        sq = jnp.sum(jnp.square(x - mean_b), axis=0)
        if axis_name is not None:
            sq = jax.lax.psum(sq, axis_name)
        var_b = sq / n
        count = self.count + n
        delta = mean_b - self.mean
        mean = self.mean + delta * n / count
        m2 = self.var * self.count + var_b * n + delta**2 * self.count * n / count
        return Normalizer(count=count, mean=mean, var=m2 / count)

    def apply(self, x: jax.Array, clip: float = 10.0) -> jax.Array:
        return jnp.clip((x - self.mean) / jnp.sqrt(self.var + 1e-8), -clip, clip)
