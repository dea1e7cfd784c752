"""Export a trained policy to ``policy.npz`` (plain numpy arrays plus a JSON 'meta' entry)."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from jaxloco.deployment.numpy_policy import FORMAT_VERSION


def export_policy(path: str | Path, params: dict[str, Any], policy_norm: Any, env: Any,
                  env_name: str, normalize: bool = True, extra: dict | None = None) -> Path:
    """Write the actor, the observation normaliser and every deployment fact, atomically.

    The facts come from the env the policy was trained on (``env.export_meta()``): its
    robot's joint order, default pose, action scale, gains and limits, the observation
    layout, the control and physics periods, and the task's own (command, height scan,
    terminations). Outputs the env never applied (its ``unused_actions``) are written as
    zeros: the default pose's targets."""
    arrays: dict[str, np.ndarray] = {}
    for i, layer in enumerate(params["actor"]):
        arrays[f"actor/w{i}"] = np.asarray(layer["w"], np.float32)
        arrays[f"actor/b{i}"] = np.asarray(layer["b"], np.float32)
    unused = getattr(env, "unused_actions", None)
    if unused is not None:  # actions the env never applied: their outputs are exact zeros
        last = len(params["actor"]) - 1
        keep = ~np.asarray(unused)
        arrays[f"actor/w{last}"] = arrays[f"actor/w{last}"] * keep
        arrays[f"actor/b{last}"] = arrays[f"actor/b{last}"] * keep
    size = arrays["actor/w0"].shape[0]
    if normalize:
        arrays["obs_mean"] = np.asarray(policy_norm.mean, np.float32)
        arrays["obs_var"] = np.asarray(policy_norm.var, np.float32)
    else:
        arrays["obs_mean"] = np.zeros(size, np.float32)
        arrays["obs_var"] = np.ones(size, np.float32) - 1e-8
    arrays["log_std"] = np.asarray(params["log_std"], np.float32)
    arrays.update(env.export_arrays())  # a hierarchical task's walker
    meta = {
        "format_version": FORMAT_VERSION,
        "env": env_name,
        "num_layers": len(params["actor"]),
        "activation": "elu",
        "obs_clip": 10.0 if normalize else 1e30,
        **env.export_meta(),
        **(extra or {}),
    }
    arrays["meta"] = np.asarray(json.dumps(meta))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".npz.tmp")
    os.close(fd)
    with open(tmp, "wb") as f:
        np.savez(f, **arrays)
    os.chmod(tmp, 0o644)  # mkstemp makes it private; a policy file is meant to be shared
    os.replace(tmp, path)
    return path
