"""Backbone training losses: ground-truth correspondences, circle and contrastive
descriptor losses, D3Feat's detection loss, and their weighted sum.

Everything works on one (src, ref) pair; a trainer averages over the pairs of a batch. K sampled
correspondences give K anchor src descriptors and their K ref partners; `distances[i, j]` is the
descriptor distance between src anchor i and ref partner j (positives on the diagonal) and
`negatives[i, j]` says that ref partner j lies farther than `safe_radius` from anchor i's true partner.
The mask is symmetric, so rows (src anchors) and columns (ref anchors) are treated alike.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from scipy.spatial import cKDTree
from torch import Tensor, nn

# Masked-out entries of a logsumexp or min: large and finite, so that a row without any negative
# gives finite gradients (zero) instead of NaN.
MASKED = 1e9


@torch.no_grad()
def correspondences(
    src_points: Tensor,
    ref_points: Tensor,
    transform: Tensor,
    positive_radius: float,
    max_correspondences: int | None = None,
    generator: torch.Generator | None = None,
) -> Tensor:
    """src_points: (N, 3), ref_points: (M, 3), transform: (4, 4) src -> ref -> (K, 2) long
    (src index, ref index), on src_points' device, sorted by src index.

    Each src point, mapped into the ref frame, is paired with its nearest ref point when that lies
    within `positive_radius`. With `max_correspondences`, at most that many pairs are kept, drawn
    without replacement by `torch.randperm` with `generator` (a CPU generator).
    """
    transform = transform.to(src_points.dtype)
    src_in_ref = src_points @ transform[:3, :3].T + transform[:3, 3]
    if len(ref_points) == 0 or len(src_points) == 0:
        return torch.zeros(0, 2, dtype=torch.long, device=src_points.device)
    tree = cKDTree(ref_points.detach().cpu().numpy())
    _, nearest = tree.query(src_in_ref.detach().cpu().numpy(), k=1, distance_upper_bound=positive_radius)
    found = np.flatnonzero(nearest < len(ref_points))
    pairs = torch.from_numpy(np.stack([found, nearest[found]], axis=1).astype(np.int64))
    if max_correspondences is not None and len(pairs) > max_correspondences:
        keep = torch.randperm(len(pairs), generator=generator)[:max_correspondences]
        pairs = pairs[keep.sort().values]
    return pairs.to(src_points.device)


def descriptor_distances(src_descriptors: Tensor, ref_descriptors: Tensor) -> Tensor:
    """src_descriptors: (K, D), ref_descriptors: (L, D) -> (K, L) Euclidean distances."""
    squared = (
        src_descriptors.square().sum(1, keepdim=True)
        + ref_descriptors.square().sum(1)
        - 2.0 * src_descriptors @ ref_descriptors.T
    )
    # the floor keeps sqrt's gradient finite for identical descriptors
    return squared.clamp(min=1e-12).sqrt()


def negative_mask(partner_points: Tensor, safe_radius: float) -> Tensor:
    """partner_points: (K, 3) ref positions of the K correspondences -> (K, K) bool, True where
    partner j is farther than `safe_radius` from partner i."""
    return torch.cdist(partner_points, partner_points) > safe_radius


def _hardest_negatives(distances: Tensor, negatives: Tensor) -> tuple[Tensor, Tensor]:
    """distances, negatives: (K, K) -> closest negative per row (K,) and per column (K,)
    (MASKED where there is none)."""
    masked = distances.masked_fill(~negatives, MASKED)
    return masked.min(dim=1).values, masked.min(dim=0).values


def _mean_over(values: Tensor, valid: Tensor) -> Tensor:
    """values: (K,), valid: (K,) bool -> scalar mean over the valid entries (0, still in the graph,
    when none is valid)."""
    if not valid.any():
        return values.sum() * 0.0
    return values[valid].mean()


class DescriptorLoss(nn.Module):
    """Base of the descriptor losses: `forward(distances (K, K), negatives (K, K)) -> scalar`;
    `safe_radius` (metres) is what the caller builds `negatives` with."""

    def __init__(self, safe_radius: float) -> None:
        super().__init__()
        self.safe_radius = safe_radius


class CircleLoss(DescriptorLoss):
    """Circle loss (Sun et al. 2020, as D3Feat uses it) on the correspondence distance matrix.

    For a row i with positive distance d_p and negatives d_n:
        L_i = softplus(g * w_p (d_p - m_p) + logsumexp_n(g * w_n (m_n - d_n))) / g,
    with the self-paced weights w_p = relu(d_p - o_p), w_n = relu(o_n - d_n) held constant (detached),
    g = log_scale. Rows and columns alike; loss = (mean over rows + mean over columns) / 2, over those
    with at least one negative.
    """

    def __init__(
        self,
        positive_margin: float = 0.1,
        negative_margin: float = 1.4,
        positive_optimal: float = 0.1,
        negative_optimal: float = 1.4,
        log_scale: float = 10.0,
        safe_radius: float = 1.0,
    ) -> None:
        super().__init__(safe_radius)
        self.positive_margin = positive_margin
        self.negative_margin = negative_margin
        self.positive_optimal = positive_optimal
        self.negative_optimal = negative_optimal
        self.log_scale = log_scale

    def forward(self, distances: Tensor, negatives: Tensor) -> Tensor:
        """distances: (K, K), negatives: (K, K) bool -> scalar."""
        positive = distances.diagonal()
        positive_weight = torch.relu(positive - self.positive_optimal).detach()
        positive_logit = self.log_scale * positive_weight * (positive - self.positive_margin)  # (K,)
        negative_weight = torch.relu(self.negative_optimal - distances).detach()
        negative_logit = self.log_scale * negative_weight * (self.negative_margin - distances)
        negative_logit = negative_logit.masked_fill(~negatives, -MASKED)
        row_loss = F.softplus(positive_logit + negative_logit.logsumexp(dim=1)) / self.log_scale
        column_loss = F.softplus(positive_logit + negative_logit.logsumexp(dim=0)) / self.log_scale
        return (
            _mean_over(row_loss, negatives.any(dim=1)) + _mean_over(column_loss, negatives.any(dim=0))
        ) / 2


class ContrastiveLoss(DescriptorLoss):
    """Hardest-negative contrastive loss (D3Feat's alternative to the circle loss).

    Per correspondence i: relu(d_p - m_p)^2 + (relu(m_n - hardest row negative)^2 +
    relu(m_n - hardest column negative)^2) / 2, averaged over the correspondences (the negative terms
    over those with a negative).
    """

    def __init__(
        self, positive_margin: float = 0.1, negative_margin: float = 1.4, safe_radius: float = 1.0
    ) -> None:
        super().__init__(safe_radius)
        self.positive_margin = positive_margin
        self.negative_margin = negative_margin

    def forward(self, distances: Tensor, negatives: Tensor) -> Tensor:
        """distances: (K, K), negatives: (K, K) bool -> scalar."""
        positive_loss = torch.relu(distances.diagonal() - self.positive_margin).square().mean()
        row_hardest, column_hardest = _hardest_negatives(distances, negatives)
        row_loss = torch.relu(self.negative_margin - row_hardest).square()
        column_loss = torch.relu(self.negative_margin - column_hardest).square()
        negative_loss = (
            _mean_over(row_loss, negatives.any(dim=1)) + _mean_over(column_loss, negatives.any(dim=0))
        ) / 2
        return positive_loss + negative_loss


def detection_loss(distances: Tensor, negatives: Tensor, src_scores: Tensor, ref_scores: Tensor) -> Tensor:
    """D3Feat's detection loss. distances, negatives: (K, K); src_scores, ref_scores: (K,) the scores
    of the correspondences' two points -> scalar
    mean_i (d_p(i) - d_hardest_negative(i)) * (s_src(i) + s_ref(i)),
    the hardest negative taken over row i and column i. Minimising it raises the scores where the
    descriptor already separates its partner from the negatives (d_p < d_n) and lowers them elsewhere.
    """
    row_hardest, column_hardest = _hardest_negatives(distances, negatives)
    margin = distances.diagonal() - torch.minimum(row_hardest, column_hardest)
    return _mean_over(margin * (src_scores + ref_scores), negatives.any(dim=1))


class DescriptorDetectionLoss(nn.Module):
    """descriptor loss + detection_weight * detection loss on one pair, with matching statistics."""

    def __init__(self, descriptor_loss: DescriptorLoss, detection_weight: float = 1.0) -> None:
        super().__init__()
        self.descriptor_loss = descriptor_loss
        self.detection_weight = detection_weight

    def forward(
        self,
        src_descriptors: Tensor,
        ref_descriptors: Tensor,
        src_scores: Tensor,
        ref_scores: Tensor,
        ref_points: Tensor,
        correspondences: Tensor,
    ) -> dict[str, Tensor]:
        """src_descriptors: (N, D), ref_descriptors: (M, D) L2-normalised, src_scores: (N,),
        ref_scores: (M,), ref_points: (M, 3), correspondences: (K, 2) (src index, ref index) ->
        {loss, descriptor_loss, detection_loss: scalars with gradients; feature_match_accuracy (the
        fraction of src anchors whose nearest ref descriptor among the K partners is not a negative),
        positive_distance, hardest_negative_distance (means), num_correspondences: detached}."""
        src_index, ref_index = correspondences[:, 0], correspondences[:, 1]
        zero = (src_descriptors.sum() + ref_descriptors.sum()) * 0.0
        if len(correspondences) < 2:  # no negatives can exist: nothing to learn from this pair
            stats = dict.fromkeys(
                ("feature_match_accuracy", "positive_distance", "hardest_negative_distance"), zero.detach()
            )
            return {
                "loss": zero,
                "descriptor_loss": zero,
                "detection_loss": zero,
                "num_correspondences": torch.tensor(float(len(correspondences)), device=zero.device),
                **stats,
            }
        distances = descriptor_distances(src_descriptors[src_index], ref_descriptors[ref_index])
        negatives = negative_mask(ref_points[ref_index], self.descriptor_loss.safe_radius)
        descriptor = self.descriptor_loss(distances, negatives)
        detection = detection_loss(distances, negatives, src_scores[src_index], ref_scores[ref_index])

        with torch.no_grad():
            nearest = distances.argmin(dim=1)
            accuracy = (~negatives[torch.arange(len(nearest), device=nearest.device), nearest]).float().mean()
            row_hardest, _ = _hardest_negatives(distances, negatives)
            has_negative = negatives.any(dim=1)
        return {
            "loss": descriptor + self.detection_weight * detection,
            "descriptor_loss": descriptor,
            "detection_loss": detection,
            "feature_match_accuracy": accuracy,
            "positive_distance": distances.diagonal().mean().detach(),
            "hardest_negative_distance": _mean_over(row_hardest, has_negative).detach(),
            "num_correspondences": torch.tensor(float(len(correspondences)), device=distances.device),
        }
