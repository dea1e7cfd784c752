"""The one way a benchmark saves its JSON to `--out`: parent folders made, file replaced whole."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from jaxloco.running.rundir import write_atomic


def write_json(path: Path | None, obj: Any, indent: int = 2) -> None:
    """Write `obj` as JSON to `path` (nothing when `path` is None), through a temporary file
    beside it, so that an interrupted benchmark never leaves half a result behind."""
    if path is None:
        return
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, json.dumps(obj, indent=indent) + "\n")
