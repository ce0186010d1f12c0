"""A refused run leaves its output folder as it found it.

A run that checks its input as it goes (an import meets a scan stamped out of order at scan 40) has
written files by the time it refuses. The user then holds a half-made folder: a lock, a manifest, the
first scans. `undone_on_error` snapshots the folder before the run and, when the run raises one of
the given errors (a user error, not a kill: a killed run keeps its work, to resume), removes what the
run added and puts back the small files it rewrote.

    @undone_on_error("out_root", errors=(ValueError, OSError))
    def import_scan_folder(folder, out_root, ...): ...
"""

from __future__ import annotations

import functools
import inspect
import logging
import shutil
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

# the smallest files have their bytes kept, so a rewrite is undone (manifests, journals, poses, the
# lock), each up to KEPT_FILE_BYTES and together up to KEPT_TOTAL_BYTES, smallest first: scans are
# larger and never rewritten in place by a run, only added, and a drive of 10,000 of them is not read
KEPT_FILE_BYTES = 256 * 1024
KEPT_TOTAL_BYTES = 16 * 1024 * 1024


@dataclass
class FolderSnapshot:
    """What a folder held: `existed`, its sub-folders, its files' (size, mtime_ns) and the bytes of
    the small ones."""

    existed: bool
    folders: set[str]
    files: dict[str, tuple[int, int]]
    small: dict[str, bytes]


def snapshot(folder: Path) -> FolderSnapshot:
    if not folder.is_dir():
        return FolderSnapshot(existed=folder.exists(), folders=set(), files={}, small={})
    folders, files, small = set(), {}, {}
    for path in folder.rglob("*"):
        name = str(path.relative_to(folder))
        if path.is_dir() and not path.is_symlink():
            folders.add(name)
        elif path.is_file():
            status = path.stat()
            files[name] = (status.st_size, status.st_mtime_ns)
    budget = KEPT_TOTAL_BYTES
    for name, (size, _) in sorted(files.items(), key=lambda item: item[1][0]):
        if size > min(KEPT_FILE_BYTES, budget):
            break
        small[name] = (folder / name).read_bytes()
        budget -= size
    return FolderSnapshot(existed=True, folders=folders, files=files, small=small)


def restore(folder: Path, before: FolderSnapshot) -> None:
    """Put `folder` back as `before` saw it: a folder the run created is removed whole; else the files
    and folders it added are removed and the small files it changed rewritten."""
    if not before.existed:
        shutil.rmtree(folder, ignore_errors=True)
        return
    if not folder.is_dir():
        return
    for path in sorted(folder.rglob("*"), key=lambda p: len(p.parts), reverse=True):
        name = str(path.relative_to(folder))
        if path.is_dir() and not path.is_symlink():
            if name not in before.folders:
                shutil.rmtree(path, ignore_errors=True)
        elif name not in before.files:
            path.unlink(missing_ok=True)
        elif name in before.small:
            status = path.stat()
            if (status.st_size, status.st_mtime_ns) != before.files[name]:
                path.write_bytes(before.small[name])
        elif (path.stat().st_size, path.stat().st_mtime_ns) != before.files[name]:
            log.warning("%s: rewritten by the refused run and too large to have been kept", path)


@contextmanager
def folder_undone_on_error(folder: str | Path, errors: tuple[type[BaseException], ...]) -> Iterator[None]:
    """The block's writes into `folder` undone when it raises one of `errors` (re-raised)."""
    folder = Path(folder).expanduser()
    before = snapshot(folder)
    try:
        yield
    except errors:
        restore(folder, before)
        raise


def undone_on_error(argument: str, errors: tuple[type[BaseException], ...]) -> Callable[[Callable], Callable]:
    """Decorator: the function's writes into the folder passed as its `argument` are undone when it
    raises one of `errors`. Put it above a folder-lock decorator, so the lock file a refused run made
    in a new folder goes too."""

    def decorate(function: Callable) -> Callable:
        signature = inspect.signature(function)

        @functools.wraps(function)
        def undone(*args: Any, **kwargs: Any) -> Any:
            folder = signature.bind(*args, **kwargs).arguments[argument]
            with folder_undone_on_error(folder, errors):
                return function(*args, **kwargs)

        return undone

    return decorate
