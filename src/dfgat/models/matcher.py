"""The DFGAT matcher: encoder -> dynamic graph attention -> scores -> Sinkhorn.

Pair naming: src is the source cloud (M keypoints), ref the reference (N keypoints), and the
ground-truth transform maps src into ref (a batch's keys `src` and `ref` hold them).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from torch import Tensor, nn

from dfgat.checkpoints import (
    CheckpointError,
    build_recorded,
    check_state_dict,
)
from dfgat.models.attention import DynamicGraphAttentionNetwork
from dfgat.models.encoders import build_encoder, plain_config
from dfgat.models.sinkhorn import Sinkhorn

# The keypoint count the paper's schedules are written for (K = 256).
SCHEDULE_KEYPOINTS = 256


def adapt_schedule(
    ks: Sequence[int | None],
    num_layers: int | None = None,
    num_keypoints: int | None = None,
    schedule_keypoints: int = SCHEDULE_KEYPOINTS,
) -> list[int | None]:
    """A per-layer top-k list written for 9 layers and 256 keypoints -> the same profile elsewhere.

    num_layers: keep the decay's shape over fewer (or more) layers by sampling the schedule at evenly
    spaced positions, first and last layer included (9 -> 5 layers: entries 0, 2, 4, 6, 8).
    num_keypoints: scale every k by num_keypoints / schedule_keypoints (rounded, at least 1), so that
    "128 of 256" stays "half of the keys" with 128 keypoints, and 256 (= full) stays full.
    None entries (full attention) stay None.
    """
    ks = list(ks)
    if not ks:
        raise ValueError("a schedule needs at least one layer")
    if num_layers is not None and num_layers != len(ks):
        if num_layers < 1:
            raise ValueError(f"num_layers must be at least 1, got {num_layers}")
        last = len(ks) - 1
        positions = (
            [0] if num_layers == 1 else [round(i * last / (num_layers - 1)) for i in range(num_layers)]
        )
        ks = [ks[p] for p in positions]
    if num_keypoints is not None and num_keypoints != schedule_keypoints:
        ratio = num_keypoints / schedule_keypoints
        ks = [None if k is None else max(1, round(int(k) * ratio)) for k in ks]
    return [None if k is None else int(k) for k in ks]


def scheduled_attention_network(
    width: int,
    heads: int,
    schedule: Mapping[str, Any],
    num_layers: int | None = None,
    num_keypoints: int | None = None,
    schedule_keypoints: int = SCHEDULE_KEYPOINTS,
) -> DynamicGraphAttentionNetwork:
    """The graph network of a decay schedule (`conf/model/schedule/*.yaml`: name, self_k, cross_k),
    adapted to `num_layers` and `num_keypoints` with `adapt_schedule`."""
    self_k = adapt_schedule(schedule["self_k"], num_layers, num_keypoints, schedule_keypoints)
    cross_k = adapt_schedule(schedule["cross_k"], num_layers, num_keypoints, schedule_keypoints)
    return DynamicGraphAttentionNetwork(width, heads, self_k=self_k, cross_k=cross_k)


class DFGATMatcher(nn.Module):
    """Encodes both clouds, runs the graph network, scores every pair and solves the assignment.

    forward(src, ref): each a mapping of one cloud's padded tensors (see `dfgat.models.encoders`), with
    `mask`: (B, M) / (B, N) bool -> scores: (B, M, N) = <d_q, d_s> / sqrt(width),
    log_assignment: (B, M+1, N+1) float32 (row M / column N = dustbins).
    """

    def __init__(self, encoder: nn.Module, gnn: DynamicGraphAttentionNetwork, sinkhorn: Sinkhorn, width: int):
        super().__init__()
        encoder_width = getattr(encoder, "width", width)
        gnn_width = gnn.final_proj.out_features
        if encoder_width != width or gnn_width != width:
            raise ValueError(
                f"width {width}, but the encoder gives {encoder_width} and the graph network {gnn_width}"
            )
        self.encoder = encoder
        self.gnn = gnn
        self.sinkhorn = sinkhorn
        self.width = width

    def forward(self, src: Mapping[str, Tensor], ref: Mapping[str, Tensor]) -> tuple[Tensor, Tensor]:
        return self.assign(*self.embed(src, ref), src["mask"], ref["mask"])

    def embed(self, src: Mapping[str, Tensor], ref: Mapping[str, Tensor]) -> tuple[Tensor, Tensor]:
        """Encoder and graph network -> final descriptors src_desc: (B, M, W), ref_desc: (B, N, W)."""
        src_mask, ref_mask = src["mask"], ref["mask"]
        # padded points are zeroed: they are masked everywhere downstream, this only keeps them tidy
        src_desc = self.encoder(src) * src_mask[..., None]
        ref_desc = self.encoder(ref) * ref_mask[..., None]
        return self.gnn(src_desc, ref_desc, src_mask, ref_mask)

    def assign(
        self, src_desc: Tensor, ref_desc: Tensor, src_mask: Tensor, ref_mask: Tensor
    ) -> tuple[Tensor, Tensor]:
        """Final descriptors -> scores: (B, M, N), log_assignment: (B, M+1, N+1)."""
        scores = src_desc @ ref_desc.transpose(1, 2) / math.sqrt(self.width)
        return scores, self.sinkhorn(scores, src_mask, ref_mask)

    @property
    def config(self) -> dict[str, Any]:
        """Everything `build_matcher` needs to rebuild this network, as plain Python values."""
        return {
            "width": self.width,
            "heads": self.gnn.self_layers[0].attention.heads,
            "self_k": [layer.topk for layer in self.gnn.self_layers],
            "cross_k": [layer.topk for layer in self.gnn.cross_layers],
            "sinkhorn_iterations": self.sinkhorn.iterations,
            "encoder": plain_config(getattr(self.encoder, "config", {"name": type(self.encoder).__name__})),
        }


def build_matcher(config: Mapping[str, Any]) -> DFGATMatcher:
    """A recorded `DFGATMatcher.config` (e.g. a checkpoint's `matcher_config`) -> a fresh matcher."""
    gnn = DynamicGraphAttentionNetwork(
        config["width"], config["heads"], self_k=config["self_k"], cross_k=config["cross_k"]
    )
    return DFGATMatcher(
        build_encoder(config["encoder"]), gnn, Sinkhorn(config["sinkhorn_iterations"]), config["width"]
    )


def matcher_from_record(
    config: Mapping[str, Any], state: Mapping[str, Any], source: str | Path
) -> DFGATMatcher:
    """A trained matcher, in eval mode, from a recorded `DFGATMatcher.config` and its plain state dict
    (the network's own keys; the file formats are `dfgat.weights`'); `source` names the file in
    CheckpointError."""
    matcher = build_recorded(source, lambda **recorded: build_matcher(recorded), config, "matcher_config")
    check_state_dict(source, "state_dict (matcher.*)", state, matcher)
    try:
        matcher.load_state_dict(state)
    except RuntimeError as error:
        raise CheckpointError(f"{source}: weights do not fit its matcher_config ({error})") from error
    return matcher.eval()
