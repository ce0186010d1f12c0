"""A tiny matcher built from the pieces (projection + attention + Sinkhorn + gap loss) overfits one pair."""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from dfgat.losses.matching import GapLoss
from dfgat.metrics.matching import f1_score, matching_scores
from dfgat.models.assignment import extract_matches, ground_truth_assignment
from dfgat.models.attention import DynamicGraphAttentionNetwork
from dfgat.models.sinkhorn import Sinkhorn


class TinyMatcher(nn.Module):
    def __init__(self, in_dim: int, width: int = 32) -> None:
        super().__init__()
        self.width = width
        self.project = nn.Linear(in_dim, width)
        # One top-k layer so the sparse path is trained too.
        self.gnn = DynamicGraphAttentionNetwork(width, heads=4, self_k=[None, 12], cross_k=[None, 12])
        self.sinkhorn = Sinkhorn(iterations=20)

    def forward(self, q_feat: Tensor, s_feat: Tensor) -> Tensor:
        """q_feat: (B, M, F), s_feat: (B, N, F) -> log_assignment: (B, M+1, N+1)."""
        src_desc, ref_desc = self.gnn(self.project(q_feat), self.project(s_feat))
        return self.sinkhorn(src_desc @ ref_desc.transpose(1, 2) / math.sqrt(self.width))


def _synthetic_pair(
    generator: torch.Generator,
) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
    """24 shared keypoints out of 32 per cloud, a known rigid transform, descriptors with noise.

    -> src_xyz: (1, 32, 3), ref_xyz: (1, 32, 3), transform_src_to_ref: (1, 4, 4), q_feat: (1, 32, 16),
    s_feat: (1, 32, 16).
    """
    m, shared, feat_dim = 32, 24, 16
    angle = math.radians(35.0)
    transform = torch.eye(4)
    transform[:3, :3] = torch.tensor(
        [[math.cos(angle), -math.sin(angle), 0.0], [math.sin(angle), math.cos(angle), 0.0], [0.0, 0.0, 1.0]]
    )
    transform[:3, 3] = torch.tensor([3.0, -1.0, 0.2])

    src_xyz = 40 * torch.rand(m, 3, generator=generator) - 20
    partners = src_xyz[:shared] @ transform[:3, :3].T + transform[:3, 3]
    partners += 0.02 * torch.randn(shared, 3, generator=generator)
    ref_xyz = torch.cat([partners, 40 * torch.rand(m - shared, 3, generator=generator) - 20])
    q_feat = torch.randn(m, feat_dim, generator=generator)
    s_feat = torch.cat(
        [
            q_feat[:shared] + 0.3 * torch.randn(shared, feat_dim, generator=generator),
            torch.randn(m - shared, feat_dim, generator=generator),
        ]
    )
    order = torch.randperm(m, generator=generator)  # partners must not sit on the diagonal
    return src_xyz[None], ref_xyz[order][None], transform[None], q_feat[None], s_feat[order][None]


def _f1(model: TinyMatcher, q_feat: Tensor, s_feat: Tensor, gt_rows: Tensor, num_s: int) -> float:
    with torch.no_grad():
        matches, _ = extract_matches(model(q_feat, s_feat))
    precision, _, recall = matching_scores(matches, gt_rows, num_s)
    return f1_score(precision, recall).item()


def test_tiny_matcher_overfits_one_pair() -> None:
    torch.manual_seed(0)
    src_xyz, ref_xyz, transform, q_feat, s_feat = _synthetic_pair(torch.Generator().manual_seed(0))
    gt_rows, gt_cols = ground_truth_assignment(src_xyz, ref_xyz, transform, match_radius=0.5)
    num_s = ref_xyz.shape[1]
    assert 20 <= int((gt_rows < num_s).sum()) <= 24

    model = TinyMatcher(in_dim=q_feat.shape[-1])
    assert _f1(model, q_feat, s_feat, gt_rows, num_s) < 0.5  # the untrained matcher is poor
    loss_fn = GapLoss(margin=0.5)
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    f1 = 0.0
    for step in range(300):
        loss = loss_fn(model(q_feat, s_feat), gt_rows, gt_cols)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        if step % 10 == 9:
            f1 = _f1(model, q_feat, s_feat, gt_rows, num_s)
            if f1 >= 0.95:
                break
    assert f1 >= 0.95, f"F1 {f1:.3f} after {step + 1} steps, loss {loss.item():.4f}"
