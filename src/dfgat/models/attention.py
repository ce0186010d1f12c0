"""Dynamic graph attention (REFERENCE 1.5): multi-head attention where each query keeps its top-k keys.

Descriptors are channels-last everywhere in this module: `(B, M, C)` for the source cloud (src) and
`(B, N, C)` for the reference cloud (ref), with padding masks `(B, M)` / `(B, N)` (True = real point).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn


def topk_attention(
    query: Tensor,
    key: Tensor,
    value: Tensor,
    topk: int | None = None,
    key_mask: Tensor | None = None,
    return_weights: bool = False,
) -> tuple[Tensor, Tensor | None]:
    """Scaled dot-product attention in which each query attends only to its `topk` highest-logit keys.

    query: (B, H, M, D), key: (B, H, N, D), value: (B, H, N, D), key_mask: (B, N) bool | None
    -> out: (B, H, M, D), weights: (B, H, M, N) dense attention weights if `return_weights` else None.

    The top-k is real: the k largest logits and their values are gathered and the softmax runs over
    those k only. `topk=None` or `topk >= N` is full attention. Padded keys are never attended to, so
    for a batch element with fewer than k real keys the effective k is its number of real keys.
    """
    if topk is not None and topk < 1:
        raise ValueError(f"topk must be None or at least 1, got {topk}")
    d = query.shape[-1]
    logits = torch.einsum("bhmd,bhnd->bhmn", query, key) / d**0.5
    # finfo.min rather than -inf: a query whose every key is padded (empty cloud) gets finite
    # weights instead of a NaN softmax.
    masked = torch.finfo(logits.dtype).min
    if key_mask is not None and bool(key_mask.all()):
        key_mask = None  # no padding: masking would only copy the logits
    if key_mask is not None:
        logits = logits.masked_fill(~key_mask[:, None, None, :], masked)

    n = key.shape[2]
    if topk is None or topk >= n:
        weights = torch.softmax(logits, dim=-1)
        out = torch.einsum("bhmn,bhnd->bhmd", weights, value)
        return out, (weights if return_weights else None)

    # unsorted: the softmax and the weighted sum do not care about order, and sorting costs a third
    top_logits, top_index = torch.topk(logits, topk, dim=-1, sorted=False)  # (B, H, M, k)
    b, h, m, k = top_index.shape
    if key_mask is not None:
        # Padded keys can still be among the k when a cloud has fewer than k real keys.
        top_valid = torch.gather(key_mask[:, None, None, :].expand(b, h, m, n), 3, top_index)
        top_logits = top_logits.masked_fill(~top_valid, masked)
    top_weights = torch.softmax(top_logits, dim=-1)  # (B, H, M, k)
    # Gather each query's k values: (B, H, M, k, D), then weight and sum over k.
    gathered = torch.gather(
        value[:, :, None, :, :].expand(b, h, m, n, d), 3, top_index[..., None].expand(b, h, m, k, d)
    )
    out = torch.einsum("bhmk,bhmkd->bhmd", top_weights, gathered)
    if not return_weights:
        return out, None
    dense = torch.zeros_like(logits).scatter(3, top_index, top_weights)
    return out, dense


class DynamicMultiHeadAttention(nn.Module):
    """Multi-head attention with per-head, per-query top-k key selection."""

    def __init__(self, width: int = 128, heads: int = 4) -> None:
        super().__init__()
        if width % heads:
            raise ValueError(f"width {width} is not divisible by heads {heads}")
        self.heads = heads
        self.proj_query = nn.Linear(width, width)
        self.proj_key = nn.Linear(width, width)
        self.proj_value = nn.Linear(width, width)
        self.merge = nn.Linear(width, width)

    def _split(self, x: Tensor) -> Tensor:
        """x: (B, K, C) -> (B, H, K, C/H)."""
        b, k, c = x.shape
        return x.view(b, k, self.heads, c // self.heads).transpose(1, 2)

    def forward(
        self,
        x: Tensor,
        source: Tensor,
        topk: int | None = None,
        source_mask: Tensor | None = None,
        return_weights: bool = False,
    ) -> tuple[Tensor, Tensor | None]:
        """x: (B, M, C) queries, source: (B, N, C) keys/values, source_mask: (B, N) bool | None
        -> message: (B, M, C), weights: (B, H, M, N) | None."""
        out, weights = topk_attention(
            self._split(self.proj_query(x)),
            self._split(self.proj_key(source)),
            self._split(self.proj_value(source)),
            topk=topk,
            key_mask=source_mask,
            return_weights=return_weights,
        )
        b, h, m, d = out.shape
        return self.merge(out.transpose(1, 2).reshape(b, m, h * d)), weights


class AttentionalPropagation(nn.Module):
    """One message pass: d_i <- d_i + MLP([d_i, message_i]) with a top-k attention message."""

    def __init__(self, width: int = 128, heads: int = 4, topk: int | None = None) -> None:
        super().__init__()
        self.topk = topk
        self.attention = DynamicMultiHeadAttention(width, heads)
        # LayerNorm normalises each point on its own, so padded points cannot leak into real ones
        # through batch statistics and batch size 1 works.
        self.mlp = nn.Sequential(
            nn.Linear(2 * width, 2 * width),
            nn.LayerNorm(2 * width),
            nn.ReLU(),
            nn.Linear(2 * width, width),
        )
        # Zero last bias: the update starts centred on zero, so the residual starts near identity.
        nn.init.zeros_(self.mlp[-1].bias)

    def forward(self, x: Tensor, source: Tensor, source_mask: Tensor | None = None) -> Tensor:
        """x: (B, M, C), source: (B, N, C), source_mask: (B, N) bool | None -> updated x: (B, M, C)."""
        message, _ = self.attention(x, source, topk=self.topk, source_mask=source_mask)
        return x + self.mlp(torch.cat([x, message], dim=-1))


class DynamicGraphAttentionNetwork(nn.Module):
    """L layers of (self-attention, cross-attention) applied to both clouds, then a linear projection.

    `self_k[l]` / `cross_k[l]` is the top-k of layer l's self / cross pass (None = full attention);
    the schedules of the paper live in `conf/model/schedule/*.yaml`. Each pass shares its weights
    between the two clouds, and both clouds are updated from the same (previous) descriptors.
    """

    def __init__(
        self,
        width: int = 128,
        heads: int = 4,
        *,
        self_k: Sequence[int | None],
        cross_k: Sequence[int | None],
    ) -> None:
        super().__init__()
        if len(self_k) != len(cross_k):
            raise ValueError(f"self_k has {len(self_k)} layers but cross_k has {len(cross_k)}")
        self.self_layers = nn.ModuleList(AttentionalPropagation(width, heads, k) for k in self_k)
        self.cross_layers = nn.ModuleList(AttentionalPropagation(width, heads, k) for k in cross_k)
        self.final_proj = nn.Linear(width, width)

    def forward(
        self,
        src_desc: Tensor,
        ref_desc: Tensor,
        src_mask: Tensor | None = None,
        ref_mask: Tensor | None = None,
    ) -> tuple[Tensor, Tensor]:
        """src_desc: (B, M, C), ref_desc: (B, N, C), src_mask: (B, M) bool | None, ref_mask: (B, N) bool | None
        -> (src_desc: (B, M, C), ref_desc: (B, N, C)).

        Padded points end with finite values that never influence the real points.
        """
        for self_layer, cross_layer in zip(self.self_layers, self.cross_layers):
            src_desc, ref_desc = (
                self_layer(src_desc, src_desc, src_mask),
                self_layer(ref_desc, ref_desc, ref_mask),
            )
            src_desc, ref_desc = (
                cross_layer(src_desc, ref_desc, ref_mask),
                cross_layer(ref_desc, src_desc, src_mask),
            )
        return self.final_proj(src_desc), self.final_proj(ref_desc)
