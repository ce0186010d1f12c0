"""Rigid kernel-point convolution (KPConv) with density normalisation, and the blocks of a D3Feat network.

Clouds are stacked: a level holds `(N, 3)` points and `(N, C)` features for all clouds of a batch.
Neighbour lists `(Q, H)` index the support points and are padded with the shadow index S (= number of
supports); a shadow neighbour contributes nothing to any block here.

Normalisation is BatchNorm1d over points: a stacked batch of even one 0.3 m LiDAR scan holds thousands
of points per level (hundreds at the coarsest), which gives stable statistics, and it is what KPConv
and D3Feat train with. Its price: in training mode the batch statistics couple the clouds of a batch;
in eval mode every cloud is processed independently.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor, nn

# Kernel points other than the centre sit on a sphere of this fraction of the convolution radius, so
# that their influence zones (sigma ~ 0.5 radius) cover the ball without reaching far outside it.
KERNEL_SHELL_RATIO = 0.66
LEAKY_SLOPE = 0.1


def kernel_points(kernel_size: int, radius: float) -> Tensor:
    """-> (kernel_size, 3): the centre, then kernel_size - 1 points of a Fibonacci sphere.

    The disposition is fixed and reproducible (no optimisation, no randomness): the golden-angle
    spiral spreads the shell points almost evenly at KERNEL_SHELL_RATIO * radius.
    """
    if kernel_size < 1:
        raise ValueError(f"kernel_size must be at least 1, got {kernel_size}")
    shell = kernel_size - 1
    index = torch.arange(shell, dtype=torch.float64) + 0.5
    z = 1.0 - 2.0 * index / max(shell, 1)
    ring = torch.sqrt(1.0 - z**2)
    azimuth = math.pi * (3.0 - math.sqrt(5.0)) * index
    sphere = torch.stack([ring * torch.cos(azimuth), ring * torch.sin(azimuth), z], dim=1)
    points = torch.cat([torch.zeros(1, 3, dtype=torch.float64), KERNEL_SHELL_RATIO * radius * sphere])
    return points.float()


def real_neighbor_mask(neighbors: Tensor, num_supports: int) -> Tensor:
    """neighbors: (Q, H) -> (Q, H) bool, False at the shadow index."""
    return neighbors < num_supports


# Neighbourhood operations run over chunks of queries whose gathered (chunk, H, C) tensor holds about
# this many floats (1 MiB) for the C it was sized for (the kernel influence's K for a convolution's
# chunks, which also carry its C_in channels): it stays in the CPU cache, which makes a LiDAR scan's
# gathers and reductions 5-10x faster than one whole-cloud (Q, H, C) tensor, and bounds GPU memory.
CHUNK_FLOATS = 1 << 18


def with_shadow_row(values: Tensor, shadow_value: float = 0.0) -> Tensor:
    """values: (S, C) -> (S + 1, C), the shadow row last."""
    return torch.cat([values, values.new_full((1, values.shape[1]), shadow_value)], dim=0)


def gather_rows(table: Tensor, neighbors: Tensor) -> Tensor:
    """table: (S + 1, C), neighbors: (Q, H) -> (Q, H, C). index_select is several times faster than
    advanced indexing on the CPU."""
    return table.index_select(0, neighbors.reshape(-1)).view(*neighbors.shape, table.shape[1])


def gather_with_shadow(values: Tensor, neighbors: Tensor, shadow_value: float = 0.0) -> Tensor:
    """values: (S, C), neighbors: (Q, H) with shadow index S -> (Q, H, C), `shadow_value` at shadows."""
    return gather_rows(with_shadow_row(values, shadow_value), neighbors)


@dataclass
class NeighborChunks:
    """A padded neighbour list (Q, H) cut into chunks for the neighbourhood operations.

    Queries are visited in order of how far into their row the real neighbours reach, and each chunk's
    lists are cut after the chunk's last real neighbour: exact (shadows weigh nothing) and about half
    the work, since a LiDAR scan's neighbourhoods hold ~14 real neighbours of a limit of 32 to 40.

    rows: per chunk (q,) query indices; neighbors: per chunk (q, h); restore: (Q,) each query's row in
    the concatenated chunks; counts: (Q, 1) real-neighbour counts.
    """

    rows: list[Tensor]
    neighbors: list[Tensor]
    restore: Tensor
    counts: Tensor

    @classmethod
    def build(cls, neighbors: Tensor, num_supports: int, floats_per_neighbor: int) -> NeighborChunks:
        """neighbors: (Q, H) with shadow index num_supports; chunks of about CHUNK_FLOATS /
        floats_per_neighbor neighbour slots."""
        real = real_neighbor_mask(neighbors, num_supports)
        positions = torch.arange(1, neighbors.shape[1] + 1, device=neighbors.device)
        reach = (real * positions).amax(dim=1) if neighbors.shape[1] else real.sum(dim=1)
        order = torch.argsort(reach, stable=True)
        sorted_reach = np.maximum(reach[order].cpu().numpy(), 1)
        budget = max(CHUNK_FLOATS // max(floats_per_neighbor, 1), 16)
        rows, lists, start = [], [], 0
        while start < len(order):
            # the chunk's last (longest) row sets its width: the most rows whose width x count fits
            footprint = np.arange(1, len(order) - start + 1) * sorted_reach[start:]
            end = start + max(int(np.searchsorted(footprint, budget, side="right")), 16)
            end = min(end, len(order))
            chunk_rows = order[start:end]
            rows.append(chunk_rows)
            lists.append(neighbors.index_select(0, chunk_rows)[:, : int(sorted_reach[end - 1])])
            start = end
        restore = torch.empty_like(order)
        restore[order] = torch.arange(len(order), device=order.device)
        return cls(rows, lists, restore, real.sum(dim=1, keepdim=True))

    def assemble(self, parts: list[Tensor], channels: int, like: Tensor) -> Tensor:
        """Per-chunk results (q, C) -> (Q, C) in query order."""
        if not parts:
            return like.new_zeros(0, channels)
        return torch.cat(parts).index_select(0, self.restore)


def as_chunks(
    neighbors: Tensor | NeighborChunks, num_supports: int, floats_per_neighbor: int
) -> NeighborChunks:
    """A neighbour list as chunks (already-built chunks pass through)."""
    if isinstance(neighbors, NeighborChunks):
        return neighbors
    return NeighborChunks.build(neighbors, num_supports, floats_per_neighbor)


def neighbor_reduce(values: Tensor, neighbors: Tensor | NeighborChunks, mode: str) -> Tensor:
    """values: (S, C), neighbors: (Q, H) with shadow index S (or its chunks) -> (Q, C), the 'sum' or
    'max' over each query's real neighbours (0 for a query with none). Differentiable in `values`."""
    if mode not in ("sum", "max"):
        raise ValueError(f"neighbor_reduce mode {mode!r}: expected 'sum' or 'max'")
    chunks = as_chunks(neighbors, len(values), values.shape[1])
    table = with_shadow_row(values, 0.0 if mode == "sum" else -math.inf)
    parts = []
    for lists in chunks.neighbors:
        gathered = gather_rows(table, lists)
        parts.append(gathered.sum(dim=1) if mode == "sum" else gathered.amax(dim=1))
    reduced = chunks.assemble(parts, values.shape[1], values)
    if mode == "max":  # -inf: a query without real neighbours
        reduced = torch.where(torch.isneginf(reduced), torch.zeros_like(reduced), reduced)
    return reduced


