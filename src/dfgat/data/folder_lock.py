"""One writer per folder: a second dfgat run writing into the same data root, pair-list folder or
evaluation folder fails fast with a message naming the run that holds it, instead of interleaving
its files with the first one's.

An advisory `fcntl` lock on `<folder>/.dfgat.lock`: the operating system releases it when the holding
process ends, however it ends (a killed run leaves no stale lock behind). Where `fcntl` is missing
(Windows) the lock is a no-op.
"""

from __future__ import annotations

import datetime
import functools
import inspect
import os
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

LOCK_NAME = ".dfgat.lock"


class FolderInUseError(RuntimeError):
    """Another process holds the folder's lock."""


@contextmanager
def folder_lock(folder: str | Path, what: str) -> Iterator[Path]:
    """Hold `folder`'s lock for the block (the folder is created); FolderInUseError when another
    process holds it. `what` names this run in the lock file, for the other run's message."""
    try:
        import fcntl
    except ImportError:  # no advisory locks here: one writer is the user's to ensure
        yield Path(folder)
        return
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_NAME
    handle = open(path, "a+")
    try:
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            holder = handle.read().strip() or "another process"
            raise FolderInUseError(
                f"{folder}: in use by {holder}; wait for it to finish or write elsewhere"
            ) from None
        handle.seek(0)
        handle.truncate()
        started = datetime.datetime.now().isoformat(timespec="seconds")
        handle.write(f"{what} (pid {os.getpid()}, since {started}: {' '.join(sys.argv[:1])})")
        handle.flush()
        try:
            yield folder
        finally:
            # emptied while still held: a run that took the lock and then refused the folder leaves
            # the lock file as it found it after an earlier run (empty)
            handle.seek(0)
            handle.truncate()
    finally:
        handle.close()  # closing releases the lock


def holds_folder_lock(argument: str, what: str) -> Callable[[Callable], Callable]:
    """Decorator: the function runs holding the lock of the folder passed as its `argument`."""

    def decorate(function: Callable) -> Callable:
        signature = inspect.signature(function)

        @functools.wraps(function)
        def locked(*args, **kwargs):
            folder = signature.bind(*args, **kwargs).arguments[argument]
            with folder_lock(folder, what):
                return function(*args, **kwargs)

        return locked

    return decorate
