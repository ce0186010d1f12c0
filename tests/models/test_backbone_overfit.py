"""The mini backbone, trained with the circle + detection loss config, overfits one structured pair on a CPU."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hydra.utils import instantiate

from dfgat.geometry.neighbors import grid_subsample
from dfgat.geometry.se3 import apply, invert, make_transform, rotation_about_axes
from dfgat.losses.descriptor import correspondences
from dfgat.models.keypoints import select_keypoints
from helpers.configs import compose_config

VOXEL = 0.3
MAX_STEPS = 200  # bound on training steps; the inlier ratio is checked every CHECK_EVERY
CHECK_EVERY = 10


def _sample_rectangle(rng: np.random.Generator, corner, edge_u, edge_v, density: float) -> np.ndarray:
    """Uniform samples on the parallelogram corner + a edge_u + b edge_v, a, b in [0, 1]."""
    corner, edge_u, edge_v = (np.asarray(v, dtype=np.float64) for v in (corner, edge_u, edge_v))
    count = max(int(np.linalg.norm(np.cross(edge_u, edge_v)) * density), 1)
    a, b = rng.random((2, count, 1))
    return corner + a * edge_u + b * edge_v


def structured_scene(
    layout_seed: int, sampling_seed: int, extent: float = 20.0, density: float = 120.0
) -> np.ndarray:
    """A small street-like scene as surface samples (P, 3): rolling ground, boxes (buildings, cars),
    walls and poles. `layout_seed` fixes the geometry, `sampling_seed` the samples drawn on it, so two
    sampling seeds give two scans of the same scene."""
    layout, rng = np.random.default_rng(layout_seed), np.random.default_rng(sampling_seed)
    half = extent / 2
    ground = _sample_rectangle(rng, (-half, -half, 0), (extent, 0, 0), (0, extent, 0), density / 4)
    ground[:, 2] = 0.3 * np.sin(ground[:, 0] / 3.0) * np.cos(ground[:, 1] / 4.0)
    parts = [ground]
    for _ in range(10):  # yawed boxes: four walls and a roof each
        centre = layout.uniform(-half + 2, half - 2, 2)
        size = layout.uniform([0.8, 0.8, 0.8], [4.0, 3.0, 3.5])
        yaw = layout.uniform(0, np.pi)
        axis_u, axis_v = np.array([np.cos(yaw), np.sin(yaw), 0]), np.array([-np.sin(yaw), np.cos(yaw), 0])
        u, v, up = axis_u * size[0], axis_v * size[1], np.array([0, 0, size[2]])
        base = np.r_[centre, 0] - u / 2 - v / 2
        for corner, edge in ((base, u), (base, v), (base + u, v), (base + v, u)):
            parts.append(_sample_rectangle(rng, corner, edge, up, density))
        parts.append(_sample_rectangle(rng, base + up, u, v, density))
    for _ in range(12):  # poles: vertical cylinders
        centre, height, radius = layout.uniform(-half + 1, half - 1, 2), layout.uniform(2, 5), 0.15
        count = int(2 * np.pi * radius * height * density)
        theta, z = rng.uniform(0, 2 * np.pi, count), rng.uniform(0, height, count)
        parts.append(np.c_[centre[0] + radius * np.cos(theta), centre[1] + radius * np.sin(theta), z])
    return np.concatenate(parts)


def structured_pair(seed: int = 0, extent: float = 20.0):
    """-> src (N, 3), ref (M, 3) float32 voxelised at 0.3 m, transform (4, 4) float64 mapping src into ref."""
    transform = make_transform(rotation_about_axes(0.0, 0.0, math.radians(12.0)), np.array([1.3, -0.7, 0.1]))
    noise = np.random.default_rng(seed + 100)
    ref = structured_scene(seed, seed + 1, extent)
    src = apply(invert(transform), structured_scene(seed, seed + 2, extent))
    src = src + 0.02 * noise.standard_normal(src.shape)
    ref = ref + 0.02 * noise.standard_normal(ref.shape)
    return (
        grid_subsample(src.astype(np.float32), VOXEL),
        grid_subsample(ref.astype(np.float32), VOXEL),
        transform,
    )


def mutual_inlier_ratio(
    src_points: torch.Tensor,
    ref_points: torch.Tensor,
    src_descriptors: torch.Tensor,
    ref_descriptors: torch.Tensor,
    transform: torch.Tensor,
    inlier_radius: float,
) -> float:
    """Keypoints of both clouds (K, 3) / (L, 3) with descriptors (K, D) / (L, D), transform (4, 4) ->
    the fraction of mutual nearest neighbours in descriptor space within `inlier_radius` under the
    ground truth."""
    distance = torch.cdist(src_descriptors, ref_descriptors)
    forward, backward = distance.argmin(dim=1), distance.argmin(dim=0)
    mutual = torch.where(backward[forward] == torch.arange(len(forward)))[0]
    src_in_ref = src_points[mutual] @ transform[:3, :3].T + transform[:3, 3]
    residual = (src_in_ref - ref_points[forward[mutual]]).norm(dim=1)
    return (residual < inlier_radius).float().mean().item()


@pytest.fixture
def one_thread():
    """One intra-op thread: on a 2-core machine shared with other jobs, two OpenMP threads that wait
    for each other made the small per-point ops of this network 5-10x slower, not faster."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def test_mini_backbone_overfits_one_pair(one_thread):
    torch.manual_seed(0)
    src, ref, transform_np = structured_pair(extent=12.0)
    transform = torch.from_numpy(transform_np).float()
    model_cfg = compose_config(
        "pairs",
        ["+model/backbone@model.backbone=backbone_mini", "+model/backbone_loss@model.backbone_loss=circle"],
    ).model
    backbone, criterion = instantiate(model_cfg.backbone), instantiate(model_cfg.backbone_loss)
    features, pyramid = backbone.prepare_batch(np.concatenate([src, ref]), [len(src), len(ref)])
    src_xyz, ref_xyz, n = torch.from_numpy(src), torch.from_numpy(ref), len(src)
    optimizer = torch.optim.Adam(backbone.parameters(), lr=1e-2)
    generator = torch.Generator().manual_seed(0)
    nms_radius = backbone.radius_factor * VOXEL

    def inlier_ratio() -> float:
        """Top-250 keypoints of each cloud, mutual nearest neighbours in descriptor space, inlier
        when the ground truth puts the two within 0.6 m (two voxels)."""
        backbone.eval()
        with torch.no_grad():
            out = backbone(features, pyramid)
        backbone.train()
        src_kp = select_keypoints(src_xyz, out["features"][:n], out["scores"][:n], nms_radius, 250)
        ref_kp = select_keypoints(ref_xyz, out["features"][n:], out["scores"][n:], nms_radius, 250)
        descriptors = out["descriptors"]
        return mutual_inlier_ratio(
            src_xyz[src_kp], ref_xyz[ref_kp], descriptors[:n][src_kp], descriptors[n:][ref_kp], transform, 0.6
        )

    ratios, losses = [inlier_ratio()], []
    for step in range(1, MAX_STEPS + 1):
        pairs = correspondences(
            src_xyz, ref_xyz, transform, 0.45, max_correspondences=512, generator=generator
        )
        out = backbone(features, pyramid)
        descriptors, scores = out["descriptors"], out["scores"]
        result = criterion(descriptors[:n], descriptors[n:], scores[:n], scores[n:], ref_xyz, pairs)
        optimizer.zero_grad()
        result["loss"].backward()
        optimizer.step()
        losses.append(result["loss"].item())
        if step % CHECK_EVERY == 0:
            ratios.append(inlier_ratio())
            if ratios[-1] > 0.8:
                break
    print(
        f"points {n}/{len(ref)}, {step} steps, loss {losses[0]:.3f} -> {losses[-1]:.3f}, inlier ratios {ratios}"
    )
    assert ratios[0] < 0.5
    assert ratios[-1] > 0.8, ratios
    assert np.mean(losses[-5:]) < np.mean(losses[:5]) - 0.3
