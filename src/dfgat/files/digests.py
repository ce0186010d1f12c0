"""The digests every fingerprint is made of, in one place: a file's bytes (`file_sha1`, for weights,
poses and pairs files a record names) and a JSON-able value (`json_sha1`, for settings and lists of
other digests). Scans, read often, have their own fast and remembered digest (`content_hash`)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any


def file_sha1(path: str | Path) -> str:
    """The SHA-1 of a file's bytes (hex), read in 1 MiB blocks."""
    digest = hashlib.sha1()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def json_sha1(value: Any, digits: int) -> str:
    """The first `digits` hex digits of the SHA-1 of `value` as JSON with sorted keys: the same value
    gives the same digest in every run and on every machine."""
    return hashlib.sha1(json.dumps(value, sort_keys=True).encode()).hexdigest()[:digits]
