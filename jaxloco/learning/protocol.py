"""The contract between an env and the PPO trainer, beyond Brax's ``reset``/``step``.

Every jaxloco env (``jaxloco.sim.env.RobotEnv`` and the tasks on it) implements all of it;
``make_train`` checks an env against it once, with an error naming what is missing.

- ``reset(rng) -> State``, ``step(state, action) -> State``: Brax's contract; ``State.info``
  keeps ``"truncation"`` and ``"termination"`` apart, ``State.metrics`` holds per-env
  metrics (those named ``reward/<term>`` are summed over episodes).
- ``reset_from(state, rng) -> State``: the next episode of an env whose episode ended in
  ``state`` (a fresh reset with its curricula moved on); the auto-reset calls it.
- ``desynchronize(state, rng) -> State``: a freshly reset env with its episode clock started
  at a random point, so that a batch does not time out at once.
- ``curriculum_state(state) -> dict`` and ``reset_with_curriculum(rng, curriculum) -> State``:
  what an env's next episode inherits, and a fresh episode from it (lean checkpoints).
- ``observation_size`` (``{"state": (D,), "privileged_state": (C,)}``), ``action_size``, ``dt``.
- optional: ``nominal_action`` ([A] array or None): where a fresh policy's mean action starts
  (``PPOConfig.init_at_nominal``); absent or None: near zero.
- optional: ``unused_actions`` ([A] bool array or None): action entries the env never applies
  (g1_walker's arms, driven by targets); PPO leaves them out of its log-probabilities, entropy
  and KL, and the export writes their outputs as exact zeros.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import jax
from brax.envs.base import State

@runtime_checkable
class TrainEnv(Protocol):
    observation_size: Any
    action_size: int
    dt: float

    def reset(self, rng: jax.Array) -> State: ...

    def step(self, state: State, action: jax.Array) -> State: ...

    def reset_from(self, state: State, rng: jax.Array) -> State: ...

    def desynchronize(self, state: State, rng: jax.Array) -> State: ...

    def curriculum_state(self, state: State) -> dict[str, jax.Array]: ...

    def reset_with_curriculum(self, rng: jax.Array, curriculum: dict[str, jax.Array]
                              ) -> State: ...


METHODS = tuple(name for name, value in vars(TrainEnv).items()
                if callable(value) and not name.startswith("_"))
"""The methods of the contract, in the order above."""


def check(env: Any) -> None:
    """Raise TypeError naming the methods of the contract that ``env`` lacks."""
    missing = [m for m in METHODS if not callable(getattr(env, m, None))]
    if missing:
        raise TypeError(f"{type(env).__name__} does not implement the trainer's env contract "
                        f"(jaxloco.learning.protocol): missing {', '.join(missing)}")
