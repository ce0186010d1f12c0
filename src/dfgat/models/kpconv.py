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
# this many floats (1 MiB): it stays in the CPU cache, which makes a LiDAR scan's gathers and
# reductions 5-10x faster than one whole-cloud (Q, H, C) tensor, and bounds GPU memory too.
CHUNK_FLOATS = 1 << 18


def query_chunks(num_queries: int, floats_per_query: int) -> list[slice]:
    """Slices covering range(num_queries), each about CHUNK_FLOATS / floats_per_query queries long."""
    size = max(16, CHUNK_FLOATS // max(floats_per_query, 1))
    return [slice(start, min(start + size, num_queries)) for start in range(0, num_queries, size)]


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


def neighbor_reduce(values: Tensor, neighbors: Tensor, mode: str) -> Tensor:
    """values: (S, C), neighbors: (Q, H) with shadow index S -> (Q, C), the 'sum' or 'max' over each
    query's real neighbours (0 for a query with none). Differentiable with respect to `values`."""
    if mode not in ("sum", "max"):
        raise ValueError(f"neighbor_reduce mode {mode!r}: expected 'sum' or 'max'")
    table = with_shadow_row(values, 0.0 if mode == "sum" else -math.inf)
    parts = []
    for part in query_chunks(len(neighbors), neighbors.shape[1] * values.shape[1]):
        gathered = gather_rows(table, neighbors[part])
        parts.append(gathered.sum(dim=1) if mode == "sum" else gathered.amax(dim=1))
    reduced = torch.cat(parts) if parts else values.new_zeros(0, values.shape[1])
    if mode == "max":  # -inf: a query without real neighbours
        reduced = torch.where(torch.isneginf(reduced), torch.zeros_like(reduced), reduced)
    return reduced


# The shadow support sits this far away (metres), so every kernel influence on it is exactly 0
SHADOW_DISTANCE = 1.0e6


@torch.no_grad()
def kernel_influence(
    query_points: Tensor, support_points: Tensor, neighbors: Tensor, kernel: Tensor, sigma: float
) -> Tensor:
    """query_points: (Q, 3), support_points: (S, 3), neighbors: (Q, H) (shadow = S), kernel: (K, 3)
    -> (Q, H, K) linear correlation max(0, 1 - ||(y_j - x_i) - p_k|| / sigma), 0 at shadow neighbours.

    Geometry only (no gradient: a rigid KPConv never differentiates with respect to the points).
    Float32 whatever the autocast: the shadow's squared distance (3e12) overflows float16."""
    with torch.autocast(device_type=query_points.device.type, enabled=False):
        query_points, kernel = query_points.float(), kernel.float()
        table = with_shadow_row(support_points.float(), SHADOW_DISTANCE)
        kernel_norms, kernel_t = kernel.square().sum(-1), -2.0 * kernel.T
        influence = query_points.new_empty(*neighbors.shape, len(kernel))
        for part in query_chunks(len(neighbors), neighbors.shape[1] * len(kernel)):
            offsets = gather_rows(table, neighbors[part]) - query_points[part, None, :]  # (q, H, 3)
            # ||o - p||^2 = ||o||^2 + ||p||^2 - 2 o.p: (q, H, K) without a (q, H, K, 3) difference
            chunk = torch.matmul(offsets, kernel_t, out=influence[part])
            chunk += offsets.square().sum(-1, keepdim=True)
            chunk += kernel_norms
            chunk.clamp_(min=0.0).sqrt_().mul_(-1.0 / sigma).add_(1.0).clamp_(min=0.0)
        return influence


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

    def influence(self, query_points: Tensor, support_points: Tensor, neighbors: Tensor) -> Tensor:
        """query_points: (Q, 3), support_points: (S, 3), neighbors: (Q, H) -> (Q, H, K) kernel weights."""
        return kernel_influence(query_points, support_points, neighbors, self.kernel, self.sigma)

    def forward(
        self,
        query_points: Tensor,
        support_points: Tensor,
        neighbors: Tensor,
        features: Tensor,
        influence: Tensor | None = None,
    ) -> Tensor:
        """query_points: (Q, 3), support_points: (S, 3), neighbors: (Q, H) into supports (shadow = S),
        features: (S, C_in), influence: (Q, H, K) from `influence()` (computed here when None) -> (Q, C_out).

        Every KPConv of a level shares the same geometry, so a network computes `influence` once per
        level and passes it to all of them."""
        if influence is None:
            influence = self.influence(query_points, support_points, neighbors)
        real = real_neighbor_mask(neighbors, support_points.shape[0])  # (Q, H)
        table, weights = with_shadow_row(features), self.weights.reshape(-1, self.out_channels)
        parts = []
        for part in query_chunks(
            len(neighbors), neighbors.shape[1] * max(features.shape[1], len(self.kernel))
        ):
            neighbor_features = gather_rows(table, neighbors[part])  # (q, H, C_in)
            per_kernel = torch.einsum("qhk,qhc->qkc", influence[part], neighbor_features)  # (q, K, C_in)
            parts.append(per_kernel.reshape(len(neighbor_features), -1) @ weights)
        out = torch.cat(parts) if parts else features.new_zeros(0, self.out_channels)
        counts = real.sum(dim=1, keepdim=True).clamp(min=1).to(out.dtype)
        return out / counts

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

    def influence(self, query_points: Tensor, support_points: Tensor, neighbors: Tensor) -> Tensor:
        """-> (Q, H, K), see `KPConv.influence`."""
        return self.conv.influence(query_points, support_points, neighbors)

    def forward(
        self,
        query_points: Tensor,
        support_points: Tensor,
        neighbors: Tensor,
        features: Tensor,
        influence: Tensor | None = None,
    ) -> Tensor:
        """query_points: (Q, 3), support_points: (S, 3), neighbors: (Q, H), features: (S, C_in),
        influence: (Q, H, K) | None -> (Q, C_out)."""
        return self.activation(
            self.norm(self.conv(query_points, support_points, neighbors, features, influence))
        )


def max_pool(features: Tensor, neighbors: Tensor) -> Tensor:
    """features: (S, C), neighbors: (Q, H) with shadow index S -> (Q, C), the max over real neighbours
    (0 for a query with none)."""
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

    def influence(self, query_points: Tensor, support_points: Tensor, neighbors: Tensor) -> Tensor:
        """-> (Q, H, K), see `KPConv.influence`."""
        return self.conv.influence(query_points, support_points, neighbors)

    def forward(
        self,
        query_points: Tensor,
        support_points: Tensor,
        neighbors: Tensor,
        features: Tensor,
        influence: Tensor | None = None,
    ) -> Tensor:
        """query_points: (Q, 3), support_points: (S, 3), neighbors: (Q, H), features: (S, C_in),
        influence: (Q, H, K) | None -> (Q, C_out). Not strided: queries and supports are the same
        points (Q = S)."""
        residual = self.up(self.conv(query_points, support_points, neighbors, self.down(features), influence))
        shortcut = max_pool(features, neighbors) if self.strided else features
        return self.activation(residual + self.shortcut(shortcut))
