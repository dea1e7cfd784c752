"""The one way a benchmark saves its JSON to `--out`: parent folders made, file replaced whole."""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any


def write_json(path: Path | None, obj: Any, indent: int = 2) -> None:
    """Write `obj` as JSON to `path` (nothing when `path` is None). The text goes to a temporary
    file beside it first, so an interrupted benchmark never leaves half a result behind."""
    if path is None:
        return
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=indent) + "\n")
    os.replace(tmp, path)
