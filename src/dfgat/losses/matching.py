"""Ground-truth assignment, the three matching losses on Z = log P, and match extraction.

Conventions (REFERENCE sections 1.7 and 2): Z is `(B, M+1, N+1)`, row M / column N being the dustbins.
`gt_rows: (B, M)` holds each query keypoint's ground-truth column in 0..N (N = dustbin) and
`gt_cols: (B, N)` each support keypoint's ground-truth row in 0..M (M = dustbin). Masks are
`(B, M)` / `(B, N)` bool, True = real keypoint; padded rows/columns never enter a loss. Every loss is
computed per pair and then averaged over the batch.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn


def _default_mask(mask: Tensor | None, like: Tensor, size: int) -> Tensor:
    """mask: (B, K) bool | None -> (B, K) bool on `like`'s device, all True when None."""
    if mask is None:
        return torch.ones(like.shape[0], size, dtype=torch.bool, device=like.device)
    return mask.to(device=like.device, dtype=torch.bool)


def _with_dustbin(mask: Tensor) -> Tensor:
    """mask: (B, K) bool -> (B, K+1) bool with the (always real) dustbin appended."""
    return torch.cat([mask, mask.new_ones(mask.shape[0], 1)], dim=1)


def _masked_mean(values: Tensor, mask: Tensor) -> Tensor:
    """values: (B, K), mask: (B, K) bool -> (B,) mean over the masked entries, 0 where there are none."""
    total = torch.where(mask, values, torch.zeros_like(values)).sum(dim=1)
    return total / mask.sum(dim=1).clamp(min=1).to(values.dtype)


@torch.no_grad()
def ground_truth_assignment(
    q_xyz: Tensor,
    s_xyz: Tensor,
    transform_q_to_s: Tensor,
    match_radius: float = 0.5,
    q_mask: Tensor | None = None,
    s_mask: Tensor | None = None,
) -> tuple[Tensor, Tensor]:
    """Mutual nearest neighbours within `match_radius` after mapping Q into the frame of S.

    q_xyz: (B, M, 3), s_xyz: (B, N, 3), transform_q_to_s: (B, 4, 4), q_mask: (B, M), s_mask: (B, N)
    -> gt_rows: (B, M) long in 0..N, gt_cols: (B, N) long in 0..M (N / M = dustbin).

    i and j match when j is i's nearest real neighbour in S, i is j's nearest real neighbour in Q and
    their distance is strictly below `match_radius`; everything else, padding included, goes to the
    dustbin.
    """
    batch, m, _ = q_xyz.shape
    n = s_xyz.shape[1]
    q_mask = _default_mask(q_mask, q_xyz, m)
    s_mask = _default_mask(s_mask, q_xyz, n)

    transform = transform_q_to_s.to(q_xyz.dtype)
    q_in_s = q_xyz @ transform[:, :3, :3].transpose(1, 2) + transform[:, None, :3, 3]
    # The direct formula, not the matmul expansion, so distances near the radius are exact.
    dist = torch.cdist(q_in_s, s_xyz.to(q_xyz.dtype), compute_mode="donot_use_mm_for_euclid_dist")
    pair_valid = q_mask[:, :, None] & s_mask[:, None, :]
    dist = dist.masked_fill(~pair_valid, math.inf)  # (B, M, N)

    nearest_dist, q_nearest = dist.min(dim=2)  # (B, M): nearest column of each row
    s_nearest = dist.argmin(dim=1)  # (B, N): nearest row of each column
    rows = torch.arange(m, device=q_xyz.device).expand(batch, m)
    mutual = (torch.gather(s_nearest, 1, q_nearest) == rows) & (nearest_dist < match_radius) & q_mask

    gt_rows = torch.where(mutual, q_nearest, torch.full_like(q_nearest, n))
    # Scatter the mutual pairs into the columns; non-mutual rows write into a spare column n.
    gt_cols = torch.full((batch, n + 1), m, dtype=torch.long, device=q_xyz.device)
    gt_cols.scatter_(1, gt_rows, rows)
    return gt_rows, gt_cols[:, :n]


