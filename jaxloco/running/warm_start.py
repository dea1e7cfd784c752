"""Start a new run from a trained policy file (``run.init_from``): fine-tuning.

The file (``policy.npz`` as ``export_policy`` writes it, a shipped one or a run's; a run
directory means its ``policy.npz``) gives the actor's weights, its action std and the
observation normaliser. The critic and the optimiser start fresh, since a policy file does
not hold them; ``ppo.critic_warmup_iterations`` lets the new critic learn the policy's
values before the actor moves. The env the run trains on may differ from the file's in
anything but what the network reads and writes and how it reads it: the robot and its joint
order, the observation layout, the action size (and a hierarchical file's task joints and
command), the actor's widths and whether observations are normalised must match, which
``load`` checks before the run writes anything.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
from pathlib import Path
from typing import Any

import jax.numpy as jnp
import numpy as np

from jaxloco import config as cfglib
from jaxloco.deployment.numpy_policy import NumpyPolicy, PolicyFileError

NORMALIZED_CLIP = 1e29
"""``export_policy`` writes obs_clip 10 for a normalised policy and 1e30 (with identity
statistics) for one that reads raw observations."""


@dataclasses.dataclass(frozen=True)
class Start:
    """What ``run.init_from`` puts into a fresh TrainState, and where it came from."""

    policy: NumpyPolicy
    log_std: np.ndarray
    obs_count: float
    """Samples the file's normaliser statistics stand for."""
    provenance: dict[str, Any]
    """Recorded in the fine-tuned run's exported policy (``meta.init_from``)."""


def _hierarchy(meta: dict) -> Any:
    h = meta.get("hierarchy")
    return None if h is None else {k: h.get(k) for k in ("task_index", "command_scale",
                                                          "command_ranges")}


def load(path: str | Path, env: Any, actor_hidden: tuple[int, ...], normalize: bool) -> Start:
    """The file at ``path`` (or ``path/policy.npz``), checked against the env, the actor's
    hidden widths and the observation normalisation of the run it starts; ConfigError (one
    line) naming what does not match."""
    where = f"run.init_from = {str(path)!r}"
    path = Path(path)
    if path.is_dir():
        path = path / "policy.npz"
    try:
        policy = NumpyPolicy.load(path)
    except PolicyFileError as err:
        raise cfglib.ConfigError(f"{where}: {err}") from None
    meta, own = policy.meta, env.export_meta()

    def refuse(why: str) -> None:
        raise cfglib.ConfigError(f"{where}: {why}")

    if meta.get("robot") != own.get("robot"):
        refuse(f"the file's policy drives the {meta.get('robot')}, this env the "
               f"{own.get('robot')}")
    if list(meta.get("joint_names", [])) != list(own["joint_names"]):
        refuse("its joint order is not this env's robot's")
    layout = [tuple(x) for x in own["obs_layout"]]
    if policy.obs_layout != layout:
        theirs = ", ".join(f"{n} {k}" for n, k in policy.obs_layout)
        ours = ", ".join(f"{n} {k}" for n, k in layout)
        refuse(f"its observation ({theirs}) is not this env's ({ours})")
    if _hierarchy(meta) != _hierarchy(own):
        refuse("its hierarchical mode (walker command and task joints) is not this env's; "
               "set env.hierarchy to the file's")
    hidden = tuple(w.shape[1] for w, _ in policy.weights[:-1])
    if hidden != tuple(actor_hidden):
        refuse(f"its actor has hidden layers {hidden}, this run's ppo.actor_hidden is "
               f"{tuple(actor_hidden)}; set ppo.actor_hidden={hidden}")
    if policy.weights[-1][0].shape[1] != env.action_size:
        refuse(f"its actor has {policy.weights[-1][0].shape[1]} outputs, this env takes "
               f"{env.action_size} actions")
    if (policy.obs_clip < NORMALIZED_CLIP) != normalize:
        refuse(f"its actor reads {'normalised' if not normalize else 'raw'} observations; set "
               f"ppo.normalize_observations={str(not normalize).lower()}")
    data = path.read_bytes()  # once, for the log-std and the provenance's hash
    with np.load(io.BytesIO(data), allow_pickle=False) as f:
        if "log_std" not in f.files or f["log_std"].shape != (env.action_size,):
            refuse("the file has no action log-std of this env's action size")
        log_std = np.asarray(f["log_std"], np.float32)
    count = meta.get("obs_count", meta.get("env_steps"))  # older files: a run's own steps
    if normalize and not count:
        refuse("the file says neither obs_count nor env_steps: how many samples its "
               "normaliser statistics stand for")
    provenance = {"path": str(path.resolve()), "sha256": hashlib.sha256(data).hexdigest(),
                  "env": meta.get("env"), "env_steps": meta.get("env_steps")}
    return Start(policy=policy, log_std=log_std, obs_count=float(count or 0.0),
                 provenance=provenance)


def apply(state: Any, start: Start, normalize: bool, max_std: float = 0.0) -> Any:
    """``state`` (a fresh TrainState on the host or one device) with the file's actor, action
    std (under the run's ``ppo.max_std``, if it has one) and, when the run normalises
    observations, its observation normaliser. The normaliser keeps adapting as in any run: it
    counts the file's statistics as the samples they stand for (``obs_count``, or
    ``env_steps`` in files older than it), so the new env's observations shift them only as
    fast as they would have in that run."""
    actor = [{"w": jnp.asarray(w), "b": jnp.asarray(b)} for w, b in start.policy.weights]
    log_std = start.log_std if not max_std else np.minimum(start.log_std, np.log(max_std))
    params = dict(state.params, actor=actor, log_std=jnp.asarray(log_std, jnp.float32))
    state = state.replace(params=params)
    if normalize:
        norm = state.policy_norm.replace(count=jnp.asarray(start.obs_count, jnp.float32),
                                         mean=jnp.asarray(start.policy.obs_mean),
                                         var=jnp.asarray(start.policy.obs_var))
        state = state.replace(policy_norm=norm)
    return state
