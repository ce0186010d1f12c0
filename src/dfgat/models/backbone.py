"""D3Feat-style fully-convolutional KPConv encoder-decoder: dense descriptors and detection scores.

Inputs are built one way, by `prepare_batch` (or the backbone's own `prepare_batch` method, which fills
in its geometry): stacked clouds -> features of ones `(N, 1)` and the `build_pyramid` levels.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from dfgat.checkpoints import CheckpointError, build_recorded, check_state_dict
from dfgat.geometry.neighbors import PyramidLevel, build_pyramid
from dfgat.models.kpconv import (
    KPConvBlock,
    NeighborChunks,
    ResnetBottleneckBlock,
    UnaryBlock,
    as_chunks,
    nearest_upsample,
    neighbor_reduce,
)

SCORE_EPS = 1e-6


def prepare_batch(
    points: np.ndarray | Tensor,
    lengths: np.ndarray | Tensor | Sequence[int],
    first_voxel_size: float,
    num_levels: int,
    radius_factor: float = 2.5,
    max_neighbors: int | list[int] = 32,
    workers: int = -1,
) -> tuple[Tensor, list[PyramidLevel]]:
    """Stacked clouds points: (N, 3), lengths: (B,) -> features: (N, 1) ones, pyramid (CPU tensors).
    `workers`: threads of the neighbour searches (`dfgat.geometry.neighbors.radius_neighbors`).

    `points` are taken as already voxelised at `first_voxel_size` (level 0 = the input points).
    Move the result with `features.to(device)` and `[level.to(device) for level in pyramid]`.
    """
    if isinstance(points, Tensor):
        points = points.detach().cpu().numpy()
    lengths = lengths.detach().cpu().numpy() if isinstance(lengths, Tensor) else np.asarray(lengths)
    points = np.asarray(points, dtype=np.float32)
    if lengths.sum() != len(points):
        raise ValueError(f"lengths sum to {lengths.sum()} but there are {len(points)} points")
    pyramid = build_pyramid(
        points, lengths, first_voxel_size, num_levels, radius_factor, max_neighbors, workers
    )
    return torch.ones(len(points), 1), pyramid


def detection_scores(
    features: Tensor, neighbors: Tensor | NeighborChunks, lengths: Tensor | None = None
) -> Tensor:
    """D3Feat's detection score. features: (N, D) raw, neighbors: (N, H) radius
    neighbours in the same points (shadow = N) or their chunks, lengths: (B,) cloud sizes or None
    (one cloud) -> (N,).

    F = relu(features) / (per-cloud max of relu(features)); with the neighbour mean m_i^k of channel k
    over i's real neighbours,
        alpha_i^k = softplus(F_i^k - m_i^k)       (local saliency, density-invariant: a mean not a sum)
        beta_i^k  = F_i^k / max_t F_i^t           (channel-max score)
        s_i       = max_k alpha_i^k * beta_i^k.
    Why the two extra steps: the ratio beta is a fraction in [0, 1] only for non-negative responses, so
    negatives are clipped; dividing by the cloud's largest response (D3Feat divides by the batch max)
    makes the score independent of the scale of the raw features, which the L2-normalised descriptors
    leave free, so the detection loss cannot raise scores by inflating that scale. Per cloud rather than
    per batch, so a cloud's scores do not depend on the other clouds of the batch.
    """
    positive = torch.relu(features)
    if lengths is None:
        cloud_max = positive.amax()
        scaled = positive / (cloud_max + SCORE_EPS)
    else:
        cloud_index = torch.repeat_interleave(
            torch.arange(len(lengths), device=features.device), lengths.to(features.device)
        )
        cloud_max = torch.zeros(len(lengths), device=features.device, dtype=features.dtype)
        cloud_max = cloud_max.scatter_reduce(
            0, cloud_index, positive.amax(dim=1), reduce="amax", include_self=True
        )
        scaled = positive / (cloud_max[cloud_index, None] + SCORE_EPS)

    chunks = as_chunks(neighbors, len(features), features.shape[1])
    neighbor_mean = neighbor_reduce(scaled, chunks, "sum") / chunks.counts.clamp(min=1).to(scaled.dtype)
    saliency = F.softplus(scaled - neighbor_mean)
    channel_max = scaled / (scaled.amax(dim=1, keepdim=True) + SCORE_EPS)
    return (saliency * channel_max).amax(dim=1)


def per_cloud_max(features: Tensor, lengths: Tensor) -> Tensor:
    """features: (N, C) stacked, lengths: (B,) -> (B, C) max over each cloud's points."""
    return torch.stack([chunk.amax(dim=0) for chunk in torch.split(features, lengths.tolist())])


