"""Tasks: the registry, task envs (commands, observations, reward tables, terminations,
curricula), the reward terms and the curricula."""

from jaxloco.tasks.registry import TaskSpec, get_task, names, register  # noqa: F401
