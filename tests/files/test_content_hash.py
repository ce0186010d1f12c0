"""Content hashes remembered between runs: a file is read again when its size or its modification
time changed, and a file modified within the last seconds is never trusted by its mtime."""

from __future__ import annotations

import os
import time
from pathlib import Path

from dfgat.files.content_hash import CACHE_NAME, RACY_SECONDS, ContentHashes, content_digest


def _write(path: Path, data: bytes, age_seconds: float) -> Path:
    """`data` in `path`, last modified `age_seconds` ago."""
    path.write_bytes(data)
    then = time.time() - age_seconds
    os.utime(path, (then, then))
    return path


def test_a_file_rewritten_at_the_same_size_is_hashed_again(tmp_path):
    """Same size, other bytes (a scan whose points moved): its new mtime, not its size, tells the
    cache that the remembered digest is stale."""
    cache = tmp_path / CACHE_NAME
    scan = _write(tmp_path / "000000.bin", b"\x01" * 4096, age_seconds=3600)
    first = ContentHashes(cache)
    old = first.digest(scan)
    first.save()
    _write(scan, b"\x02" * 4096, age_seconds=1800)
    rewritten = ContentHashes(cache)
    new = rewritten.digest(scan)
    assert new == content_digest(scan) != old
    assert rewritten.computed == 1


def test_a_settled_file_is_read_once_and_a_racily_recent_one_every_time(tmp_path):
    """A file older than RACY_SECONDS is hashed once and then taken from the cache; one modified just
    now may still be written within the same mtime tick, so its digest is not saved and the next run
    reads it again."""
    cache = tmp_path / CACHE_NAME
    settled = _write(tmp_path / "settled.bin", b"settled points", age_seconds=3600)
    recent = _write(tmp_path / "recent.bin", b"points still being written", age_seconds=0)
    first = ContentHashes(cache)
    digests = {path: first.digest(path) for path in (settled, recent)}
    first.save()
    assert first.computed == 2 and time.time() - recent.stat().st_mtime < RACY_SECONDS

    again = ContentHashes(cache)
    assert again.digest(settled) == digests[settled] and again.computed == 0
    assert again.digest(recent) == digests[recent] and again.computed == 1
