"""Dynamic (top-k) attention, the propagation layers, the network and the decay-schedule configs."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

from dfgat.models.attention import AttentionalPropagation, DynamicGraphAttentionNetwork, topk_attention
from helpers.configs import CONFIG_DIR

SCHEDULE_DIR = Path(CONFIG_DIR) / "model" / "schedule"
FULL = None
EXPECTED_SCHEDULES = {
    "dfgat": ([FULL] * 5 + [128, 128, 64, 64], [FULL] * 9),
    "variant1": ([128] * 7 + [64, 64], [256] * 9),
    "variant2": ([FULL] * 5 + [128, 128, 64, 64], [FULL] * 5 + [128, 128, 64, 64]),
    "full": ([FULL] * 9, [FULL] * 9),
}


def _qkv(b: int = 2, h: int = 4, m: int = 5, n: int = 7, d: int = 8) -> tuple[torch.Tensor, ...]:
    torch.manual_seed(0)
    return torch.randn(b, h, m, d), torch.randn(b, h, n, d), torch.randn(b, h, n, d)


@pytest.mark.parametrize("topk", [None, 3, 7])
def test_the_gathered_kernel_computes_the_fused_kernels_attention(topk) -> None:
    query, key, value = _qkv(n=7)
    key_mask = torch.tensor([[True] * 7, [True] * 4 + [False] * 3])
    fused, fused_weights = topk_attention(query, key, value, topk, key_mask, return_weights=True)
    gathered, weights = topk_attention(query, key, value, topk, key_mask, True, kernel="gathered")
    torch.testing.assert_close(gathered, fused)
    torch.testing.assert_close(weights, fused_weights)
    with pytest.raises(ValueError, match="one of"):
        topk_attention(query, key, value, topk, kernel="einsum")


@pytest.mark.parametrize("topk", [7, 10])
def test_topk_at_least_number_of_keys_is_full_attention(topk: int) -> None:
    query, key, value = _qkv(n=7)
    full, full_weights = topk_attention(query, key, value, None, return_weights=True)
    out, weights = topk_attention(query, key, value, topk, return_weights=True)
    torch.testing.assert_close(out, full)
    torch.testing.assert_close(weights, full_weights)
    reference = torch.softmax(query @ key.transpose(-1, -2) / 8**0.5, dim=-1) @ value
    torch.testing.assert_close(full, reference)


def test_topk_keeps_exactly_k_largest_logits_per_query_and_head() -> None:
    query, key, value = _qkv(n=7)
    out, weights = topk_attention(query, key, value, 3, return_weights=True)
    assert weights.shape == (2, 4, 5, 7)
    assert torch.all((weights > 0).sum(dim=-1) == 3)
    torch.testing.assert_close(weights.sum(dim=-1), torch.ones(2, 4, 5))
    logits = query @ key.transpose(-1, -2) / 8**0.5
    kept = torch.zeros_like(logits, dtype=torch.bool).scatter(3, logits.topk(3, dim=-1).indices, True)
    assert torch.equal(weights > 0, kept)
    # Softmax over the kept logits only, and the output is those weights applied to the values.
    expected = torch.softmax(logits.masked_fill(~kept, float("-inf")), dim=-1)
    torch.testing.assert_close(weights, expected)
    torch.testing.assert_close(out, weights @ value)


def test_padded_keys_never_selected_and_k_clipped_to_real_keys() -> None:
    query, key, value = _qkv(n=7)
    key_mask = torch.ones(2, 7, dtype=torch.bool)
    key_mask[1, 4:] = False  # element 1 has 4 real keys
    key_mask[0, 0] = False
    out, weights = topk_attention(query, key, value, 5, key_mask, return_weights=True)
    assert torch.all(weights[~key_mask[:, None, None, :].expand_as(weights)] == 0)
    assert torch.all((weights[0] > 0).sum(dim=-1) == 5)
    assert torch.all((weights[1] > 0).sum(dim=-1) == 4)
    # k = 5 >= 4 real keys: element 1 gets full attention over its real keys.
    full, _ = topk_attention(query, key, value, None, key_mask)
    torch.testing.assert_close(out[1], full[1])
    unpadded, _ = topk_attention(query[1:], key[1:, :, :4], value[1:, :, :4], None)
    torch.testing.assert_close(out[1:], unpadded)


def test_topk_gradients_flow_to_selected_keys_only() -> None:
    query, key, value = _qkv(n=7)
    value.requires_grad_()
    out, _ = topk_attention(query, key, value, 1)
    out.sum().backward()
    # With k = 1, gradient reaches exactly the value rows that are some query's best key.
    best = (query @ key.transpose(-1, -2)).argmax(dim=-1)  # (B, H, M)
    selected = torch.zeros(2, 4, 7, dtype=torch.bool).scatter(2, best, True)
    assert torch.equal(value.grad.abs().sum(dim=-1) > 0, selected)


def test_propagation_last_bias_is_zero() -> None:
    layer = AttentionalPropagation(width=16, heads=4, topk=3)
    assert torch.all(layer.mlp[-1].bias == 0)
    assert layer.mlp[0].in_features == 32 and layer.mlp[0].out_features == 32
    assert layer.mlp[-1].out_features == 16


@pytest.mark.parametrize("name", sorted(EXPECTED_SCHEDULES))
def test_schedule_configs_give_the_reference_table(name: str) -> None:
    conf = OmegaConf.load(SCHEDULE_DIR / f"{name}.yaml")
    assert conf.name == name
    self_k, cross_k = OmegaConf.to_container(conf.self_k), OmegaConf.to_container(conf.cross_k)
    assert (self_k, cross_k) == EXPECTED_SCHEDULES[name]
    net = DynamicGraphAttentionNetwork(width=16, heads=4, self_k=self_k, cross_k=cross_k)
    assert [layer.topk for layer in net.self_layers] == self_k
    assert [layer.topk for layer in net.cross_layers] == cross_k


def test_network_with_padding_matches_unpadded_and_backpropagates() -> None:
    torch.manual_seed(1)
    net = DynamicGraphAttentionNetwork(width=32, heads=4, self_k=[None, 4], cross_k=[3, None])
    src_desc = torch.randn(2, 10, 32, requires_grad=True)
    ref_desc = torch.randn(2, 8, 32, requires_grad=True)
    src_mask = torch.ones(2, 10, dtype=torch.bool)
    ref_mask = torch.ones(2, 8, dtype=torch.bool)
    src_mask[1, 6:] = False
    ref_mask[1, 5:] = False
    q_out, s_out = net(src_desc, ref_desc, src_mask, ref_mask)
    assert q_out.shape == (2, 10, 32) and s_out.shape == (2, 8, 32)
    assert torch.isfinite(q_out).all() and torch.isfinite(s_out).all()

    # Padding changes nothing for the real points.
    q_alone, s_alone = net(src_desc[1:, :6], ref_desc[1:, :5])
    torch.testing.assert_close(q_out[1:, :6], q_alone, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(s_out[1:, :5], s_alone, atol=1e-5, rtol=1e-5)

    loss = (q_out[src_mask] ** 2).sum() + (s_out[ref_mask] ** 2).sum()
    loss.backward()
    assert torch.isfinite(src_desc.grad).all() and src_desc.grad[0].abs().sum() > 0
    assert torch.all(src_desc.grad[1, 6:] == 0) and torch.all(ref_desc.grad[1, 5:] == 0)
    for name, param in net.named_parameters():
        assert param.grad is not None and torch.isfinite(param.grad).all(), name


def test_propagation_attends_to_its_topk_only() -> None:
    # the layer's own top-k reaches the attention: with k = 2 of 20 keys the update differs from full
    # attention, and moving a key outside every query's top 2 changes nothing
    torch.manual_seed(3)
    layer = AttentionalPropagation(width=16, heads=2, topk=2)
    x, source = torch.randn(1, 3, 16), torch.randn(1, 20, 16)
    sparse = layer(x, source)
    full = AttentionalPropagation(width=16, heads=2, topk=None)
    full.load_state_dict(layer.state_dict())
    assert not torch.allclose(sparse, full(x, source), atol=1e-4)
    _, weights = layer.attention(x, source, topk=2, return_weights=True)
    unused = int(torch.nonzero(weights.sum(dim=(0, 1, 2)) == 0)[0])
    moved = source.clone()
    moved[0, unused] *= 0.999  # small enough to stay outside every top 2
    _, moved_weights = layer.attention(x, moved, topk=2, return_weights=True)
    assert torch.equal(moved_weights > 0, weights > 0)
    torch.testing.assert_close(layer(x, moved), sparse)


def test_network_schedule_reaches_every_layer() -> None:
    torch.manual_seed(4)
    sparse = DynamicGraphAttentionNetwork(width=16, heads=2, self_k=[3, 3], cross_k=[2, 2])
    full = DynamicGraphAttentionNetwork(width=16, heads=2, self_k=[None, None], cross_k=[None, None])
    full.load_state_dict(sparse.state_dict())
    src_desc, ref_desc = torch.randn(1, 8, 16), torch.randn(1, 9, 16)
    assert not torch.allclose(sparse(src_desc, ref_desc)[0], full(src_desc, ref_desc)[0], atol=1e-4)


def test_network_rejects_mismatched_schedules() -> None:
    with pytest.raises(ValueError):
        DynamicGraphAttentionNetwork(width=16, heads=4, self_k=[None], cross_k=[None, None])


def test_network_under_bfloat16_autocast_is_finite() -> None:
    torch.manual_seed(2)
    net = DynamicGraphAttentionNetwork(width=32, heads=4, self_k=[None, 4], cross_k=[4, None])
    src_desc, ref_desc = torch.randn(2, 10, 32), torch.randn(2, 8, 32)
    ref_mask = torch.ones(2, 8, dtype=torch.bool)
    ref_mask[0, 2:] = False  # fewer real keys than k
    with torch.autocast(device_type="cpu", dtype=torch.bfloat16):
        q_out, s_out = net(src_desc, ref_desc, ref_mask=ref_mask)
    assert torch.isfinite(q_out.float()).all() and torch.isfinite(s_out.float()).all()
