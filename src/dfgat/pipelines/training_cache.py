"""From scans to the keypoint cache the matcher trains on (dfgat-extract): describe every frame a
pair list uses (`dfgat.pipelines.describe`), at a few headings, and store the entries."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from dfgat.data.folder_lock import holds_folder_lock
from dfgat.data.keypoint_cache import CacheEntry, KeypointCache
from dfgat.data.kitti import KittiOdometry
from dfgat.data.pairs import Pair
from dfgat.data.transforms import PairAugmentation
from dfgat.files.digests import file_sha1
from dfgat.geometry.se3 import apply
from dfgat.models.backbone import KPConvBackbone
from dfgat.pipelines.describe import DescriptionSettings, describe_scan


@dataclass
class ExtractionSettings(DescriptionSettings):
    """How the cache's scans are described (DescriptionSettings), and the seeded turns of the
    headings other than 0: yaw up to `yaw_range_deg`, roll and pitch up to `roll_pitch_range_deg`."""

    yaw_range_deg: float = 180.0
    roll_pitch_range_deg: float = 2.0
    seed: int = 0


def heading_rotation(settings: ExtractionSettings, sequence: int, frame: int, heading: int) -> np.ndarray:
    """(4, 4): identity for heading 0, else a seeded random turn about the sensor."""
    if heading == 0:
        return np.eye(4)
    turn = PairAugmentation(
        yaw_range_deg=settings.yaw_range_deg, roll_pitch_range_deg=settings.roll_pitch_range_deg
    )
    return turn.random_rotation(np.random.default_rng([settings.seed, sequence, frame, heading]))


def extract_entry(
    backbone: KPConvBackbone,
    scan_xyz: np.ndarray,
    rotation: np.ndarray,
    settings: ExtractionSettings,
    sequence: int,
    frame: int,
    heading: int,
    device: torch.device | str = "cpu",
) -> CacheEntry:
    """The cache entry of one scan (N, 3) turned by `rotation` (4, 4)."""
    rotated = apply(rotation, scan_xyz.astype(np.float64)).astype(np.float32)
    described = describe_scan(backbone, rotated, settings, device)
    return CacheEntry(
        **vars(described),
        sequence=sequence,
        frame=frame,
        heading=heading,
        rotation=rotation.astype(np.float64),
    )


def frames_to_extract(
    pair_lists: Mapping[str, list[Pair]], headings: Mapping[str, int]
) -> list[tuple[int, int, int]]:
    """Every (sequence, frame, heading) that the pair lists use, each split with its heading count."""
    wanted: dict[tuple[int, int], int] = {}
    for split, pairs in pair_lists.items():
        count = int(headings.get(split, 1))
        for pair in pairs:
            for frame in (pair.ref_frame, pair.src_frame):
                key = (pair.sequence, frame)
                wanted[key] = max(wanted.get(key, 0), count)
    return sorted((s, f, h) for (s, f), count in wanted.items() for h in range(count))


@holds_folder_lock("cache_dir", "dfgat-extract")
def build_cache(
    dataset_root: str | Path,
    pair_lists: Mapping[str, list[Pair]],
    backbone: KPConvBackbone,
    checkpoint_path: str | Path,
    cache_dir: str | Path,
    settings: ExtractionSettings,
    headings: Mapping[str, int],
    protocol_fingerprint: str,
    overwrite: bool = False,
    progress: bool = True,
    device: torch.device | str = "cpu",
) -> dict[str, int | str]:
    """Write every missing entry (a killed run resumes: finished entries are kept). Holds the cache
    folder's lock meanwhile: a second extraction into it fails fast by name."""
    from tqdm import tqdm

    manifest = {
        "checkpoint_path": str(Path(checkpoint_path).resolve()),
        "checkpoint_sha1": file_sha1(checkpoint_path),
        "backbone_config": backbone.config,
        "settings": vars(settings),
        "headings": dict(headings),
        "protocol_fingerprint": protocol_fingerprint,
    }
    cache = KeypointCache.create(cache_dir, manifest, overwrite=overwrite)
    dataset = KittiOdometry(dataset_root)
    wanted = frames_to_extract(pair_lists, headings)
    todo = [key for key in wanted if not cache.has(*key)]
    backbone = backbone.to(device).eval()
    # entries come sorted by frame, so each scan is read once for all its headings
    loaded_key, scan = None, None
    for sequence, frame, heading in tqdm(todo, desc="keypoints", unit="scan", disable=not progress):
        if loaded_key != (sequence, frame):
            loaded_key, scan = (sequence, frame), dataset[sequence].read_scan(frame).xyz
        rotation = heading_rotation(settings, sequence, frame, heading)
        cache.write(extract_entry(backbone, scan, rotation, settings, sequence, frame, heading, device))
    return {
        "cache_dir": str(cache.directory),
        "entries": len(wanted),
        "written": len(todo),
        "reused": len(wanted) - len(todo),
    }
