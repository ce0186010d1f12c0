"""KPConv and the backbone: density normalisation, shadow neighbours, translation invariance, batching."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dfgat.geometry.neighbors import grid_subsample, radius_neighbors
from dfgat.models import kpconv
from dfgat.models.backbone import KPConvBackbone
from dfgat.models.kpconv import (
    KERNEL_SHELL_RATIO,
    KPConv,
    kernel_points,
    max_pool,
    nearest_upsample,
    neighbor_reduce,
)

RADIUS, SIGMA = 0.5, 0.3


def _cloud(seed: int, count: int = 200, extent: float = 2.0) -> np.ndarray:
    return (np.random.default_rng(seed).random((count, 3)) * extent).astype(np.float32)


def _neighbors(queries: np.ndarray, supports: np.ndarray, max_neighbors: int) -> torch.Tensor:
    return torch.from_numpy(
        radius_neighbors(
            queries, supports, np.array([len(queries)]), np.array([len(supports)]), RADIUS, max_neighbors
        )
    )


def _conv(seed: int = 0) -> KPConv:
    torch.manual_seed(seed)
    return KPConv(4, 6, kernel_size=15, radius=RADIUS, sigma=SIGMA)


def test_kernel_points_are_fixed_and_spread():
    kernel = kernel_points(15, 1.0)
    assert torch.equal(kernel, kernel_points(15, 1.0))
    assert torch.equal(kernel[0], torch.zeros(3))
    assert torch.allclose(kernel[1:].norm(dim=1), torch.full((14,), KERNEL_SHELL_RATIO), atol=1e-6)
    gaps = torch.cdist(kernel[1:], kernel[1:]) + 10 * torch.eye(14)
    # 14 points evenly on a sphere of radius 0.66 are about 0.4 apart; a clumped disposition is not
    assert gaps.min() > 0.3


@pytest.mark.parametrize("chunked", [False, True])
def test_kpconv_matches_the_formula(chunked, monkeypatch):
    points = _cloud(1, count=40)
    neighbors = _neighbors(points, points, 64)
    if chunked:  # many small chunks, and shadows before real neighbours in every row
        monkeypatch.setattr(kpconv, "CHUNK_FLOATS", 64)
        generator = torch.Generator().manual_seed(1)
        neighbors = torch.stack([row[torch.randperm(len(row), generator=generator)] for row in neighbors])
        assert len(kpconv.NeighborChunks.build(neighbors, len(points), 15).rows) >= 3
    features = torch.randn(len(points), 4, generator=torch.Generator().manual_seed(1))
    conv = _conv()
    out = conv(torch.from_numpy(points), torch.from_numpy(points), neighbors, features)

    expected = torch.zeros(len(points), 6)
    xyz = torch.from_numpy(points)
    for i in range(len(points)):
        real = [j for j in neighbors[i].tolist() if j < len(points)]
        for j in real:
            offset = xyz[j] - xyz[i]
            influence = torch.relu(1 - (offset - conv.kernel).norm(dim=1) / SIGMA)  # (K,)
            expected[i] += torch.einsum("k,c,kco->o", influence, features[j], conv.weights)
        expected[i] /= len(real)
    assert torch.allclose(out, expected, atol=1e-5)


def test_duplicating_every_point_leaves_the_output_unchanged():
    points = _cloud(2)
    features = torch.randn(len(points), 4, generator=torch.Generator().manual_seed(2))
    doubled = np.concatenate([points, points])
    # max_neighbors above twice the largest neighbourhood: nothing is truncated in either case
    single_nb, double_nb = _neighbors(points, points, 400), _neighbors(points, doubled, 400)
    assert (single_nb < len(points)).sum(1).max() < 200
    conv = _conv()
    query = torch.from_numpy(points)
    out = conv(query, query, single_nb, features)
    out_doubled = conv(query, torch.from_numpy(doubled), double_nb, torch.cat([features, features]))
    assert out.abs().max() > 1e-2
    assert torch.allclose(out, out_doubled, atol=1e-4)


def test_shadow_neighbours_contribute_nothing():
    points = _cloud(3)
    features = torch.randn(len(points), 4, generator=torch.Generator().manual_seed(3))
    neighbors = _neighbors(points, points, 64)
    shadow = len(points)
    padded = torch.cat([neighbors, torch.full((len(points), 16), shadow)], dim=1)
    padded[0] = shadow  # a query with no neighbour at all
    neighbors[0] = shadow
    conv = _conv()
    xyz = torch.from_numpy(points)
    out = conv(xyz, xyz, neighbors, features)
    assert torch.allclose(out, conv(xyz, xyz, padded, features), atol=1e-6)
    assert torch.equal(out[0], torch.zeros(6))

    pooled = max_pool(features - 10.0, padded)  # all features negative: a zero shadow would win
    assert torch.equal(pooled[0], torch.zeros(4))
    real = padded[1][padded[1] < shadow]
    assert torch.equal(pooled[1], (features[real] - 10.0).amax(dim=0))
    assert torch.equal(
        nearest_upsample(features, torch.tensor([[2], [shadow]])), torch.stack([features[2], torch.zeros(4)])
    )


def test_grid_subsample_is_each_voxels_centroid_in_cell_order():
    rng = np.random.default_rng(5)
    points = (rng.random((3000, 3)) * [40.0, 30.0, 4.0] - [20.0, 15.0, 2.0]).astype(np.float32)
    voxel = 0.7
    cells: dict[tuple[int, int, int], list[np.ndarray]] = {}
    for point in points.astype(np.float64):
        cells.setdefault(tuple(np.floor(point / voxel).astype(int)), []).append(point)
    expected = np.array([np.mean(cells[key], axis=0) for key in sorted(cells)], dtype=np.float32)
    assert np.allclose(grid_subsample(points, voxel), expected, atol=1e-5)
    assert grid_subsample(np.zeros((0, 3), np.float32), voxel).shape == (0, 3)


@pytest.mark.parametrize("chunked", [False, True])
def test_neighbor_reduce_is_the_sum_and_max_over_real_neighbours_with_gradients(chunked, monkeypatch):
    points = _cloud(4)
    neighbors = _neighbors(points, points, 24)
    shadow = len(points)
    neighbors[5] = shadow  # no neighbour at all
    if chunked:  # many small chunks, and shadows before real neighbours in every row
        monkeypatch.setattr(kpconv, "CHUNK_FLOATS", 64)
        generator = torch.Generator().manual_seed(4)
        neighbors = torch.stack([row[torch.randperm(len(row), generator=generator)] for row in neighbors])
    values = (torch.randn(len(points), 3, generator=torch.Generator().manual_seed(4)) - 5.0).requires_grad_()
    summed = neighbor_reduce(values, neighbors, "sum")
    maxed = neighbor_reduce(values, neighbors, "max")
    for query in range(len(points)):
        real = neighbors[query][neighbors[query] < shadow]
        if len(real) == 0:
            assert torch.equal(summed[query], torch.zeros(3)) and torch.equal(maxed[query], torch.zeros(3))
            continue
        assert torch.allclose(summed[query], values[real].sum(dim=0), atol=1e-5)
        assert torch.equal(maxed[query], values[real].amax(dim=0))
    (summed.sum() + maxed.sum()).backward()
    # d(sum)/dv_j = how often j is somebody's real neighbour; d(max)/dv_j = how often it is the max
    real_counts = torch.bincount(neighbors[neighbors < shadow], minlength=shadow + 1)[:shadow]
    winners = torch.zeros(shadow, 3)
    for query in range(len(points)):
        real = neighbors[query][neighbors[query] < shadow]
        if len(real):
            best = values.detach()[real].argmax(dim=0)
            winners[real[best], torch.arange(3)] += 1
    assert torch.allclose(values.grad, real_counts[:, None].float() + winners)


def _backbone(seed: int = 0) -> KPConvBackbone:
    torch.manual_seed(seed)
    return KPConvBackbone(
        base_channels=8, num_levels=4, descriptor_dim=16, first_voxel_size=0.3, max_neighbors=40
    )


def _scan(seed: int, extent: float) -> np.ndarray:
    """A voxelised random cloud: a ground plane plus a scattered volume, (V, 3) at 0.3 m."""
    rng = np.random.default_rng(seed)
    ground = np.c_[rng.random((6000, 2)) * extent, 0.05 * rng.standard_normal(6000)]
    clutter = rng.random((3000, 3)) * [extent, extent, 3.0]
    return grid_subsample(np.concatenate([ground, clutter]).astype(np.float32), 0.3)


@torch.no_grad()
def test_backbone_descriptors_are_translation_invariant():
    backbone = _backbone().eval()
    cloud = _scan(4, extent=8.0)
    # grid subsampling snaps to a lattice anchored at the origin: shifting by a whole number of the
    # coarsest voxel (0.3 m * 2^3 = 2.4 m) shifts every level's lattice by whole cells, so every level
    # of the pyramid is the same cloud translated and only then is the network's output comparable
    shift = 0.3 * 2**3 * np.array([3.0, -2.0, 1.0], dtype=np.float32)
    out = backbone(*backbone.prepare_batch(cloud, [len(cloud)]))
    features, pyramid = backbone.prepare_batch(cloud + shift, [len(cloud)])
    moved = backbone(features, pyramid)
    assert [len(level.points) for level in pyramid] == [
        len(level.points) for level in backbone.prepare_batch(cloud, [len(cloud)])[1]
    ]
    assert torch.allclose(out["descriptors"], moved["descriptors"], atol=1e-4)
    assert torch.allclose(out["scores"], moved["scores"], atol=1e-4)


def test_backbone_batch_shapes_gradients_and_no_cross_talk():
    backbone = _backbone(1)
    first, second, other_second = _scan(5, 6.0), _scan(6, 4.0), _scan(7, 7.0)
    assert len(first) != len(second)
    features, pyramid = backbone.prepare_batch(np.concatenate([first, second]), [len(first), len(second)])
    out = backbone(features, pyramid)
    n = len(first) + len(second)
    assert out["descriptors"].shape == (n, 16) and out["features"].shape == (n, 16)
    assert out["scores"].shape == (n,) and out["global_feature"].shape == (2, backbone.global_dim)
    assert torch.allclose(out["descriptors"].norm(dim=1), torch.ones(n), atol=1e-5)
    assert torch.isfinite(out["scores"]).all() and (out["scores"] >= 0).all()

    weights = torch.randn_like(out["descriptors"])
    loss = (out["descriptors"] * weights).sum() + out["scores"].sum() + out["global_feature"].square().mean()
    loss.backward()
    for name, parameter in backbone.named_parameters():
        assert parameter.grad is not None, name
        assert torch.isfinite(parameter.grad).all(), name

    backbone.eval()  # batch statistics couple the clouds in training mode, by design of BatchNorm
    with torch.no_grad():
        out = backbone(features, pyramid)
        other = backbone(
            *backbone.prepare_batch(np.concatenate([first, other_second]), [len(first), len(other_second)])
        )
    k = len(first)
    for key in ("descriptors", "scores", "features"):
        assert torch.allclose(out[key][:k], other[key][:k], atol=1e-6), key
    assert torch.allclose(out["global_feature"][0], other["global_feature"][0], atol=1e-6)
    assert not torch.allclose(out["global_feature"][1], other["global_feature"][1])


def test_backbone_rejects_a_pyramid_of_the_wrong_depth():
    backbone = _backbone()
    cloud = _scan(8, 4.0)
    features, pyramid = backbone.prepare_batch(cloud, [len(cloud)])
    with pytest.raises(ValueError, match="levels"):
        backbone(features, pyramid[:-1])
