"""Operations on the assignment between two keypoint sets: the ground truth it is trained towards and the
matches read from it (REFERENCE 1.7). Losses, metrics, pipelines and training all use them.

Conventions: the log-assignment Z is `(B, M+1, N+1)`, row M / column N being the dustbins.
`gt_rows: (B, M)` holds each query keypoint's ground-truth column in 0..N (N = dustbin) and
`gt_cols: (B, N)` each support keypoint's ground-truth row in 0..M (M = dustbin). Masks are
`(B, M)` / `(B, N)` bool, True = real keypoint.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor


def default_mask(mask: Tensor | None, batch: int, size: int, device: torch.device) -> Tensor:
    """mask: (B, K) bool | None -> (B, K) bool on `device`, all True when None."""
    if mask is None:
        return torch.ones(batch, size, dtype=torch.bool, device=device)
    return mask.to(device=device, dtype=torch.bool)


def with_dustbin(mask: Tensor) -> Tensor:
    """mask: (B, K) bool -> (B, K+1) bool with the (always real) dustbin appended."""
    return torch.cat([mask, mask.new_ones(mask.shape[0], 1)], dim=1)


@torch.no_grad()
def ground_truth_assignment(
    src_xyz: Tensor,
    ref_xyz: Tensor,
    transform_src_to_ref: Tensor,
    match_radius: float = 0.5,
    src_mask: Tensor | None = None,
    ref_mask: Tensor | None = None,
) -> tuple[Tensor, Tensor]:
    """Mutual nearest neighbours within `match_radius` after mapping src into the frame of ref.

    src_xyz: (B, M, 3), ref_xyz: (B, N, 3), transform_src_to_ref: (B, 4, 4), src_mask: (B, M), ref_mask: (B, N)
    -> gt_rows: (B, M) long in 0..N, gt_cols: (B, N) long in 0..M (N / M = dustbin).

    i and j match when j is i's nearest real neighbour in ref, i is j's nearest real neighbour in src and
    their distance is strictly below `match_radius`; everything else, padding included, goes to the
    dustbin.
    """
    batch, m, _ = src_xyz.shape
    n = ref_xyz.shape[1]
    src_mask = default_mask(src_mask, batch, m, src_xyz.device)
    ref_mask = default_mask(ref_mask, batch, n, src_xyz.device)

    transform = transform_src_to_ref.to(src_xyz.dtype)
    src_in_ref = src_xyz @ transform[:, :3, :3].transpose(1, 2) + transform[:, None, :3, 3]
    # The direct formula, not the matmul expansion, so distances near the radius are exact.
    dist = torch.cdist(src_in_ref, ref_xyz.to(src_xyz.dtype), compute_mode="donot_use_mm_for_euclid_dist")
    pair_valid = src_mask[:, :, None] & ref_mask[:, None, :]
    dist = dist.masked_fill(~pair_valid, math.inf)  # (B, M, N)

    nearest_dist, src_nearest = dist.min(dim=2)  # (B, M): nearest column of each row
    ref_nearest = dist.argmin(dim=1)  # (B, N): nearest row of each column
    rows = torch.arange(m, device=src_xyz.device).expand(batch, m)
    mutual = (torch.gather(ref_nearest, 1, src_nearest) == rows) & (nearest_dist < match_radius) & src_mask

    gt_rows = torch.where(mutual, src_nearest, torch.full_like(src_nearest, n))
    # Scatter the mutual pairs into the columns; non-mutual rows write into a spare column n.
    gt_cols = torch.full((batch, n + 1), m, dtype=torch.long, device=src_xyz.device)
    gt_cols.scatter_(1, gt_rows, rows)
    return gt_rows, gt_cols[:, :n]


@torch.no_grad()
def extract_matches(
    log_assignment: Tensor,
    threshold: float = 0.0,
    src_mask: Tensor | None = None,
    ref_mask: Tensor | None = None,
) -> tuple[Tensor, Tensor]:
    """Mutual argmax over the full (M+1) x (N+1) matrix, dustbins included (REFERENCE 1.7).

    log_assignment: (B, M+1, N+1), src_mask: (B, M), ref_mask: (B, N)
    -> matches_q: (B, M) long in 0..N-1 or -1, confidence: (B, M) = exp(Z[i, matches_q[i]]), 0 if none.

    Row i is matched to column j when j is row i's argmax, i is column j's argmax, j is not the
    dustbin and exp(Z[i, j]) > threshold (compared as Z[i, j] > log(threshold), so threshold 0 never
    rejects a mutual match even when exp underflows). Padded rows/columns take no part.
    """
    batch, m1, n1 = log_assignment.shape
    m, n = m1 - 1, n1 - 1
    src_mask = default_mask(src_mask, batch, m, log_assignment.device)
    ref_mask = default_mask(ref_mask, batch, n, log_assignment.device)
    valid = with_dustbin(src_mask)[:, :, None] & with_dustbin(ref_mask)[:, None, :]
    z = log_assignment.masked_fill(~valid, -math.inf)

    row_best, row_arg = z[:, :m, :].max(dim=2)  # (B, M) in 0..N
    col_arg = z[:, :, :n].argmax(dim=1)  # (B, N) in 0..M
    back = torch.gather(col_arg, 1, row_arg.clamp(max=n - 1))
    rows = torch.arange(m, device=z.device).expand(batch, m)
    matched = src_mask & (row_arg < n) & (back == rows)
    if threshold > 0:
        matched &= row_best > math.log(threshold)
    matches_q = torch.where(matched, row_arg, torch.full_like(row_arg, -1))
    confidence = torch.where(matched, row_best.exp(), torch.zeros_like(row_best))
    return matches_q, confidence
