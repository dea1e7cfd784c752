"""Task definitions, one file per task. Importing this package imports every file in it, and
each file registers its task with ``jaxloco.tasks`` (and Brax)."""

import importlib
import pkgutil
from pathlib import Path

for _module in pkgutil.iter_modules([str(Path(__file__).parent)]):
    importlib.import_module(f"envs.{_module.name}")