# The shadow support sits this far away (metres), so every kernel influence on it is exactly 0
SHADOW_DISTANCE = 1.0e6


@dataclass
class KernelInfluence:
    """The kernel weights of one (queries, supports, neighbours) triple, shared by every KPConv of a
    level: chunks: the neighbour chunks; weights: per chunk (q, h, K)."""

    chunks: NeighborChunks
    weights: list[Tensor]


@torch.no_grad()
def kernel_influence(
    query_points: Tensor, support_points: Tensor, neighbors: Tensor, kernel: Tensor, sigma: float
) -> KernelInfluence:
    """query_points: (Q, 3), support_points: (S, 3), neighbors: (Q, H) (shadow = S), kernel: (K, 3)
    -> per neighbour chunk (q, h, K), the linear correlation max(0, 1 - ||(y_j - x_i) - p_k|| / sigma),
    0 at shadow neighbours.

    Geometry only (no gradient: a rigid KPConv never differentiates with respect to the points).
    At least float32 whatever the autocast: the shadow's squared distance (3e12) overflows float16."""
    chunks = NeighborChunks.build(neighbors, len(support_points), len(kernel))
    dtype = torch.promote_types(query_points.dtype, torch.float32)
    with torch.autocast(device_type=query_points.device.type, enabled=False):
        query_points, kernel = query_points.to(dtype), kernel.to(dtype)
        table = with_shadow_row(support_points.to(dtype), SHADOW_DISTANCE)
        kernel_norms, kernel_t = kernel.square().sum(-1), -2.0 * kernel.T
        weights = []
        for rows, lists in zip(chunks.rows, chunks.neighbors):
            offsets = gather_rows(table, lists) - query_points.index_select(0, rows)[:, None, :]  # (q, h, 3)
            # ||o - p||^2 = ||o||^2 + ||p||^2 - 2 o.p: (q, h, K) without a (q, h, K, 3) difference
            chunk = offsets @ kernel_t
            chunk += offsets.square().sum(-1, keepdim=True)
            chunk += kernel_norms
            weights.append(chunk.clamp_(min=0.0).sqrt_().mul_(-1.0 / sigma).add_(1.0).clamp_(min=0.0))
    return KernelInfluence(chunks, weights)


