"""Reading checkpoints and weights files, and the SHA-1 that identifies a file in manifests.

Every checkpoint, bundle and weights file is read by `read_checkpoint`: torch's weights-only
unpickler (a downloaded file cannot run code) and one error type that names the path and what was
expected. What a file must hold (a state_dict, a matcher_config, a bundle format) is checked by its
reader, which raises the same CheckpointError.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import torch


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


def file_sha1(path: str | Path) -> str:
    """The SHA-1 of a file's bytes (hex), read in 1 MiB blocks."""
    digest = hashlib.sha1()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()
