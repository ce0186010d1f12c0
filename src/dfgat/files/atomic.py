"""Files that lose nothing: outputs written to a temporary beside the target and renamed onto it at
the end (a kill or a full disk leaves the old file or none, never half of one), and errors that name
the file (a full disk's OSError names none by itself)."""

from __future__ import annotations

import os
import secrets
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any


@contextmanager
def names_file_on_error(path: str | Path) -> Iterator[None]:
    """Re-raise an OSError raised in the block without a file name (ENOSPC, EIO from a write) as one
    that names `path`."""
    try:
        yield
    except OSError as error:
        if error.filename is not None:
            raise
        raise OSError(
            error.errno, f"could not write {path} ({error.strerror or error})", str(path)
        ) from error


@contextmanager
def atomic_output(path: str | Path, mode: str = "w", **open_kwargs: Any) -> Iterator[IO]:
    """Open a temporary file `.NAME.<pid>.<token>.tmp` beside `path` for writing; when the block ends
    without error it is flushed to disk and renamed onto `path`, otherwise removed and the error
    re-raised (an OSError naming `path`). The temporary's name is the writer's own, so two processes
    writing the same file (the ranks of a DDP run) never rename each other's temporary away."""
    path = Path(path)
    temporary = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    try:
        with names_file_on_error(path):
            with open(temporary, mode, **open_kwargs) as handle:
                yield handle
                handle.flush()
                os.fsync(handle.fileno())
            os.replace(temporary, path)
    finally:
        temporary.unlink(missing_ok=True)


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    with atomic_output(path, "wb") as handle:
        handle.write(data)


def atomic_write_text(path: str | Path, text: str) -> None:
    with atomic_output(path, "w", encoding="utf-8") as handle:
        handle.write(text)


@contextmanager
def folder_written_whole(out: str | Path) -> Iterator[Path]:
    """A folder of several files that belong together, written so that a full disk or an error
    midway changes nothing: the block writes every file into a temporary folder first; only when it
    ends without error are they moved into place. A new `out` is the temporary folder renamed (one
    rename: the folder appears with all its files); an existing `out` (it may be a mount point, or
    hold the user's other files) gets the temporary inside it and each file renamed in, which takes
    no space, so a full disk has failed before any earlier file was touched. On an error the
    temporary is removed."""
    out = Path(out)
    token = f"{os.getpid()}.{secrets.token_hex(4)}"
    if out.exists():
        temporary = out / f".{out.name}.{token}.tmp"
    else:
        out.parent.mkdir(parents=True, exist_ok=True)
        temporary = out.with_name(f".{out.name}.{token}.tmp")
    temporary.mkdir()
    try:
        with names_file_on_error(out):
            yield temporary
        if temporary.parent != out:
            os.rename(temporary, out)
        else:
            for path in sorted(temporary.iterdir()):
                os.replace(path, out / path.name)
    finally:
        shutil.rmtree(temporary, ignore_errors=True)
