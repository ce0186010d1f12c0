"""The three matching losses on Z = log P (the ground truth they compare with:
`dfgat.models.assignment.ground_truth_assignment`).

Conventions: Z is `(B, M+1, N+1)`, row M / column N being the dustbins.
`gt_rows: (B, M)` holds each query keypoint's ground-truth column in 0..N (N = dustbin) and
`gt_cols: (B, N)` each support keypoint's ground-truth row in 0..M (M = dustbin). Masks are
`(B, M)` / `(B, N)` bool, True = real keypoint; padded rows/columns never enter a loss. Every loss is
computed per pair and then averaged over the batch.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from dfgat.models.assignment import default_mask, with_dustbin


def _masked_mean(values: Tensor, mask: Tensor) -> Tensor:
    """values: (B, K), mask: (B, K) bool -> (B,) mean over the masked entries, 0 where there are none."""
    total = torch.where(mask, values, torch.zeros_like(values)).sum(dim=1)
    return total / mask.sum(dim=1).clamp(min=1).to(values.dtype)


def _gap_rows(
    z: Tensor, gt: Tensor, row_mask: Tensor, col_mask: Tensor, margin: float, balanced: bool = False
) -> Tensor:
    """Row half of the gap loss.

    z: (B, R+1, C+1), gt: (B, R) in 0..C, row_mask: (B, R), col_mask: (B, C) -> (B,) mean_i L_i with
    L_i = log(1 + sum_{c != g(i)} max(0, Z[i, c] - Z[i, g(i)] + margin)) over real columns + dustbin.
    `balanced`: the mean over matched rows and the mean over dustbin rows (g(i) = C) averaged, each
    group weighing half whatever its size (a group without rows leaves the other alone).
    """
    n_cols = z.shape[2] - 1
    z_rows = z[:, :-1, :]
    gt = torch.where(row_mask, gt, torch.full_like(gt, n_cols))  # padded rows: any safe index
    positive = torch.gather(z_rows, 2, gt[..., None])  # (B, R, 1)
    columns = torch.arange(n_cols + 1, device=z.device)
    negative = with_dustbin(col_mask)[:, None, :] & (columns != gt[..., None])  # (B, R, C+1)
    hinge = torch.relu(z_rows - positive + margin)
    per_row = torch.log1p(torch.where(negative, hinge, torch.zeros_like(hinge)).sum(dim=2))
    if not balanced:
        return _masked_mean(per_row, row_mask)
    matched, unmatched = row_mask & (gt < n_cols), row_mask & (gt == n_cols)
    has_matched, has_unmatched = matched.any(dim=1), unmatched.any(dim=1)
    groups = (has_matched.to(z.dtype) + has_unmatched.to(z.dtype)).clamp(min=1)
    return (_masked_mean(per_row, matched) + _masked_mean(per_row, unmatched)) / groups


class GapLoss(nn.Module):
    """Gap loss (DFGAT default): (mean_i L_i + mean_j L_j) / 2, batch mean.

    The column half is the row half of Z^T with gt_cols, so every column is compared with its own
    positive Z[h(j), j] (not MDGAT's row-major positives) and swapping src and ref leaves the loss unchanged.

    `balanced=True` is not the paper's loss: each half averages its matched rows and its dustbin rows
    separately and weighs the two groups equally. As written, the mean runs over every row, and with
    few keypoints matchable (15-25 % on the synthetic pairs) the dustbin rows dominate it, so sending
    every row to the dustbin is a cheap minimum; the balanced form tests that explanation.
    """

    def __init__(self, margin: float = 0.5, balanced: bool = False) -> None:
        super().__init__()
        self.margin = margin
        self.balanced = balanced

    def forward(
        self,
        log_assignment: Tensor,
        gt_rows: Tensor,
        gt_cols: Tensor,
        src_mask: Tensor | None = None,
        ref_mask: Tensor | None = None,
    ) -> Tensor:
        """log_assignment: (B, M+1, N+1), gt_rows: (B, M), gt_cols: (B, N), masks -> scalar."""
        m, n = gt_rows.shape[1], gt_cols.shape[1]
        src_mask = default_mask(src_mask, log_assignment.shape[0], m, log_assignment.device)
        ref_mask = default_mask(ref_mask, log_assignment.shape[0], n, log_assignment.device)
        rows = _gap_rows(log_assignment, gt_rows, src_mask, ref_mask, self.margin, self.balanced)
        cols = _gap_rows(
            log_assignment.transpose(1, 2), gt_cols, ref_mask, src_mask, self.margin, self.balanced
        )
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
        src_mask: Tensor | None = None,
        ref_mask: Tensor | None = None,
    ) -> Tensor:
        """log_assignment: (B, M+1, N+1), gt_rows: (B, M), gt_cols: (B, N), masks -> scalar."""
        m, n = gt_rows.shape[1], gt_cols.shape[1]
        src_mask = default_mask(src_mask, log_assignment.shape[0], m, log_assignment.device)
        ref_mask = default_mask(ref_mask, log_assignment.shape[0], n, log_assignment.device)
        matched = src_mask & (gt_rows < n)
        safe_cols = torch.where(matched, gt_rows, torch.zeros_like(gt_rows))
        positive = torch.gather(log_assignment[:, :m, :], 2, safe_cols[..., None])[..., 0]  # (B, M)
        row_dustbin = log_assignment[:, :m, n]  # (B, M)
        col_dustbin = log_assignment[:, m, :n]  # (B, N)
        per_pair = -(
            _masked_mean(positive, matched)
            + _masked_mean(row_dustbin, src_mask & (gt_rows == n))
            + _masked_mean(col_dustbin, ref_mask & (gt_cols == m))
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
    negative = with_dustbin(col_mask)[:, None, :] & (columns != gt[..., None])
    hardest = z_rows.masked_fill(~negative, torch.finfo(z.dtype).min).amax(dim=2)  # (B, R)
    hinge = torch.relu(margin + hardest - positive)
    return torch.where(matched, hinge, torch.zeros_like(hinge)).sum(dim=1), matched.sum(dim=1)


class TripletLoss(nn.Module):
    """Hardest-negative triplet loss on Z over matched rows and matched columns.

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
        src_mask: Tensor | None = None,
        ref_mask: Tensor | None = None,
    ) -> Tensor:
        """log_assignment: (B, M+1, N+1), gt_rows: (B, M), gt_cols: (B, N), masks -> scalar."""
        m, n = gt_rows.shape[1], gt_cols.shape[1]
        src_mask = default_mask(src_mask, log_assignment.shape[0], m, log_assignment.device)
        ref_mask = default_mask(ref_mask, log_assignment.shape[0], n, log_assignment.device)
        row_sum, row_count = _triplet_rows(log_assignment, gt_rows, src_mask, ref_mask, self.margin)
        col_sum, col_count = _triplet_rows(
            log_assignment.transpose(1, 2), gt_cols, ref_mask, src_mask, self.margin
        )
        per_pair = (row_sum + col_sum) / (row_count + col_count).clamp(min=1).to(row_sum.dtype)
        return per_pair.mean()
