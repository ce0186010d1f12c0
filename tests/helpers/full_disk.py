"""A real full disk for the tests: a small tmpfs mounted in the test's folder (root only; the test
skips elsewhere), and a filler that leaves a given number of bytes free on it."""

from __future__ import annotations

import os
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest


@contextmanager
def small_disk(folder: Path, size_kib: int = 64) -> Iterator[Path]:
    """A `size_kib` KiB tmpfs mounted at `folder` for the block; skips the test where mounting is not
    allowed (not root, or no mount in this container)."""
    folder.mkdir(parents=True, exist_ok=True)
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size_kib}k", "tmpfs", str(folder)],
        capture_output=True,
        text=True,
    )
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({mounted.stderr.strip() or 'not root'})")
    try:
        yield folder
    finally:
        subprocess.run(["umount", "-l", str(folder)], check=False)


def fill(disk: Path, leave_bytes: int = 512) -> None:
    """Write a filler file on `disk` until at most `leave_bytes` are free."""
    with open(disk / "filler", "ab") as handle:
        while True:
            stats = os.statvfs(disk)
            free = stats.f_bavail * stats.f_frsize
            if free <= leave_bytes:
                break
            try:
                handle.write(b"\0" * max(min(free - leave_bytes, 1 << 16), 1))
                handle.flush()
            except OSError:
                break


def files_on(disk: Path) -> dict[str, bytes]:
    """Every file on the disk but the filler, by name -> its bytes."""
    return {p.name: p.read_bytes() for p in disk.iterdir() if p.is_file() and p.name != "filler"}
