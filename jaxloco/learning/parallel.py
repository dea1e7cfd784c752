"""Data-parallel training over all local devices and over several hosts.

One process per host calls ``initialize_distributed`` (JAX's own runtime, configured by the
usual ``JAX_COORDINATOR_ADDRESS`` / ``JAX_NUM_PROCESSES`` / ``JAX_PROCESS_ID`` variables or by
a cluster JAX auto-detects, e.g. SLURM), then ``data_mesh`` spans every device of every host.
The trainer (``make_train(config, env, mesh)``) splits the envs over the mesh's "data" axis.
"""

from __future__ import annotations

import jax
import numpy as np
from jax.sharding import Mesh

from jaxloco.learning.ppo import DATA_AXIS


def initialize_distributed(coordinator: str | None = None, num_processes: int | None = None,
                           process_id: int | None = None) -> None:
    """Start JAX's distributed runtime (before any other JAX call)."""
    kwargs = {k: v for k, v in dict(coordinator_address=coordinator, num_processes=num_processes,
                                    process_id=process_id).items() if v is not None}
    jax.distributed.initialize(**kwargs)


def data_mesh(num_devices: int | None = None) -> Mesh:
    """A 1-D mesh named "data" over the first ``num_devices`` devices (default: all)."""
    devices = jax.devices()
    n = num_devices or len(devices)
    if n > len(devices):
        raise ValueError(f"asked for {n} devices, JAX sees {len(devices)}: {devices}")
    return Mesh(np.array(devices[:n]), (DATA_AXIS,))
