"""The per-frame keypoint cache the matcher trains on: one file per (sequence, frame, heading).

Each entry holds what every encoder needs, computed by one backbone on the scan turned to one
heading about its sensor: keypoint xyz, detection scores, descriptors, 33-d FPFH (normals oriented
towards the sensor), the k nearest raw points around each keypoint (relative coordinates, for a
PointNet encoder) and the backbone's global max-pooled feature. Heading 0 is the scan as recorded.

The matcher needs rotated copies because a descriptor computed on an unrotated scan does not match
one computed on a rotated scan unless the backbone is rotation invariant (KPConv is not): rotating
only the cached xyz would train on something the test never shows.

`manifest.json` records the checkpoint (its SHA-1) and the extraction settings; every entry records
the checkpoint too, so entries of two checkpoints are never mixed.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dfgat.data.described_scan import DescribedScan
from dfgat.files.atomic import atomic_output, atomic_write_text
from dfgat.files.settings import describe_differences, settings_differences

MANIFEST = "manifest.json"
ARRAYS = ("xyz", "scores", "descriptors", "fpfh", "patches", "global_feature", "rotation")


def _only_more(stored: Any, requested: Any) -> bool:
    """Whether `requested` headings per split ask for at least as many as `stored` for every split."""
    if not isinstance(stored, dict) or not isinstance(requested, dict):
        return False
    return all(int(requested.get(split, 0)) >= int(count) for split, count in stored.items())


class KeypointCacheError(ValueError):
    """A cache that belongs to another checkpoint or other settings, or a damaged entry."""


@dataclass(kw_only=True)
class CacheEntry(DescribedScan):
    """One frame at one heading: the scan turned by `rotation` about its sensor, described.

    sequence, frame: the recorded scan; heading: which of its cached turns (0 = as recorded);
    rotation: (4, 4) the turn applied to the recorded scan (points_rotated = R points), so xyz is in
    the rotated scan's frame. The described arrays are those of `DescribedScan`.
    """

    sequence: int
    frame: int
    heading: int
    rotation: np.ndarray


class KeypointCache:
    """A folder of entries under one manifest: `KeypointCache.create(dir, manifest)` for writing,
    `KeypointCache.open(dir)` for reading."""

    def __init__(self, directory: Path, manifest: dict[str, Any]):
        self.directory = Path(directory)
        self.manifest = manifest

    @property
    def source(self) -> str:
        return self.manifest["checkpoint_sha1"]

    @classmethod
    def create(
        cls, directory: str | Path, manifest: dict[str, Any], overwrite: bool = False
    ) -> KeypointCache:
        """Start or resume a cache; refuse one made by another checkpoint or with other settings."""
        directory = Path(directory)
        path = directory / MANIFEST
        if path.is_file() and not overwrite:
            existing = json.loads(path.read_text())
            # the policy: refuse (extraction is costly); where the checkpoint lies may change
            differences = settings_differences(existing, manifest)
            differences.pop("checkpoint_path", None)
            if set(differences) == {"headings"} and _only_more(*differences["headings"]):
                # more headings per frame extend the cache: heading k's turn does not depend on how
                # many there are, so the entries already there are kept
                differences = {}
            if differences:
                raise KeypointCacheError(
                    f"{directory}: this keypoint cache was extracted from checkpoint {existing.get('checkpoint_path')} "
                    f"(sha1 {str(existing.get('checkpoint_sha1'))[:12]}) with other settings: "
                    f"{describe_differences(differences)}. Extract into another cache_dir, or pass "
                    "overwrite=true to replace it."
                )
        elif path.is_file() and overwrite:
            for old in directory.glob("*.npz"):
                old.unlink()
        directory.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, json.dumps(manifest, indent=2, sort_keys=True))
        return cls(directory, manifest)

    @classmethod
    def open(cls, directory: str | Path) -> KeypointCache:
        directory = Path(directory)
        path = directory / MANIFEST
        if not path.is_file():
            raise KeypointCacheError(
                f"{directory}: no keypoint cache here (no {MANIFEST}); build it with `dfgat-extract`"
            )
        return cls(directory, json.loads(path.read_text()))

    def entry_path(self, sequence: int, frame: int, heading: int) -> Path:
        return self.directory / f"{sequence:02d}_{frame:06d}_h{heading}.npz"

    def has(self, sequence: int, frame: int, heading: int) -> bool:
        return self.entry_path(sequence, frame, heading).is_file()

    def write(self, entry: CacheEntry) -> None:
        """Atomic: a kill leaves either the whole entry or none of it."""
        path = self.entry_path(entry.sequence, entry.frame, entry.heading)
        with atomic_output(path, "wb") as handle:
            np.savez(handle, source=np.array(self.source), **{name: getattr(entry, name) for name in ARRAYS})

    def read(self, sequence: int, frame: int, heading: int) -> CacheEntry:
        path = self.entry_path(sequence, frame, heading)
        if not path.is_file():
            raise KeypointCacheError(
                f"{path}: missing from the keypoint cache (sequence {sequence:02d}, frame {frame}, heading {heading}); "
                "run `dfgat-extract` for this pair list"
            )
        try:
            with np.load(path, allow_pickle=False) as archive:
                if str(archive["source"]) != self.source:
                    raise KeypointCacheError(
                        f"{path}: extracted from checkpoint sha1 {str(archive['source'])[:12]}, but the cache "
                        f"manifest names {self.source[:12]}: stale entry; re-run `dfgat-extract overwrite=true`"
                    )
                arrays = {name: archive[name] for name in ARRAYS}
        except (OSError, ValueError, KeyError) as error:
            if isinstance(error, KeypointCacheError):
                raise
            raise KeypointCacheError(
                f"{path}: damaged cache entry ({error}); delete it and re-run `dfgat-extract`"
            ) from error
        return CacheEntry(sequence=sequence, frame=frame, heading=heading, **arrays)
