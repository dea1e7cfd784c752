"""Robot descriptions, one module per robot, each defining ``ROBOT`` (a
``jaxloco.sim.robot.Robot``).

``get_robot(name)`` imports ``jaxloco.robots.<name>`` by its name, so a new robot is a new file
here and nothing else; code outside this folder never imports a robot module directly.
"""

from __future__ import annotations

import importlib
import pkgutil
from pathlib import Path


def available() -> list[str]:
    """Names of the robot modules in this folder."""
    return sorted(m.name for m in pkgutil.iter_modules([str(Path(__file__).parent)]))


def get_robot(name: str):
    """The ``Robot`` of module ``jaxloco.robots.<name>``, with an error listing the known ones."""
    if name not in available():
        raise KeyError(f"unknown robot {name!r}; known robots: {', '.join(available())}")
    robot = importlib.import_module(f"jaxloco.robots.{name}").ROBOT
    if robot.name != name:  # policy files find their robot by this name
        raise ValueError(f"jaxloco/robots/{name}.py defines a robot named {robot.name!r}")
    return robot