class KPConvBackbone(nn.Module):
    """Fully-convolutional KPConv encoder-decoder (D3Feat layout), widths doubling per level.

    Encoder, level 0: a KPConv block (in -> base) then `blocks_per_level - 1` ResNet bottleneck blocks;
    level l >= 1: a strided ResNet block (width w_{l-1} -> w_l = base * 2^l, from level l-1's points to
    level l's) then `blocks_per_level` ResNet blocks (blocks_per_level = 2 is D3Feat's layout).
    Decoder, from the coarsest level up: nearest upsampling, concatenation with the encoder's output of
    that level (skip), a unary block to w_l; finally a linear layer to `descriptor_dim`.

    Level l uses voxel v_l = first_voxel_size * 2^l, convolution radius radius_factor * v_l and kernel
    influence sigma = sigma_factor * v_l (KPConv's KP_extent).
    """

    def __init__(
        self,
        in_channels: int = 1,
        base_channels: int = 32,
        num_levels: int = 5,
        descriptor_dim: int = 32,
        first_voxel_size: float = 0.3,
        radius_factor: float = 2.5,
        sigma_factor: float = 1.2,
        kernel_size: int = 15,
        blocks_per_level: int = 2,
        max_neighbors: int | list[int] = 32,
        bn_momentum: float = 0.1,
    ) -> None:
        super().__init__()
        if num_levels < 1 or blocks_per_level < 1:
            raise ValueError(
                f"need num_levels >= 1 and blocks_per_level >= 1, got {num_levels}, {blocks_per_level}"
            )
        # the constructor's arguments, saved beside the weights so a checkpoint rebuilds its network
        self.config = {
            "in_channels": in_channels,
            "base_channels": base_channels,
            "num_levels": num_levels,
            "descriptor_dim": descriptor_dim,
            "first_voxel_size": first_voxel_size,
            "radius_factor": radius_factor,
            "sigma_factor": sigma_factor,
            "kernel_size": kernel_size,
            "blocks_per_level": blocks_per_level,
            "max_neighbors": list(max_neighbors) if not isinstance(max_neighbors, int) else max_neighbors,
            "bn_momentum": bn_momentum,
        }
        self.num_levels = num_levels
        self.first_voxel_size = first_voxel_size
        self.radius_factor = radius_factor
        if isinstance(max_neighbors, Sequence):
            if len(max_neighbors) < num_levels:
                raise ValueError(
                    f"max_neighbors lists {len(max_neighbors)} levels, the backbone has {num_levels}"
                )
            max_neighbors = [int(limit) for limit in max_neighbors[:num_levels]]
        self.max_neighbors = max_neighbors
        self.widths = [base_channels * 2**level for level in range(num_levels)]
        self.descriptor_dim = descriptor_dim
        self.global_dim = self.widths[-1]

        def geometry(level: int) -> dict[str, float]:
            voxel = first_voxel_size * 2**level
            return {
                "radius": radius_factor * voxel,
                "sigma": sigma_factor * voxel,
                "kernel_size": kernel_size,
            }

        def resnet(in_c: int, out_c: int, level: int, strided: bool = False) -> ResnetBottleneckBlock:
            return ResnetBottleneckBlock(
                in_c, out_c, strided=strided, bn_momentum=bn_momentum, **geometry(level)
            )

        w = self.widths
        self.stem = KPConvBlock(in_channels, w[0], bn_momentum=bn_momentum, **geometry(0))
        # the strided block into level l convolves level l-1's points, so it takes level l-1's geometry
        self.strided = nn.ModuleList(
            [resnet(w[level - 1], w[level], level - 1, True) for level in range(1, num_levels)]
        )
        self.encoder = nn.ModuleList(
            [
                nn.ModuleList(
                    [resnet(w[level], w[level], level) for _ in range(blocks_per_level - (level == 0))]
                )
                for level in range(num_levels)
            ]
        )
        self.decoder = nn.ModuleList(
            [
                UnaryBlock(w[level + 1] + w[level], w[level], bn_momentum=bn_momentum)
                for level in range(num_levels - 1)
            ]
        )
        self.head = nn.Linear(w[0], descriptor_dim)

    def prepare_batch(
        self, points: np.ndarray | Tensor, lengths: np.ndarray | Tensor | Sequence[int]
    ) -> tuple[Tensor, list[PyramidLevel]]:
        """`prepare_batch` with this backbone's voxel size, depth, radius factor and neighbour limits."""
        return prepare_batch(
            points, lengths, self.first_voxel_size, self.num_levels, self.radius_factor, self.max_neighbors
        )

    def forward(self, features: Tensor, pyramid: list[PyramidLevel]) -> dict[str, Tensor]:
        """features: (N, C_in), pyramid: num_levels levels (level 0 has the N points, B clouds) ->
        descriptors: (N, D) L2-normalised, scores: (N,), features: (N, D) raw, global_feature: (B, D_g)."""
        if len(pyramid) != self.num_levels:
            raise ValueError(f"the backbone has {self.num_levels} levels but the pyramid has {len(pyramid)}")
        finest = pyramid[0]
        # the kernel weights depend on geometry only: computed once per level, shared by its blocks
        influence = finest_influence = self.stem.influence(finest.points, finest.points, finest.neighbors)
        x = self.stem(finest.points, finest.points, finest.neighbors, features, influence)
        skips = []
        for level, blocks in enumerate(self.encoder):
            here = pyramid[level]
            if level > 0:
                finer, strided = pyramid[level - 1], self.strided[level - 1]
                x = strided(
                    here.points,
                    finer.points,
                    finer.pools,
                    x,
                    strided.influence(here.points, finer.points, finer.pools),
                )
                influence = blocks[0].influence(here.points, here.points, here.neighbors)
            for block in blocks:
                x = block(here.points, here.points, here.neighbors, x, influence)
            skips.append(x)

        global_feature = per_cloud_max(x, pyramid[-1].lengths)
        for level in reversed(range(self.num_levels - 1)):
            x = nearest_upsample(x, pyramid[level].upsamples)
            x = self.decoder[level](torch.cat([x, skips[level]], dim=1))
        raw = self.head(x)
        return {
            "descriptors": F.normalize(raw, p=2, dim=1),
            "scores": detection_scores(raw, finest_influence.chunks, finest.lengths),
            "features": raw,
            "global_feature": global_feature,
        }


def backbone_from_record(
    config: Mapping[str, Any], state: Mapping[str, Any], source: str | Path
) -> KPConvBackbone:
    """A trained backbone, in eval mode, from a recorded config (KPConvBackbone's arguments) and its
    plain state dict (the network's own keys; the file formats are `dfgat.weights`'); `source` names
    the file in CheckpointError."""
    backbone = build_recorded(source, KPConvBackbone, config, "backbone_config")
    check_state_dict(source, "state_dict", state, backbone)
    try:
        backbone.load_state_dict(state)
    except RuntimeError as error:
        raise CheckpointError(
            f"{source}: weights do not fit the backbone config {config} ({error})"
        ) from error
    return backbone.eval()
