"""Reading checkpoints and weights files, and the SHA-1 that identifies a file in manifests.

Every checkpoint, bundle and weights file is read by `read_checkpoint`: torch's weights-only
unpickler (a downloaded file cannot run code) and one error type that names the path and what was
expected. What a file must hold (a state_dict, a matcher_config, a bundle format) is checked by its
reader, which raises the same CheckpointError.
"""

from __future__ import annotations

import hashlib
import math
import pickle
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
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
    except pickle.UnpicklingError as error:
        code = re.search(r"GLOBAL ([\w.]+)", str(error))
        if code is None:
            raise CheckpointError(
                f"{path}: not a readable {what} ({' '.join(str(error).split())})"
            ) from error
        raise CheckpointError(
            f"{path}: refused: it holds a pickled Python object ({code.group(1)}) that would run code "
            f"when loaded; a {what} holds tensors and plain values only"
        ) from error
    except Exception as error:  # a truncated or foreign file raises any of several types
        raise CheckpointError(f"{path}: not a readable {what} ({' '.join(str(error).split())})") from error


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


@dataclass(frozen=True)
class Entry:
    """What one entry of a file must be: `kind` "whole" (an int, not a bool), "number" (a finite int
    or float), "text", "mapping" or "state" (a mapping of names to tensors); numbers between
    `low` and `high` (inclusive; None: open)."""

    kind: str
    low: float | None = None
    high: float | None = None

    def problem(self, value: Any) -> str | None:
        """What is wrong with `value` (None: nothing)."""
        if self.kind == "mapping":
            return None if isinstance(value, Mapping) else "expected a mapping"
        if self.kind == "text":
            return None if isinstance(value, str) else "expected text"
        if self.kind == "state":
            if not isinstance(value, Mapping) or not all(
                isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in value.items()
            ):
                return "expected a state_dict (a mapping of parameter names to tensors)"
            return None
        whole = self.kind == "whole"
        if isinstance(value, bool) or not isinstance(value, int if whole else (int, float)):
            return "expected a whole number" if whole else "expected a number"
        if not math.isfinite(value):
            return "expected a finite number"
        if self.low is not None and value < self.low or self.high is not None and value > self.high:
            bounds = []
            if self.low is not None:
                bounds.append(f">= {self.low:g}")
            if self.high is not None:
                bounds.append(f"<= {self.high:g}")
            return f"expected {'whole ' if whole else ''}number {' and '.join(bounds)}"
        return None


def check_entries(
    path: str | Path,
    record: Mapping[str, Any],
    schema: Mapping[str, Entry],
    where: str = "",
    closed: bool = False,
) -> None:
    """CheckpointError naming the file and the first entry of `record` that `schema` refuses (an
    entry the schema names and the record lacks is the caller's to require); `closed`: an entry the
    schema does not name is refused too. `where` prefixes the entry names (e.g. "inference.")."""
    for key, value in record.items():
        rule = schema.get(key)
        if rule is None:
            if closed:
                raise CheckpointError(
                    f"{path}: entry {where}{key}: not one dfgat knows (expected {', '.join(schema)})"
                )
            continue
        problem = rule.problem(value)
        if problem is not None:
            shown = f"{value!r}" if not isinstance(value, Mapping) else type(value).__name__
            raise CheckpointError(f"{path}: entry {where}{key}={shown[:60]}: {problem}")


def check_state_dict(path: str | Path, entry: str, state: Mapping[str, Any], model: torch.nn.Module) -> None:
    """CheckpointError naming the file, the entry and its first parameters that do not fit `model`
    (missing, unexpected or of another shape), before any of them is loaded."""
    expected = model.state_dict()
    missing = [name for name in expected if name not in state]
    unexpected = [name for name in state if name not in expected]
    misshapen = [
        f"{name} {tuple(state[name].shape)} for {tuple(tensor.shape)}"
        for name, tensor in expected.items()
        if name in state and tuple(state[name].shape) != tuple(tensor.shape)
    ]
    for problems, what in (
        (missing, "lacks"),
        (unexpected, "has parameters its config does not"),
        (misshapen, "has the shapes"),
    ):
        if problems:
            more = f" and {len(problems) - 3} more" if len(problems) > 3 else ""
            raise CheckpointError(
                f"{path}: entry {entry} {what} {', '.join(problems[:3])}{more} (the model its config records)"
            )


def file_sha1(path: str | Path) -> str:
    """The SHA-1 of a file's bytes (hex), read in 1 MiB blocks."""
    digest = hashlib.sha1()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()
