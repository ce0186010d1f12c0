"""Reading checkpoints and weights files, and the SHA-1 that identifies a file in manifests.

Every checkpoint, bundle and weights file is read by `read_checkpoint`: torch's weights-only
unpickler (a downloaded file cannot run code) and one error type that names the path and what was
expected. What a file must hold (a state_dict, a matcher_config, a bundle format) is checked by its
reader, which raises the same CheckpointError.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

import torch

T = TypeVar("T")


class CheckpointError(ValueError):
    """A checkpoint that cannot be used, with the path and what was expected."""


def read_checkpoint(path: str | Path, what: str = "checkpoint", map_location: str = "cpu") -> Any:
    """torch.load with the weights-only unpickler; a missing, truncated or foreign file raises
    CheckpointError naming the path and `what` was expected."""
    path = Path(path).expanduser()
    if not path.is_file():
        raise CheckpointError(f"{path}: no such {what}")
    try:
        return torch.load(path, map_location=map_location, weights_only=True)
    except Exception as error:  # a truncated or foreign file raises any of several types
        raise CheckpointError(f"{path}: not a readable {what} ({error})") from error


def require_keys(path: str | Path, record: Any, keys: Sequence[str], what: str) -> None:
    """CheckpointError naming the file and the missing entries unless `record` is a dict holding `keys`."""
    if not isinstance(record, dict):
        raise CheckpointError(f"{path}: holds a {type(record).__name__}, not a {what}")
    missing = [key for key in keys if key not in record]
    if missing:
        raise CheckpointError(f"{path}: this {what} lacks {missing} (it holds {sorted(record)})")


def build_recorded(path: str | Path, factory: Callable[..., T], config: Any, what: str) -> T:
    """`factory(**config)` for a config read from a file; a config the factory refuses (an unknown or
    missing argument, a bad value) raises CheckpointError naming the file and the entry."""
    if not isinstance(config, Mapping):
        raise CheckpointError(f"{path}: its {what} is a {type(config).__name__}, expected a mapping")
    try:
        return factory(**config)
    except (TypeError, ValueError, KeyError) as error:
        raise CheckpointError(
            f"{path}: its {what} is not valid ({error}); it records {dict(config)}"
        ) from error


def file_sha1(path: str | Path) -> str:
    """The SHA-1 of a file's bytes (hex), read in 1 MiB blocks."""
    digest = hashlib.sha1()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()
