"""Task definitions. Importing this package registers every task with ``brax.envs``."""

from envs import h1_flat  # noqa: F401  (registers h1_flat)

TASKS = {"h1_flat": h1_flat}


def get_task(name: str):
    """Task module by name, with an error listing the known ones."""
    if name not in TASKS:
        raise KeyError(f"unknown env {name!r}; known envs: {', '.join(sorted(TASKS))}")
    return TASKS[name]
