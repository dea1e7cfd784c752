"""Start a new run from a trained policy file (``run.init_from``): fine-tuning.

The file (``policy.npz`` as ``export_policy`` writes it, a shipped one or a run's) gives the
actor's weights, its action std and the observation normaliser. The critic and the
optimiser start fresh, since a policy file does not hold them; ``ppo.critic_warmup_iterations``
lets the new critic learn the policy's values before the actor moves. The env the run
trains on may differ from the file's in anything but what the network reads and writes:
the robot, the observation layout and the action size must match, which ``load`` checks
before the run writes anything.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import jax.numpy as jnp
import numpy as np

from jaxloco import config as cfglib
from jaxloco.deployment.numpy_policy import NumpyPolicy, PolicyFileError


def load(path: str | Path, env: Any,
         actor_hidden: tuple[int, ...]) -> tuple[NumpyPolicy, np.ndarray]:
    """(the policy, its action log-std) of the file at ``path``, checked against the env and
    the actor's hidden widths of the run it starts; ConfigError (one line) naming what does
    not match."""
    where = f"run.init_from = {str(path)!r}"
    try:
        policy = NumpyPolicy.load(path)
    except PolicyFileError as err:
        raise cfglib.ConfigError(f"{where}: {err}") from None
    meta, own = policy.meta, env.export_meta()
    if meta.get("robot") != own.get("robot"):
        raise cfglib.ConfigError(f"{where}: the file's policy drives the {meta.get('robot')}, "
                                 f"this env the {own.get('robot')}")
    layout = [tuple(x) for x in own["obs_layout"]]
    if policy.obs_layout != layout:
        theirs = ", ".join(f"{n} {k}" for n, k in policy.obs_layout)
        ours = ", ".join(f"{n} {k}" for n, k in layout)
        raise cfglib.ConfigError(f"{where}: its observation ({theirs}) is not this env's "
                                 f"({ours})")
    hidden = tuple(w.shape[1] for w, _ in policy.weights[:-1])
    if hidden != tuple(actor_hidden):
        raise cfglib.ConfigError(f"{where}: its actor has hidden layers {hidden}, this run's "
                                 f"ppo.actor_hidden is {tuple(actor_hidden)}; set "
                                 f"ppo.actor_hidden={hidden}")
    if policy.weights[-1][0].shape[1] != env.action_size:
        raise cfglib.ConfigError(f"{where}: its actor has {policy.weights[-1][0].shape[1]} "
                                 f"outputs, this env takes {env.action_size} actions")
    with np.load(path, allow_pickle=False) as f:
        if "log_std" not in f.files:
            raise cfglib.ConfigError(f"{where}: the file has no log_std array to start the "
                                     "action std from")
        log_std = np.asarray(f["log_std"], np.float32)
    return policy, log_std


def apply(state: Any, policy: NumpyPolicy, log_std: np.ndarray, normalize: bool) -> Any:
    """``state`` (a fresh TrainState on the host or one device) with the file's actor, action
    std and, when the run normalises observations, its observation normaliser. The
    normaliser keeps adapting as in any run: it counts the file's statistics as
    ``env_steps`` samples (the steps that policy was trained on, as its file says), so the
    new env's observations shift them only as fast as they would have in that run."""
    actor = [{"w": jnp.asarray(w), "b": jnp.asarray(b)} for w, b in policy.weights]
    params = dict(state.params, actor=actor, log_std=jnp.asarray(log_std, jnp.float32))
    state = state.replace(params=params)
    if normalize:
        count = float(policy.meta.get("env_steps") or 1.0)
        norm = state.policy_norm.replace(count=jnp.asarray(count, jnp.float32),
                                         mean=jnp.asarray(policy.obs_mean),
                                         var=jnp.asarray(policy.obs_var))
        state = state.replace(policy_norm=norm)
    return state
