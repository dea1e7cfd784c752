"""The architecture the folders promise: the engine never imports envs/, and no module
outside jaxloco/robots/ names a specific robot."""

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_engine_does_not_import_task_definitions():
    modules = sorted(".".join(p.relative_to(ROOT).with_suffix("").parts)
                     for p in (ROOT / "jaxloco").rglob("*.py") if p.name != "__init__.py")
    code = ("import importlib, sys\n"
            f"for m in {modules!r}: importlib.import_module(m)\n"
            "assert 'envs' not in sys.modules, 'the engine imported envs/'\n")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_no_robot_is_named_outside_its_folder():
    robots = [p.stem for p in (ROOT / "jaxloco" / "robots").glob("*.py") if p.stem != "__init__"]
    pattern = re.compile(r"jaxloco\.robots\.(%s)\b|from jaxloco\.robots import (%s)\b"
                         % ("|".join(robots), "|".join(robots)))
    offenders = [str(p.relative_to(ROOT)) for p in (ROOT / "jaxloco").rglob("*.py")
                 if "robots" not in p.parts and pattern.search(p.read_text())]
    assert offenders == []