def _gap_rows(z: Tensor, gt: Tensor, row_mask: Tensor, col_mask: Tensor, margin: float) -> Tensor:
    """Row half of the gap loss.

    z: (B, R+1, C+1), gt: (B, R) in 0..C, row_mask: (B, R), col_mask: (B, C) -> (B,) mean_i L_i with
    L_i = log(1 + sum_{c != g(i)} max(0, Z[i, c] - Z[i, g(i)] + margin)) over real columns + dustbin.
    """
    n_cols = z.shape[2] - 1
    z_rows = z[:, :-1, :]
    gt = torch.where(row_mask, gt, torch.full_like(gt, n_cols))  # padded rows: any safe index
    positive = torch.gather(z_rows, 2, gt[..., None])  # (B, R, 1)
    columns = torch.arange(n_cols + 1, device=z.device)
    negative = _with_dustbin(col_mask)[:, None, :] & (columns != gt[..., None])  # (B, R, C+1)
    hinge = torch.relu(z_rows - positive + margin)
    per_row = torch.log1p(torch.where(negative, hinge, torch.zeros_like(hinge)).sum(dim=2))
    return _masked_mean(per_row, row_mask)


class GapLoss(nn.Module):
    """Gap loss (DFGAT default), REFERENCE section 2: (mean_i L_i + mean_j L_j) / 2, batch mean.

    The column half is the row half of Z^T with gt_cols, so every column is compared with its own
    positive Z[h(j), j] (not MDGAT's row-major positives) and swapping Q and S leaves the loss unchanged.
    """

    def __init__(self, margin: float = 0.5) -> None:
        super().__init__()
        self.margin = margin

    def forward(
        self,
        log_assignment: Tensor,
        gt_rows: Tensor,
        gt_cols: Tensor,
        q_mask: Tensor | None = None,
        s_mask: Tensor | None = None,
    ) -> Tensor:
        """log_assignment: (B, M+1, N+1), gt_rows: (B, M), gt_cols: (B, N), masks -> scalar."""
        m, n = gt_rows.shape[1], gt_cols.shape[1]
        q_mask = _default_mask(q_mask, log_assignment, m)
        s_mask = _default_mask(s_mask, log_assignment, n)
        rows = _gap_rows(log_assignment, gt_rows, q_mask, s_mask, self.margin)
        cols = _gap_rows(log_assignment.transpose(1, 2), gt_cols, s_mask, q_mask, self.margin)
        return ((rows + cols) / 2).mean()


class SuperGlueLoss(nn.Module):
    """Negative log-likelihood of the ground-truth assignment, each term normalised by its own count.

    Per pair: -mean_{matched (i, j)} Z[i, j] - mean_{unmatched i} Z[i, N] - mean_{unmatched j} Z[M, j];
    an empty term contributes 0. Batch mean of the per-pair sums.
    """

    def forward(
        self,
        log_assignment: Tensor,
        gt_rows: Tensor,
        gt_cols: Tensor,
        q_mask: Tensor | None = None,
        s_mask: Tensor | None = None,
    ) -> Tensor:
        """log_assignment: (B, M+1, N+1), gt_rows: (B, M), gt_cols: (B, N), masks -> scalar."""
        m, n = gt_rows.shape[1], gt_cols.shape[1]
        q_mask = _default_mask(q_mask, log_assignment, m)
        s_mask = _default_mask(s_mask, log_assignment, n)
        matched = q_mask & (gt_rows < n)
        safe_cols = torch.where(matched, gt_rows, torch.zeros_like(gt_rows))
        positive = torch.gather(log_assignment[:, :m, :], 2, safe_cols[..., None])[..., 0]  # (B, M)
        row_dustbin = log_assignment[:, :m, n]  # (B, M)
        col_dustbin = log_assignment[:, m, :n]  # (B, N)
        per_pair = -(
            _masked_mean(positive, matched)
            + _masked_mean(row_dustbin, q_mask & (gt_rows == n))
            + _masked_mean(col_dustbin, s_mask & (gt_cols == m))
        )
        return per_pair.mean()


