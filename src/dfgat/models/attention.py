"""Dynamic graph attention: multi-head attention where each query keeps its top-k keys.

Descriptors are channels-last everywhere in this module: `(B, M, C)` for the source cloud (src) and
`(B, N, C)` for the reference cloud (ref), with padding masks `(B, M)` / `(B, N)` (True = real point).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn


def topk_attention(
    query: Tensor,
    key: Tensor,
    value: Tensor,
    topk: int | None = None,
    key_mask: Tensor | None = None,
    return_weights: bool = False,
    kernel: str = "fused",
) -> tuple[Tensor, Tensor | None]:
    """Scaled dot-product attention in which each query attends only to its `topk` highest-logit keys.

    query: (B, H, M, D), key: (B, H, N, D), value: (B, H, N, D), key_mask: (B, N) bool | None
    -> out: (B, H, M, D), weights: (B, H, M, N) dense attention weights if `return_weights` else None.

    The top-k is real: the k largest logits are chosen and the softmax runs over those k only (every
    other key gets weight exactly 0). `topk=None` or `topk >= N` is full attention. Padded keys are
    never attended to, so for a batch element with fewer than k real keys the effective k is its
    number of real keys.

    How: the chosen keys become an additive mask (0 kept, finfo.min dropped) of one fused
    `scaled_dot_product_attention`, whose backward is a dense matmul. Gathering each query's k values
    instead, (B, H, M, k, D), costs a scatter into a (B, H, M, N, D) gradient in the backward pass:
    five times slower at K = 256 on a CPU (bench/train_throughput.py).

    `kernel="gathered"` computes the same attention that slower way, in the sum order of the
    matchers trained before the fused kernel (the shipped one among them), so that their training
    runs repeat bit for bit; the two kernels agree to float32 rounding.
    """
    if topk is not None and topk < 1:
        raise ValueError(f"topk must be None or at least 1, got {topk}")
    if kernel == "gathered":
        return gathered_topk_attention(query, key, value, topk, key_mask, return_weights)
    if kernel != "fused":
        raise ValueError(f"attention kernel must be one of {ATTENTION_KERNELS}, got {kernel!r}")
    if key_mask is not None and bool(key_mask.all()):
        key_mask = None  # no padding: masking would only cost time
    if topk is not None and topk < key.shape[2]:
        bias = topk_bias(query, key, topk, key_mask)  # (B, H, M, N)
    elif key_mask is not None:
        bias = _key_bias(key_mask, query.dtype)  # (B, 1, 1, N)
    else:
        bias = None
    out = F.scaled_dot_product_attention(query, key, value, attn_mask=bias)
    if not return_weights:
        return out, None
    logits = torch.einsum("bhmd,bhnd->bhmn", query, key) / query.shape[-1] ** 0.5
    return out, torch.softmax(logits if bias is None else logits + bias, dim=-1)


# the ways `topk_attention` can compute the same attention (its docstring says when each is used)
ATTENTION_KERNELS = ("fused", "gathered")


def gathered_topk_attention(
    query: Tensor,
    key: Tensor,
    value: Tensor,
    topk: int | None = None,
    key_mask: Tensor | None = None,
    return_weights: bool = False,
) -> tuple[Tensor, Tensor | None]:
    """`topk_attention` with each query's k logits and values gathered: a softmax over the k, then
    the k values weighted and summed, (B, H, M, k, D). Shapes as `topk_attention`."""
    d = query.shape[-1]
    logits = torch.einsum("bhmd,bhnd->bhmn", query, key) / d**0.5
    masked = torch.finfo(logits.dtype).min  # finite: an all-padded query gets uniform weights
    if key_mask is not None and bool(key_mask.all()):
        key_mask = None
    if key_mask is not None:
        logits = logits.masked_fill(~key_mask[:, None, None, :], masked)
    n = key.shape[2]
    if topk is None or topk >= n:
        weights = torch.softmax(logits, dim=-1)
        out = torch.einsum("bhmn,bhnd->bhmd", weights, value)
        return out, (weights if return_weights else None)
    top_logits, top_index = torch.topk(logits, topk, dim=-1, sorted=False)  # (B, H, M, k)
    b, h, m, k = top_index.shape
    if key_mask is not None:  # padded keys are among the k when a cloud has fewer than k real keys
        top_valid = torch.gather(key_mask[:, None, None, :].expand(b, h, m, n), 3, top_index)
        top_logits = top_logits.masked_fill(~top_valid, masked)
    top_weights = torch.softmax(top_logits, dim=-1)  # (B, H, M, k)
    gathered = torch.gather(
        value[:, :, None, :, :].expand(b, h, m, n, d), 3, top_index[..., None].expand(b, h, m, k, d)
    )  # (B, H, M, k, D)
    out = torch.einsum("bhmk,bhmkd->bhmd", top_weights, gathered)
    if not return_weights:
        return out, None
    return out, torch.zeros_like(logits).scatter(3, top_index, top_weights)


def set_attention_kernel(network: nn.Module, kernel: str) -> None:
    """Make every attention in `network` compute with `kernel` (one of ATTENTION_KERNELS). A way of
    computing, not a weight: checkpoints and bundles do not record it."""
    if kernel not in ATTENTION_KERNELS:
        raise ValueError(f"attention kernel must be one of {ATTENTION_KERNELS}, got {kernel!r}")
    for module in network.modules():
        if isinstance(module, DynamicMultiHeadAttention):
            module.kernel = kernel


def _key_bias(key_mask: Tensor, dtype: torch.dtype) -> Tensor:
    """key_mask: (B, N) bool -> (B, 1, 1, N): 0 at real keys, finfo.min at padded ones.

    finfo.min rather than -inf: a query whose every key is padded (empty cloud) gets finite, uniform
    weights instead of a NaN softmax."""
    bias = torch.zeros(key_mask.shape, dtype=dtype, device=key_mask.device)
    return bias.masked_fill_(~key_mask, torch.finfo(dtype).min)[:, None, None, :]


@torch.no_grad()
def topk_bias(query: Tensor, key: Tensor, topk: int, key_mask: Tensor | None = None) -> Tensor:
    """query: (B, H, M, D), key: (B, H, N, D), key_mask: (B, N) bool | None -> (B, H, M, N) additive
    attention mask: 0 at each query's `topk` highest-logit real keys, finfo.min elsewhere.

    A choice of keys, without gradient: the logits that train are computed by the attention."""
    logits = torch.einsum("bhmd,bhnd->bhmn", query, key) / query.shape[-1] ** 0.5
    dropped = torch.finfo(logits.dtype).min
    if key_mask is not None:
        logits.masked_fill_(~key_mask[:, None, None, :], dropped)
    # unsorted: only the set matters, and sorting costs a third
    top_index = torch.topk(logits, topk, dim=-1, sorted=False).indices  # (B, H, M, k)
    bias = torch.full_like(logits, dropped).scatter_(3, top_index, 0.0)
    if key_mask is not None:  # padded keys are among the k when a cloud has fewer than k real keys
        bias.masked_fill_(~key_mask[:, None, None, :], dropped)
    return bias.to(query.dtype)


class DynamicMultiHeadAttention(nn.Module):
    """Multi-head attention with per-head, per-query top-k key selection."""

    def __init__(self, width: int = 128, heads: int = 4) -> None:
        super().__init__()
        if width % heads:
            raise ValueError(f"width {width} is not divisible by heads {heads}")
        self.heads = heads
        self.kernel = "fused"  # how topk_attention computes (set_attention_kernel)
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
            kernel=self.kernel,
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
