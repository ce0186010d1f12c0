"""Content hashes of data files (scans, checkpoints), fast and remembered between runs.

Names and sizes do not tell a rewritten scan from the one a ground truth was computed on (the same
points moved 3 m have the same size), so whatever rests on a file's content records a hash of its
bytes. Hashing every scan on every resume would be slow on a real drive, so the digests are kept in a
cache file keyed by (path, size, mtime_ns): a file whose size and modification time did not change is
not read again.

    hashes = ContentHashes(pairs_dir / CACHE_NAME)
    digest = hashes.digest(scan)   # read only when new or touched since
    hashes.save()                  # atomically, and only when something was hashed
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from pathlib import Path

from dfgat.files.atomic import atomic_write_text

log = logging.getLogger(__name__)

CACHE_NAME = ".content_hashes.json"
CACHE_FORMAT = 1
# a file modified this recently may still be written within the same timestamp tick, so its digest is
# not cached (git's "racily clean" entries): the next run reads it again rather than trust its mtime
RACY_SECONDS = 2.0


def content_digest(path: str | Path) -> str:
    """BLAKE2b (64 bits, hex) of a file's bytes, read in 1 MiB blocks: several hundred MB/s on one
    core, and enough to tell a changed scan from its earlier version (not meant against forgery)."""
    digest = hashlib.blake2b(digest_size=8)
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


class ContentHashes:
    """Digests of files' bytes, remembered in the cache file `cache_path` by (resolved path, size,
    mtime_ns). `computed` counts the files actually read by this object."""

    def __init__(self, cache_path: str | Path):
        self.cache_path = Path(cache_path)
        self.computed = 0
        self._entries: dict[str, list] = self._load()
        self._racy: set[str] = set()  # hashed here, but too recently modified to be saved
        self._changed = False

    def _load(self) -> dict[str, list]:
        try:
            stored = json.loads(self.cache_path.read_text())
        except (OSError, ValueError):
            return {}  # none yet, or one a crash left unreadable: a cache, rebuilt as files are read
        if not isinstance(stored, dict) or stored.get("format") != CACHE_FORMAT:
            return {}
        entries = stored.get("files")
        return entries if isinstance(entries, dict) else {}

    def digest(self, path: str | Path) -> str:
        path = Path(path)
        status = path.stat()
        name = str(path.resolve())
        entry = self._entries.get(name)
        if entry is not None and entry[:2] == [status.st_size, status.st_mtime_ns]:
            return entry[2]
        digest = content_digest(path)
        self.computed += 1
        self._entries[name] = [status.st_size, status.st_mtime_ns, digest]
        if time.time() - status.st_mtime_ns / 1e9 > RACY_SECONDS:
            self._changed = True
        else:
            self._racy.add(name)
        return digest

    def save(self) -> None:
        """Write the cache when something new was hashed. A folder that cannot be written (shared,
        read-only data) keeps no cache: the next run hashes again, nothing else changes."""
        if not self._changed:
            return
        entries = {name: entry for name, entry in self._entries.items() if name not in self._racy}
        try:
            atomic_write_text(self.cache_path, json.dumps({"format": CACHE_FORMAT, "files": entries}))
        except OSError as error:
            log.debug("content hash cache %s not saved: %s", self.cache_path, error)
            return
        self._changed = False
