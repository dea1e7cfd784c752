"""Import-time output of the dependencies, kept off a command's stdout (jax-free)."""

from __future__ import annotations

import contextlib
import io
import sys
from typing import Iterator

ABSENT_WARP = "No module named 'warp'"
"""mujoco-mjx prints 'Failed to import warp: No module named 'warp'' and the same for
mujoco_warp on import when its optional Warp backend is not installed. jaxloco never uses
that backend, so these two notes are dropped; any other import-time output is kept."""


@contextlib.contextmanager
def notes_to_stderr() -> Iterator[None]:
    """Imports inside this block print to stderr instead of stdout (which carries a command's
    JSON), without mujoco-mjx's notes that Warp is absent."""
    buffer = io.StringIO()
    try:
        with contextlib.redirect_stdout(buffer):
            yield
    finally:
        for line in buffer.getvalue().splitlines():
            if not (line.startswith("Failed to import") and ABSENT_WARP in line):
                print(line, file=sys.stderr)
