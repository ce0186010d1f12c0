"""Operations on the assignment between two keypoint sets: the ground truth it is trained towards and the
matches read from it. Losses, metrics, pipelines and training all use them.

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


# how a keypoint's ground-truth partner is chosen:
#   mutual  i and j are each other's nearest keypoint under the pose, closer than the radius (dfgat's
#           default: a one-to-one assignment, what the Sinkhorn layer can represent)
#   mdgat   each side on its own: j is i's nearest keypoint within the radius, whoever j's nearest is
#           (MDGAT's released code, whose test pairs the paper's Table 1 uses; mutual_check off)
GROUND_TRUTH_RULES = ("mutual", "mdgat")


def check_rule(rule: str) -> str:
    if rule not in GROUND_TRUTH_RULES:
        raise ValueError(f"ground-truth rule {rule!r}: expected one of {GROUND_TRUTH_RULES}")
    return rule


@torch.no_grad()
def ground_truth_assignment(
    src_xyz: Tensor,
    ref_xyz: Tensor,
    transform_src_to_ref: Tensor,
    match_radius: float = 0.5,
    src_mask: Tensor | None = None,
    ref_mask: Tensor | None = None,
    rule: str = "mutual",
) -> tuple[Tensor, Tensor]:
    """Each keypoint's ground-truth partner after mapping src into the frame of ref, by `rule`.

    src_xyz: (B, M, 3), ref_xyz: (B, N, 3), transform_src_to_ref: (B, 4, 4), src_mask: (B, M), ref_mask: (B, N)
    -> gt_rows: (B, M) long in 0..N, gt_cols: (B, N) long in 0..M (N / M = dustbin).

    mutual: i and j match when j is i's nearest real neighbour in ref, i is j's nearest real neighbour
    in src and their distance is strictly below `match_radius`; gt_rows and gt_cols are one one-to-one
    assignment. mdgat: gt_rows[i] is i's nearest real neighbour in ref when closer than the radius,
    gt_cols[j] likewise in src, each side on its own (two rows may share a column). Everything else,
    padding included, goes to the dustbin.
    """
    check_rule(rule)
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
    ref_nearest_dist, ref_nearest = dist.min(dim=1)  # (B, N): nearest row of each column
    if rule == "mdgat":
        gt_rows = torch.where(
            (nearest_dist < match_radius) & src_mask, src_nearest, torch.full_like(src_nearest, n)
        )
        gt_cols = torch.where(
            (ref_nearest_dist < match_radius) & ref_mask, ref_nearest, torch.full_like(ref_nearest, m)
        )
        return gt_rows, gt_cols
    rows = torch.arange(m, device=src_xyz.device).expand(batch, m)
    mutual = (torch.gather(ref_nearest, 1, src_nearest) == rows) & (nearest_dist < match_radius) & src_mask

    gt_rows = torch.where(mutual, src_nearest, torch.full_like(src_nearest, n))
    # Scatter the mutual pairs into the columns; non-mutual rows write into a spare column n.
    gt_cols = torch.full((batch, n + 1), m, dtype=torch.long, device=src_xyz.device)
    gt_cols.scatter_(1, gt_rows, rows)
    return gt_rows, gt_cols[:, :n]


def matchable_share(gt_rows: Tensor, num_ref: int, src_mask: Tensor | None = None) -> Tensor:
    """gt_rows: (B, M) in 0..N (N = num_ref = dustbin), src_mask: (B, M) -> (B,) float: the share of
    each pair's real source keypoints that have a ground-truth partner. The detector's limit on
    how many keypoints any matcher can match correctly (recall is counted over these keypoints), and
    the positive share MDGAT filters test pairs by (>= 10 %)."""
    mask = default_mask(src_mask, gt_rows.shape[0], gt_rows.shape[1], gt_rows.device)
    matched = ((gt_rows < num_ref) & mask).sum(dim=1).float()
    return matched / mask.sum(dim=1).clamp(min=1).float()


@torch.no_grad()
def extract_matches(
    log_assignment: Tensor,
    threshold: float = 0.0,
    src_mask: Tensor | None = None,
    ref_mask: Tensor | None = None,
) -> tuple[Tensor, Tensor]:
    """Mutual argmax over the full (M+1) x (N+1) matrix, dustbins included.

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