def _triplet_rows(
    z: Tensor, gt: Tensor, row_mask: Tensor, col_mask: Tensor, margin: float
) -> tuple[Tensor, Tensor]:
    """Hardest-negative hinge of every matched row.

    z: (B, R+1, C+1), gt: (B, R), row_mask: (B, R), col_mask: (B, C)
    -> (hinge_sum: (B,), matched_count: (B,)) summed over matched real rows.
    """
    n_cols = z.shape[2] - 1
    z_rows = z[:, :-1, :]
    matched = row_mask & (gt < n_cols)
    gt = torch.where(matched, gt, torch.zeros_like(gt))
    positive = torch.gather(z_rows, 2, gt[..., None])[..., 0]  # (B, R)
    columns = torch.arange(n_cols + 1, device=z.device)
    negative = _with_dustbin(col_mask)[:, None, :] & (columns != gt[..., None])
    hardest = z_rows.masked_fill(~negative, torch.finfo(z.dtype).min).amax(dim=2)  # (B, R)
    hinge = torch.relu(margin + hardest - positive)
    return torch.where(matched, hinge, torch.zeros_like(hinge)).sum(dim=1), matched.sum(dim=1)


class TripletLoss(nn.Module):
    """Hardest-negative triplet loss on Z over matched rows and matched columns (REFERENCE section 2).

    Per pair: the mean of max(0, margin + Z[i, n*] - Z[i, g(i)]) over matched rows and of the column
    analogue over matched columns, taken together (n* = best other column or row, dustbin included);
    0 for a pair without matches. Batch mean.
    """

    def __init__(self, margin: float = 0.5) -> None:
        super().__init__()
        self.margin = margin

    def forward(
        self,
        log_assignment: Tensor,
        gt_rows: Tensor,
        gt_cols: Tensor,
        q_mask: Tensor | None = None,
        s_mask: Tensor | None = None,
    ) -> Tensor:
        """log_assignment: (B, M+1, N+1), gt_rows: (B, M), gt_cols: (B, N), masks -> scalar."""
        m, n = gt_rows.shape[1], gt_cols.shape[1]
        q_mask = _default_mask(q_mask, log_assignment, m)
        s_mask = _default_mask(s_mask, log_assignment, n)
        row_sum, row_count = _triplet_rows(log_assignment, gt_rows, q_mask, s_mask, self.margin)
        col_sum, col_count = _triplet_rows(
            log_assignment.transpose(1, 2), gt_cols, s_mask, q_mask, self.margin
        )
        per_pair = (row_sum + col_sum) / (row_count + col_count).clamp(min=1).to(row_sum.dtype)
        return per_pair.mean()


@torch.no_grad()
def extract_matches(
    log_assignment: Tensor,
    threshold: float = 0.0,
    q_mask: Tensor | None = None,
    s_mask: Tensor | None = None,
) -> tuple[Tensor, Tensor]:
    """Mutual argmax over the full (M+1) x (N+1) matrix, dustbins included (REFERENCE 1.7).

    log_assignment: (B, M+1, N+1), q_mask: (B, M), s_mask: (B, N)
    -> matches_q: (B, M) long in 0..N-1 or -1, confidence: (B, M) = exp(Z[i, matches_q[i]]), 0 if none.

    Row i is matched to column j when j is row i's argmax, i is column j's argmax, j is not the
    dustbin and exp(Z[i, j]) > threshold (compared as Z[i, j] > log(threshold), so threshold 0 never
    rejects a mutual match even when exp underflows). Padded rows/columns take no part.
    """
    batch, m1, n1 = log_assignment.shape
    m, n = m1 - 1, n1 - 1
    q_mask = _default_mask(q_mask, log_assignment, m)
    s_mask = _default_mask(s_mask, log_assignment, n)
    valid = _with_dustbin(q_mask)[:, :, None] & _with_dustbin(s_mask)[:, None, :]
    z = log_assignment.masked_fill(~valid, -math.inf)

    row_best, row_arg = z[:, :m, :].max(dim=2)  # (B, M) in 0..N
    col_arg = z[:, :, :n].argmax(dim=1)  # (B, N) in 0..M
    back = torch.gather(col_arg, 1, row_arg.clamp(max=n - 1))
    rows = torch.arange(m, device=z.device).expand(batch, m)
    matched = q_mask & (row_arg < n) & (back == rows)
    if threshold > 0:
        matched &= row_best > math.log(threshold)
    matches_q = torch.where(matched, row_arg, torch.full_like(row_arg, -1))
    confidence = torch.where(matched, row_best.exp(), torch.zeros_like(row_best))
    return matches_q, confidence
