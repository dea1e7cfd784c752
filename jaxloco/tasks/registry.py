"""The task registry: every trainable task by name, inside the package.

A task definition (a file in ``envs/``) calls ``register(TaskSpec(...))`` when imported; the
engine looks tasks up here and never imports ``envs/``. The command-line shells and the
tests import ``envs`` (which imports each of its files) to fill the registry. Registered
tasks are also Brax environments (``brax.envs.get_environment(name)``).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, Mapping

_TASKS: dict[str, "TaskSpec"] = {}


@dataclasses.dataclass(frozen=True)
class TaskSpec:
    """A trainable task: an env class of ``jaxloco.tasks`` and its default config."""

    name: str
    env_class: type
    """A ``jaxloco.sim.env.RobotEnv`` subclass taking ``(config, **kwargs)``."""
    config: Callable[[], Any]
    """The task's default env config (an instance of its own config class)."""
    ppo: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    """PPO fields of the full GPU settings, over ``PPOConfig``'s defaults."""
    description: str = ""

    @property
    def config_class(self) -> type:
        return type(self.config())

    def make(self, config: Any = None, **kwargs: Any):
        """The env, with ``config`` (default: the task's)."""
        return self.env_class(config if config is not None else self.config(), **kwargs)


def register(spec: TaskSpec) -> TaskSpec:
    """Add a task (a second registration of a name replaces the first)."""
    from brax import envs as brax_envs

    _TASKS[spec.name] = spec
    brax_envs.register_environment(spec.name, lambda **kwargs: spec.make(**kwargs))
    return spec


def get_task(name: str) -> TaskSpec:
    """A registered task, with an error listing the known ones."""
    if name not in _TASKS:
        known = ", ".join(sorted(_TASKS)) or "none (import envs to register the task files)"
        raise KeyError(f"unknown env {name!r}; known envs: {known}")
    return _TASKS[name]


def names() -> list[str]:
    return sorted(_TASKS)
