"""Reading checkpoints and weights files, and the SHA-1 that identifies a file in manifests.

Every checkpoint, bundle and weights file is read by `read_checkpoint`: torch's weights-only
unpickler (a downloaded file cannot run code), the size its zip entries inflate to checked from the
zip directory first (a small file cannot ask for gigabytes), and one error type that names the path
and what was expected. What a file must hold (a state_dict, a matcher_config, a bundle format) is
checked by its reader against a schema of `Entry`s, which raises the same CheckpointError.
"""

from __future__ import annotations

import math
import pickle
import re
import zipfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import torch

T = TypeVar("T")

# The most a file's zip entries may inflate to. torch.save writes a zip whose entries torch.load
# inflates whole into memory, so a 2 MB file of deflated zeros asks for 2 GB before any of its
# contents is checked. The largest file the configs in conf/ make is a backbone_kitti training
# checkpoint (30 M float32 parameters and Adam's two moments: about 370 MB); the largest networks
# the bundle bounds of dfgat.weights allow fit a float16 bundle under it too.
MAX_INFLATED_BYTES = 1 << 30
# the dtypes of a weight; the one integer tensor a network's state_dict holds is BatchNorm's count of
# the batches it trained on (a 0-d int64, unused in eval mode), named by this suffix
WEIGHT_DTYPES = (torch.float16, torch.float32, torch.float64)
BATCH_COUNTER = "num_batches_tracked"


class CheckpointError(ValueError):
    """A checkpoint that cannot be used, with the path and what was expected."""


def _inflated_size(path: Path, what: str) -> int:
    """The bytes a zip file's entries inflate to, summed from its zip directory (nothing is inflated);
    0 for a file that is no zip (torch's legacy format: read as it lies, no larger than the file)."""
    if not zipfile.is_zipfile(path):
        return 0
    try:
        with zipfile.ZipFile(path) as archive:
            return sum(entry.file_size for entry in archive.infolist())
    except (zipfile.BadZipFile, ValueError) as error:
        raise CheckpointError(f"{path}: not a readable {what} (its zip directory: {error})") from error


def read_checkpoint(path: str | Path, what: str = "checkpoint", map_location: str = "cpu") -> Any:
    """torch.load with the weights-only unpickler; a missing, truncated or foreign file, or one whose
    zip entries inflate to more than MAX_INFLATED_BYTES, raises CheckpointError naming the path and
    `what` was expected."""
    path = Path(path).expanduser()
    if not path.is_file():
        raise CheckpointError(f"{path}: no such {what}")
    inflated = _inflated_size(path, what)
    if inflated > MAX_INFLATED_BYTES:
        raise CheckpointError(
            f"{path}: refused: its zip entries inflate to {inflated / 2**20:,.0f} MiB, more than the "
            f"{MAX_INFLATED_BYTES / 2**20:,.0f} MiB a {what} may hold"
        )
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


# what a person reads in a record (a bundle's metadata, printed as JSON by `python -m dfgat.weights show`)
PLAIN_VALUES = (str, int, float, bool, type(None))


def _state_problem(state: Any) -> str | None:
    """What is wrong with a state_dict read from a file (None: nothing): a tensor that is no weight
    (an integer, bool or complex dtype, sparse) or holds NaN or infinity loads without complaint and
    ends as a pose the matcher never computed, so each is refused by name."""
    if not isinstance(state, Mapping) or not all(
        isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in state.items()
    ):
        return "expected a state_dict (a mapping of parameter names to tensors)"
    for name, tensor in state.items():
        if name.endswith(BATCH_COUNTER):
            if tensor.dtype != torch.int64 or tensor.dim() != 0:
                return (
                    f"tensor {name} is {tensor.dtype} {tuple(tensor.shape)}; expected a 0-d int64 (a count)"
                )
            continue
        if tensor.layout != torch.strided or tensor.dtype not in WEIGHT_DTYPES:
            layout = "" if tensor.layout == torch.strided else f" {tensor.layout}"
            return f"tensor {name} is {tensor.dtype}{layout}; expected dense float16, float32 or float64"
        if not bool(torch.isfinite(tensor).all()):
            return f"tensor {name} holds NaN or infinite values; expected finite weights"
    return None


def _record_problem(record: Any) -> str | None:
    if not isinstance(record, Mapping):
        return "expected a mapping"
    for key, value in record.items():
        if not isinstance(key, str) or not isinstance(value, PLAIN_VALUES):
            return f"item {key!r} holds a {type(value).__name__}; expected text, a number, true/false or null"
    return None


@dataclass(frozen=True)
class Entry:
    """What one entry of a file must be, by `kind`:
    "whole" (an int, not a bool) or "number" (a finite int or float): between `low` and `high`
        (inclusive; None: open);
    "wholes": a list of at most `longest` whole numbers between `low` and `high`, None items too where
        `gaps` (a top-k of None: full attention), or one whole number where `single` (one for all);
    "text": a str, one of `choices` where it names some;
    "mapping": any mapping; "record": a mapping of names to text, numbers, true/false or null;
    "state": a state_dict of finite float16, float32 or float64 tensors (BatchNorm's 0-d int64 batch
        counts excepted)."""

    kind: str
    low: float | None = None
    high: float | None = None
    longest: int | None = None
    gaps: bool = False
    single: bool = False
    choices: tuple[str, ...] = ()

    def problem(self, value: Any) -> str | None:
        """What is wrong with `value` (None: nothing)."""
        if self.kind == "mapping":
            return None if isinstance(value, Mapping) else "expected a mapping"
        if self.kind == "record":
            return _record_problem(value)
        if self.kind == "state":
            return _state_problem(value)
        if self.kind == "text":
            if not isinstance(value, str):
                return "expected text"
            if self.choices and value not in self.choices:
                return f"expected one of {', '.join(self.choices)}"
            return None
        if self.kind == "wholes":
            return self._wholes_problem(value)
        return self._number_problem(value, whole=self.kind == "whole")

    def _bounds(self) -> str:
        bounds = []
        if self.low is not None:
            bounds.append(f">= {self.low:g}")
        if self.high is not None:
            bounds.append(f"<= {self.high:g}")
        return " and ".join(bounds)

    def _number_problem(self, value: Any, whole: bool) -> str | None:
        if isinstance(value, bool) or not isinstance(value, int if whole else (int, float)):
            return "expected a whole number" if whole else "expected a number"
        if isinstance(value, float) and not math.isfinite(value):
            return "expected a finite number"
        if self.low is not None and value < self.low or self.high is not None and value > self.high:
            return f"expected {'whole ' if whole else ''}number {self._bounds()}"
        return None

    def _wholes_problem(self, value: Any) -> str | None:
        if self.single and isinstance(value, int) and not isinstance(value, bool):
            return self._number_problem(value, whole=True)
        item = f"{'null or ' if self.gaps else ''}whole number {self._bounds()}".rstrip()
        listed = isinstance(value, Sequence) and not isinstance(value, str)  # an OmegaConf list too
        if not listed or self.longest is not None and len(value) > self.longest:
            most = f"at most {self.longest} items, each " if self.longest is not None else "items, each "
            return f"expected a list of {most}{item}" + (" (or one whole number)" if self.single else "")
        for index, number in enumerate(value):
            if not (number is None and self.gaps) and self._number_problem(number, whole=True):
                return f"item {index}={number!r}: expected {item}"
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
            # a mapping is named, not shown: the problem names the item inside it
            shown = "" if isinstance(value, Mapping) else f"={value!r}"[:61]
            raise CheckpointError(f"{path}: entry {where}{key}{shown}: {problem}")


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
