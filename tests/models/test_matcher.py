"""The matcher's scores: descriptor dot products scaled by 1/sqrt(width), then Sinkhorn."""

from __future__ import annotations

import math

import torch
from torch import nn

from dfgat.models.attention import DynamicGraphAttentionNetwork
from dfgat.models.matcher import DFGATMatcher
from dfgat.models.sinkhorn import Sinkhorn


def test_scores_are_dot_products_over_sqrt_width() -> None:
    torch.manual_seed(0)
    width = 16
    gnn = DynamicGraphAttentionNetwork(width, 2, self_k=[None], cross_k=[None])
    matcher = DFGATMatcher(nn.Identity(), gnn, Sinkhorn(iterations=5), width)
    src_desc, ref_desc = torch.randn(2, 6, width), torch.randn(2, 7, width)
    src_mask, ref_mask = torch.ones(2, 6, dtype=torch.bool), torch.ones(2, 7, dtype=torch.bool)
    scores, log_assignment = matcher.assign(src_desc, ref_desc, src_mask, ref_mask)
    torch.testing.assert_close(scores, src_desc @ ref_desc.transpose(1, 2) / math.sqrt(width))
    torch.testing.assert_close(log_assignment, matcher.sinkhorn(scores, src_mask, ref_mask))