class KPConv(nn.Module):
    """Rigid KPConv with linear correlation and density normalisation (KPConv eq. 3 as D3Feat uses it).

    out_i = (1 / |N_i|) sum_{j in N_i} sum_k max(0, 1 - ||(y_j - x_i) - p_k|| / sigma) W_k f_j,
    where N_i are the real (non-shadow) radius neighbours of query x_i and p_k the kernel points.
    Dividing by |N_i| keeps the response the same when the point density changes.
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        kernel_size: int = 15,
        radius: float = 0.75,
        sigma: float = 0.36,
    ) -> None:
        super().__init__()
        self.in_channels = in_channels
        self.out_channels = out_channels
        self.radius = radius
        self.sigma = sigma
        self.register_buffer("kernel", kernel_points(kernel_size, radius), persistent=False)
        self.weights = nn.Parameter(torch.empty(kernel_size, in_channels, out_channels))
        # fan-in of one output is kernel_size * in_channels weights (a neighbour sum is an average)
        bound = 1.0 / math.sqrt(kernel_size * in_channels)
        nn.init.uniform_(self.weights, -bound, bound)

    def influence(self, query_points: Tensor, support_points: Tensor, neighbors: Tensor) -> KernelInfluence:
        """query_points: (Q, 3), support_points: (S, 3), neighbors: (Q, H) -> the kernel weights."""
        return kernel_influence(query_points, support_points, neighbors, self.kernel, self.sigma)

    def forward(
        self,
        query_points: Tensor,
        support_points: Tensor,
        neighbors: Tensor,
        features: Tensor,
        influence: KernelInfluence | None = None,
    ) -> Tensor:
        """query_points: (Q, 3), support_points: (S, 3), neighbors: (Q, H) into supports (shadow = S),
        features: (S, C_in), influence: from `influence()` (computed here when None) -> (Q, C_out).

        Every KPConv of a level shares the same geometry, so a network computes `influence` once per
        level and passes it to all of them."""
        if influence is None:
            influence = self.influence(query_points, support_points, neighbors)
        table, weights = with_shadow_row(features), self.weights.reshape(-1, self.out_channels)
        parts = []
        for lists, kernel_weights in zip(influence.chunks.neighbors, influence.weights):
            neighbor_features = gather_rows(table, lists)  # (q, h, C_in)
            per_kernel = torch.einsum("qhk,qhc->qkc", kernel_weights.to(table.dtype), neighbor_features)
            parts.append(per_kernel.reshape(len(lists), -1) @ weights)  # (q, C_out)
        out = influence.chunks.assemble(parts, self.out_channels, features)
        return out / influence.chunks.counts.clamp(min=1).to(out.dtype)

    def extra_repr(self) -> str:
        k = self.kernel.shape[0]
        return f"{self.in_channels}, {self.out_channels}, kernel_size={k}, radius={self.radius:g}, sigma={self.sigma:g}"


class UnaryBlock(nn.Module):
    """Per-point linear layer, BatchNorm over points, then leaky ReLU (or none for a residual branch)."""

    def __init__(
        self, in_channels: int, out_channels: int, activation: bool = True, bn_momentum: float = 0.1
    ) -> None:
        super().__init__()
        self.linear = nn.Linear(in_channels, out_channels, bias=False)
        self.norm = nn.BatchNorm1d(out_channels, momentum=bn_momentum)
        self.activation = nn.LeakyReLU(LEAKY_SLOPE) if activation else nn.Identity()

    def forward(self, features: Tensor) -> Tensor:
        """features: (N, C_in) -> (N, C_out)."""
        return self.activation(self.norm(self.linear(features)))


class KPConvBlock(nn.Module):
    """KPConv, BatchNorm, leaky ReLU: D3Feat's "simple" block."""

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        radius: float,
        sigma: float,
        kernel_size: int = 15,
        bn_momentum: float = 0.1,
    ) -> None:
        super().__init__()
        self.conv = KPConv(in_channels, out_channels, kernel_size, radius, sigma)
        self.norm = nn.BatchNorm1d(out_channels, momentum=bn_momentum)
        self.activation = nn.LeakyReLU(LEAKY_SLOPE)

    def influence(self, query_points: Tensor, support_points: Tensor, neighbors: Tensor) -> KernelInfluence:
        """See `KPConv.influence`."""
        return self.conv.influence(query_points, support_points, neighbors)

    def forward(
        self,
        query_points: Tensor,
        support_points: Tensor,
        neighbors: Tensor,
        features: Tensor,
        influence: KernelInfluence | None = None,
    ) -> Tensor:
        """query_points: (Q, 3), support_points: (S, 3), neighbors: (Q, H), features: (S, C_in),
        influence: KernelInfluence | None -> (Q, C_out)."""
        return self.activation(
            self.norm(self.conv(query_points, support_points, neighbors, features, influence))
        )


