"""The keypoint cache's entries: the on-disk layout stays the one earlier caches were written in."""

from __future__ import annotations

import numpy as np
import pytest

from dfgat.data.described_scan import DescribedScan
from dfgat.data.keypoint_cache import ARRAYS, CacheEntry, KeypointCache, KeypointCacheError


def arrays(count: int = 5) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    return {
        "xyz": rng.normal(size=(count, 3)).astype(np.float32),
        "scores": rng.uniform(size=count).astype(np.float32),
        "descriptors": rng.normal(size=(count, 8)).astype(np.float32),
        "fpfh": rng.uniform(size=(count, 33)).astype(np.float32),
        "patches": rng.normal(size=(count, 4, 3)).astype(np.float32),
        "global_feature": rng.normal(size=16).astype(np.float32),
        "rotation": np.eye(4),
    }


def test_an_entry_is_a_described_scan_and_keeps_its_file_layout(tmp_path):
    cache = KeypointCache.create(tmp_path, {"checkpoint_sha1": "abc"})
    entry = CacheEntry(sequence=3, frame=7, heading=1, **arrays())
    assert isinstance(entry, DescribedScan)
    cache.write(entry)
    with np.load(cache.entry_path(3, 7, 1)) as archive:
        assert sorted(archive.files) == sorted(("source", *ARRAYS))
    back = cache.read(3, 7, 1)
    assert (back.sequence, back.frame, back.heading) == (3, 7, 1) and back.dense_points is None
    for name, value in arrays().items():
        np.testing.assert_array_equal(getattr(back, name), value)


def test_an_entry_written_before_the_described_scan_type_still_reads(tmp_path):
    """The layout of caches already on disk: the source SHA-1 and the seven arrays, by name."""
    cache = KeypointCache.create(tmp_path, {"checkpoint_sha1": "abc"})
    np.savez(cache.entry_path(0, 2, 0), source=np.array("abc"), **arrays())
    np.testing.assert_array_equal(cache.read(0, 2, 0).rotation, np.eye(4))
    np.savez(cache.entry_path(0, 3, 0), source=np.array("other"), **arrays())
    with pytest.raises(KeypointCacheError, match="stale entry"):
        cache.read(0, 3, 0)
