"""Task definitions. Importing this package registers every task with ``brax.envs``."""

from envs import h1_flat, h1_rough  # noqa: F401  (registers the tasks)

TASKS = {"h1_flat": h1_flat, "h1_rough": h1_rough}


def get_task(name: str):
    """Task module by name, with an error listing the known ones."""
    if name not in TASKS:
        raise KeyError(f"unknown env {name!r}; known envs: {', '.join(sorted(TASKS))}")
    return TASKS[name]
