"""From one scan to its described scan (`DescribedScan`): voxelise, run the backbone, select the
keypoints and compute what every matcher encoder reads. Inference describes each scan once; the
training cache (`dfgat.pipelines.training_cache`) stores the scans it describes."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch
from scipy.spatial import cKDTree

from dfgat.data.described_scan import DescribedScan
from dfgat.geometry.features import fpfh_features
from dfgat.geometry.registration import voxel_downsample
from dfgat.models.backbone import KPConvBackbone
from dfgat.models.keypoints import select_keypoints


@dataclass
class DescriptionSettings:
    """How many keypoints a scan keeps (`num_keypoints`, the best scored after non-maximum suppression
    within `keypoint_radius` metres) and how many raw points each keypoint's patch holds."""

    num_keypoints: int = 256
    keypoint_radius: float = 0.9
    patch_size: int = 32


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


def describe_scan(
    backbone: KPConvBackbone,
    scan_xyz: np.ndarray,
    settings: DescriptionSettings,
    device: torch.device | str = "cpu",
    needs: frozenset[str] | set[str] | None = None,
    timings: dict[str, float] | None = None,
    keep_dense: bool = False,
) -> DescribedScan:
    """One scan (N, 3), as the backbone should see it -> its described scan (keypoints and what every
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
    return DescribedScan(
        xyz=keypoints.astype(np.float32),
        scores=described["scores"][keep].astype(np.float32),
        descriptors=described["descriptors"][keep].astype(np.float32),
        fpfh=fpfh.astype(np.float32),
        patches=patches,
        global_feature=described["global_feature"].astype(np.float32),
        dense_points=points if keep_dense else None,
        dense_descriptors=described["descriptors"] if keep_dense else None,
        dense_scores=described["scores"] if keep_dense else None,
    )


def resolve_device(name: str | torch.device) -> torch.device:
    """'cpu', 'cuda', 'cuda:1', ... -> torch.device; a GPU that is not there is refused by name."""
    try:
        device = torch.device(name)
    except RuntimeError as error:
        raise ValueError(
            f"device={name!r}: not a device name ({error}); expected cpu, cuda or cuda:N"
        ) from error
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(
            f"device={name!r}: this torch build sees no CUDA GPU (torch {torch.__version__}); use cpu"
        )
    if device.type == "cuda" and device.index is not None and device.index >= torch.cuda.device_count():
        raise ValueError(f"device={name!r}: only {torch.cuda.device_count()} CUDA device(s) visible")
    return device


def encoder_needs(encoder: torch.nn.Module) -> set[str]:
    """The optional cache arrays ('fpfh', 'patches') an encoder reads: the others are not computed."""
    needs = set(getattr(encoder, "input_dims", {})) & {"fpfh", "patches"}
    if getattr(encoder, "name", "") == "pointnet":
        needs.add("patches")
    return needs
