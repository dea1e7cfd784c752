"""A run directory belongs to one run.

A fresh run starts in an empty directory (or, asked to overwrite, empties it first); default
names never collide (a suffix is added when one is taken); and while a process writes a run,
its lock file (``run_dir/lock``, naming the pid and host) keeps every other process out.
"""

from __future__ import annotations

import contextlib
import fcntl
import itertools
import json
import os
import shutil
import socket
import sys
import time
from pathlib import Path
from typing import Any, Iterator

LOCK = "lock"


class RunDirError(RuntimeError):
    """A run directory that holds another run, or that another process is writing."""


def write_atomic(path: Path, text: str) -> None:
    """Replace ``path`` with ``text`` in one rename, so a kill leaves the old file or the
    new one, never half of either (config.json, summary.json, a cut metrics.jsonl)."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)


def write_json(path: str | Path | None, obj: Any, indent: int = 2) -> None:
    """``obj`` as JSON at ``path``, its folders made, the file replaced whole (``write_atomic``);
    nothing when ``path`` is None. A benchmark's ``--out``, ``eval.py --json``."""
    if path is None:
        return
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, json.dumps(obj, indent=indent) + "\n")


def new_run_dir(env_name: str, root: str | Path = "runs") -> Path:
    """Create and return ``root/ENV-%Y%m%d-%H%M%S``, or that name with -2, -3, ... when it is
    taken: ``mkdir`` is atomic, so two runs started in the same second get two names."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    base = f"{env_name}-{time.strftime('%Y%m%d-%H%M%S')}"
    for n in itertools.count(1):
        path = root / (base if n == 1 else f"{base}-{n}")
        try:
            path.mkdir()
            return path
        except FileExistsError:
            continue


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True


def _holder(fd: int) -> dict:
    try:
        return json.loads(os.pread(fd, 4096, 0) or b"{}")
    except ValueError:  # a lock file cut short when its writer was killed
        return {}


def _named(holder: dict) -> str:
    return (f"pid {holder.get('pid', '?')} on host {holder.get('host', '?')} "
            f"(since {holder.get('since', '?')})")


class RunLock:
    """An flock on ``run_dir/lock`` (released by the kernel when its process dies, however
    it dies), whose content names the holder for the error a second process reports."""

    def __init__(self, run_dir: Path):
        self.path = run_dir / LOCK
        self.taken_over: dict = {}
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _holder(fd)
                os.close(fd)
                raise RunDirError(f"{run_dir} is in use by {_named(holder)}; wait for that "
                                  "process to finish or stop it first") from None
            try:
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)  # the holder removed the file as this process opened it: again
        holder = _holder(fd)
        host = socket.gethostname()
        if holder.get("host", host) != host or (holder.get("pid") not in (None, os.getpid())
                                                 and _alive(holder["pid"])):
            # An flock says nothing across hosts (network file systems), and a live pid
            # that does not hold the flock may still be the run's writer on another node.
            os.close(fd)
            raise RunDirError(f"{run_dir} is locked by {_named(holder)}; if that process is "
                              f"gone, delete {self.path}")
        self.taken_over = holder
        me = {"pid": os.getpid(), "host": host,
              "since": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps(me).encode(), 0)
        self.fd = fd

    def release(self) -> None:
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()
        os.close(self.fd)


def check(run_dir: str | Path, fresh: bool, overwrite: bool = False,
          held: bool = False) -> list[str]:
    """Refuse (RunDirError, one line) a ``run_dir`` that ``claim`` would refuse, without
    writing anything, so that a caller can do so before the minutes of building an env:
    a file, a folder that cannot be made, one in use by a live process (unless ``held``:
    this process holds its lock), or, ``fresh``, one that holds files. Returns the names a
    fresh claim will delete."""
    run_dir = Path(run_dir)
    if run_dir.exists() and not run_dir.is_dir():
        raise RunDirError(f"--run-dir {run_dir} cannot be a run directory: it is a file")
    if not run_dir.exists():  # the nearest folder that is there must take a new one
        parent = next(p for p in run_dir.absolute().parents if p.exists())
        if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
            raise RunDirError(f"--run-dir {run_dir} cannot be a run directory: {parent} is "
                              f"{'not a folder' if not parent.is_dir() else 'not writable'}")
        return []
    lock = run_dir / LOCK
    if lock.exists() and not held:  # a shared flock tried read-only: writes nothing
        fd = os.open(lock, os.O_RDONLY)
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(fd)
            raise RunDirError(f"{run_dir} is in use by {_named(holder)}; wait for that "
                              "process to finish or stop it first") from None
        finally:
            os.close(fd)
    if not fresh:
        return []
    taken = sorted(p.name for p in run_dir.iterdir() if p.name != LOCK)
    if taken and "config.json" not in taken:
        # --overwrite empties a run, not any directory (--run-dir . or runs)
        raise RunDirError(
            f"{run_dir} holds files but no run (no config.json): --overwrite only "
            "replaces a jaxloco run directory; pick a new or empty --run-dir")
    if taken and not overwrite:
        raise RunDirError(
            f"{run_dir} already holds a run ({', '.join(taken[:4])}"
            f"{', ...' if len(taken) > 4 else ''}); pass --overwrite to replace it, "
            f"or --resume {run_dir} to continue it")
    return taken


@contextlib.contextmanager
def claim(run_dir: str | Path, fresh: bool, overwrite: bool = False,
          primary: bool = True) -> Iterator[RunLock | None]:
    """Hold ``run_dir`` for one process while the block runs. ``fresh``: the directory must
    be empty (created if missing); ``overwrite`` empties it first if it holds a run (its
    config.json), and refuses any other directory with files. Raises RunDirError, one
    line naming the holder or the run already there. ``primary`` False (the other processes
    of a multi-host run, which share the directory of process 0): no lock, no checks."""
    run_dir = Path(run_dir)
    if not primary:
        yield None
        return
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:  # a file of that name, or no permission
        raise RunDirError(f"--run-dir {run_dir} cannot be a run directory: {e.strerror}"
                          ) from None
    lock = RunLock(run_dir)
    try:
        if lock.taken_over:
            print(f"note: took over the lock of {_named(lock.taken_over)}, which is not "
                  "running", file=sys.stderr)
        for name in check(run_dir, fresh, overwrite, held=True):  # again, now that it is held
            path = run_dir / name
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path)
            else:
                path.unlink()
        yield lock
    finally:
        lock.release()