def max_pool(features: Tensor, neighbors: Tensor | NeighborChunks) -> Tensor:
    """features: (S, C), neighbors: (Q, H) with shadow index S (or its chunks) -> (Q, C), the max over
    real neighbours (0 for a query with none)."""
    return neighbor_reduce(features, neighbors, "max")


def nearest_upsample(features: Tensor, upsamples: Tensor) -> Tensor:
    """features: (N_coarse, C), upsamples: (N_fine, >=1) nearest coarse index first -> (N_fine, C)."""
    return gather_with_shadow(features, upsamples[:, 0:1])[:, 0, :]


class ResnetBottleneckBlock(nn.Module):
    """Unary down to out/4 channels, KPConv block, unary up (no activation), plus a shortcut.

    Strided version (`strided=True`): queries are the coarser level's points, supports the finer
    level's, neighbours the `pools` list; the shortcut max-pools the finer features over the same
    neighbours. A channel change on the shortcut goes through a unary without activation.
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        radius: float,
        sigma: float,
        kernel_size: int = 15,
        strided: bool = False,
        bn_momentum: float = 0.1,
    ) -> None:
        super().__init__()
        inner = max(out_channels // 4, 1)
        self.strided = strided
        self.down = UnaryBlock(in_channels, inner, bn_momentum=bn_momentum)
        self.conv = KPConvBlock(inner, inner, radius, sigma, kernel_size, bn_momentum)
        self.up = UnaryBlock(inner, out_channels, activation=False, bn_momentum=bn_momentum)
        self.shortcut = (
            nn.Identity()
            if in_channels == out_channels
            else UnaryBlock(in_channels, out_channels, activation=False, bn_momentum=bn_momentum)
        )
        self.activation = nn.LeakyReLU(LEAKY_SLOPE)

    def influence(self, query_points: Tensor, support_points: Tensor, neighbors: Tensor) -> KernelInfluence:
        """See `KPConv.influence`."""
        return self.conv.influence(query_points, support_points, neighbors)

    def forward(
        self,
        query_points: Tensor,
        support_points: Tensor,
        neighbors: Tensor,
        features: Tensor,
        influence: KernelInfluence | None = None,
    ) -> Tensor:
        """query_points: (Q, 3), support_points: (S, 3), neighbors: (Q, H), features: (S, C_in),
        influence: KernelInfluence | None -> (Q, C_out). Not strided: queries and supports are the same
        points (Q = S)."""
        if influence is None:
            influence = self.influence(query_points, support_points, neighbors)
        residual = self.up(self.conv(query_points, support_points, neighbors, self.down(features), influence))
        shortcut = max_pool(features, influence.chunks) if self.strided else features
        return self.activation(residual + self.shortcut(shortcut))
