"""From scans to the keypoint cache: run the backbone on every frame a pair list uses, at a few
headings, and keep the top keypoints with everything the matcher's encoders need."""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from scipy.spatial import cKDTree

from dfgat.checkpoints import file_sha1
from dfgat.data.folder_lock import holds_folder_lock
from dfgat.data.keypoint_cache import CacheEntry, KeypointCache
from dfgat.data.kitti import KittiOdometry
from dfgat.data.pairs import Pair
from dfgat.data.transforms import PairAugmentation
from dfgat.geometry.features import fpfh_features
from dfgat.geometry.registration import voxel_downsample
from dfgat.geometry.se3 import apply
from dfgat.models.backbone import KPConvBackbone
from dfgat.models.keypoints import select_keypoints


@dataclass
class ExtractionSettings:
    num_keypoints: int = 256
    keypoint_radius: float = 0.9
    patch_size: int = 32
    yaw_range_deg: float = 180.0
    roll_pitch_range_deg: float = 2.0
    seed: int = 0


@torch.no_grad()
def describe_voxels(
    backbone: KPConvBackbone, points: np.ndarray, device: torch.device | str = "cpu"
) -> dict[str, np.ndarray]:
    """Voxelised points (V, 3) -> per-point descriptors (V, D), scores (V,), raw features (V, D) and
    the global feature (G,), as NumPy arrays."""
    features, pyramid = backbone.prepare_batch(points, [len(points)])
    outputs = backbone(features.to(device), [level.to(device) for level in pyramid])
    result = {k: v.float().cpu().numpy() for k, v in outputs.items()}
    result["global_feature"] = result["global_feature"][0]
    return result


def heading_rotation(settings: ExtractionSettings, sequence: int, frame: int, heading: int) -> np.ndarray:
    """(4, 4): identity for heading 0, else a seeded random turn about the sensor."""
    if heading == 0:
        return np.eye(4)
    turn = PairAugmentation(
        yaw_range_deg=settings.yaw_range_deg, roll_pitch_range_deg=settings.roll_pitch_range_deg
    )
    return turn.random_rotation(np.random.default_rng([settings.seed, sequence, frame, heading]))


def entry_from_scan(
    backbone: KPConvBackbone,
    scan_xyz: np.ndarray,
    settings: ExtractionSettings,
    device: torch.device | str = "cpu",
    needs: frozenset[str] | set[str] | None = None,
    timings: dict[str, float] | None = None,
    sequence: int = -1,
    frame: int = -1,
    heading: int = 0,
    rotation: np.ndarray | None = None,
    keep_dense: bool = False,
) -> CacheEntry:
    """One scan (N, 3), as the backbone should see it -> its cache entry (keypoints and what every
    encoder reads). `needs` limits the optional arrays to those an encoder reads ('fpfh',
    'patches'; default both; the others are filled with zeros); `timings` receives seconds per
    stage (voxelise, backbone, keypoints, fpfh, patches); `keep_dense` keeps every voxelised point
    and its descriptor in the entry (for registration's fine stage)."""
    timings = {} if timings is None else timings
    start = time.perf_counter()
    points = voxel_downsample(scan_xyz, backbone.first_voxel_size)
    timings["voxelise"] = time.perf_counter() - start
    described = describe_voxels(backbone, points, device)
    timings["backbone"] = time.perf_counter() - start - timings["voxelise"]
    start = time.perf_counter()
    keep = (
        select_keypoints(
            points,
            described["features"],
            described["scores"],
            radius=settings.keypoint_radius,
            num_keypoints=settings.num_keypoints,
        )
        .cpu()
        .numpy()
    )
    keypoints = points[keep]
    timings["keypoints"] = time.perf_counter() - start
    needs = {"fpfh", "patches"} if needs is None else set(needs)
    start = time.perf_counter()
    if "fpfh" in needs:
        # FPFH on the voxelised cloud the backbone saw (its voxel sets the radii); a turn about the
        # sensor leaves it at the origin, where the normals are oriented
        fpfh = fpfh_features(points, backbone.first_voxel_size, indices=keep)
    else:
        fpfh = np.zeros((len(keep), 33), dtype=np.float32)
    timings["fpfh"] = time.perf_counter() - start
    start = time.perf_counter()
    if "patches" in needs:
        _, neighbours = cKDTree(scan_xyz).query(keypoints, k=settings.patch_size)
        patches = (scan_xyz[neighbours] - keypoints[:, None, :]).astype(np.float32)
    else:
        patches = np.zeros((len(keep), settings.patch_size, 3), dtype=np.float32)
    timings["patches"] = time.perf_counter() - start
    return CacheEntry(
        sequence=sequence,
        frame=frame,
        heading=heading,
        xyz=keypoints.astype(np.float32),
        scores=described["scores"][keep].astype(np.float32),
        descriptors=described["descriptors"][keep].astype(np.float32),
        fpfh=fpfh.astype(np.float32),
        patches=patches,
        global_feature=described["global_feature"].astype(np.float32),
        rotation=(np.eye(4) if rotation is None else rotation).astype(np.float64),
        dense_points=points if keep_dense else None,
        dense_descriptors=described["descriptors"] if keep_dense else None,
        dense_scores=described["scores"] if keep_dense else None,
    )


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
    return entry_from_scan(
        backbone,
        rotated,
        settings,
        device,
        sequence=sequence,
        frame=frame,
        heading=heading,
        rotation=rotation,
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
