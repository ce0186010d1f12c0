"""Log-domain Sinkhorn: marginals, agreement with an independent NumPy version, padding, precision."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dfgat.models.sinkhorn import Sinkhorn, log_optimal_transport


def _np_logsumexp(x: np.ndarray, axis: int) -> np.ndarray:
    peak = x.max(axis=axis, keepdims=True)
    return (peak + np.log(np.exp(x - peak).sum(axis=axis, keepdims=True))).squeeze(axis)


def _np_sinkhorn(scores: np.ndarray, alpha: float, iterations: int) -> np.ndarray:
    """Float64 reference for one unpadded pair, written from REFERENCE 1.6."""
    m, n = scores.shape
    z = np.full((m + 1, n + 1), alpha, dtype=np.float64)
    z[:m, :n] = scores
    norm = -np.log(m + n)
    log_mu = np.concatenate([np.full(m, norm), [np.log(n) + norm]])
    log_nu = np.concatenate([np.full(n, norm), [np.log(m) + norm]])
    u, v = np.zeros(m + 1), np.zeros(n + 1)
    for _ in range(iterations):
        u = log_mu - _np_logsumexp(z + v[None, :], axis=1)
        v = log_nu - _np_logsumexp(z + u[:, None], axis=0)
    return z + u[:, None] + v[None, :] - norm


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_marginals_after_many_iterations(dtype: torch.dtype) -> None:
    torch.manual_seed(0)
    m, n = 7, 5
    scores = 2 * torch.randn(2, m, n, dtype=dtype)
    # The output already carries -norm, i.e. it is (M+N) times the normalised transport plan.
    plan = log_optimal_transport(scores, torch.tensor(1.0), iterations=100).exp()
    rows, cols = plan.sum(dim=2), plan.sum(dim=1)
    torch.testing.assert_close(rows[:, :m], torch.ones(2, m, dtype=dtype), atol=1e-3, rtol=0)
    torch.testing.assert_close(cols[:, :n], torch.ones(2, n, dtype=dtype), atol=1e-3, rtol=0)
    torch.testing.assert_close(rows[:, m], torch.full((2,), float(n), dtype=dtype), atol=1e-3, rtol=0)
    torch.testing.assert_close(cols[:, n], torch.full((2,), float(m), dtype=dtype), atol=1e-3, rtol=0)


@pytest.mark.parametrize("iterations", [1, 20, 100])
def test_matches_numpy_reference(iterations: int) -> None:
    rng = np.random.default_rng(1)
    scores = 3 * rng.standard_normal((6, 9))
    expected = _np_sinkhorn(scores, alpha=0.7, iterations=iterations)
    got64 = log_optimal_transport(torch.from_numpy(scores)[None], torch.tensor(0.7), iterations)[0]
    np.testing.assert_allclose(got64.numpy(), expected, atol=1e-10)
    got32 = log_optimal_transport(torch.from_numpy(scores).float()[None], torch.tensor(0.7), iterations)[0]
    assert got32.dtype == torch.float32
    np.testing.assert_allclose(got32.numpy(), expected, atol=1e-4)


def test_module_default_alpha_and_iterations() -> None:
    sinkhorn = Sinkhorn()
    assert sinkhorn.iterations == 20
    assert sinkhorn.alpha.item() == 1.0 and sinkhorn.alpha.requires_grad
    scores = torch.randn(1, 4, 3, dtype=torch.float64)
    expected = _np_sinkhorn(scores[0].numpy(), alpha=1.0, iterations=20)
    np.testing.assert_allclose(sinkhorn(scores)[0].detach().numpy(), expected, atol=1e-10)


def test_padding_uses_real_counts_and_gives_no_mass() -> None:
    torch.manual_seed(2)
    m, n, m_real, n_real = 6, 5, 4, 3
    scores = torch.randn(2, m, n, dtype=torch.float64)
    src_mask = torch.ones(2, m, dtype=torch.bool)
    ref_mask = torch.ones(2, n, dtype=torch.bool)
    src_mask[1, m_real:] = False
    ref_mask[1, n_real:] = False
    out = log_optimal_transport(scores, torch.tensor(1.0), 20, src_mask, ref_mask)

    # The unpadded element is unaffected by its neighbour's padding.
    np.testing.assert_allclose(out[0].numpy(), _np_sinkhorn(scores[0].numpy(), 1.0, 20), atol=1e-10)
    # The padded element equals its real sub-problem (dustbin marginals from M_b = 4, N_b = 3).
    rows = [*range(m_real), m]
    cols = [*range(n_real), n]
    expected = _np_sinkhorn(scores[1, :m_real, :n_real].numpy(), 1.0, 20)
    np.testing.assert_allclose(out[1][rows][:, cols].numpy(), expected, atol=1e-10)
    # Padded rows and columns receive exactly no mass.
    plan = out[1].exp()
    assert torch.all(plan[m_real:m] == 0)
    assert torch.all(plan[:, n_real:n] == 0)


def test_no_nan_in_values_or_gradients_with_padding() -> None:
    torch.manual_seed(3)
    sinkhorn = Sinkhorn(iterations=20)
    scores = (5 * torch.randn(3, 8, 6)).requires_grad_()
    src_mask = torch.ones(3, 8, dtype=torch.bool)
    ref_mask = torch.ones(3, 6, dtype=torch.bool)
    src_mask[1, 5:] = False
    ref_mask[1, :2] = False  # padding need not be at the end
    ref_mask[2] = False  # a support cloud without any keypoint
    out = sinkhorn(scores, src_mask, ref_mask)
    assert torch.isfinite(out).all()
    # A loss touching every entry, padded ones included, must still give finite gradients.
    (out.exp().sum() + out[0, :8, :6].sum() + out.clamp(min=-50).sum()).backward()
    assert torch.isfinite(scores.grad).all()
    assert torch.isfinite(sinkhorn.alpha.grad)
    assert torch.all(scores.grad[1, 5:] == 0) and torch.all(scores.grad[1, :, :2] == 0)
    # The empty support cloud sends every real query to the dustbin.
    torch.testing.assert_close(out[2, :8, 6].exp(), torch.ones(8), atol=1e-4, rtol=0)


def test_bfloat16_autocast_is_finite_and_close_to_float32() -> None:
    torch.manual_seed(4)
    sinkhorn = Sinkhorn()
    src_desc, ref_desc = torch.randn(2, 16, 32), torch.randn(2, 12, 32)
    src_mask = torch.ones(2, 16, dtype=torch.bool)
    src_mask[0, 10:] = False
    reference = sinkhorn(src_desc @ ref_desc.transpose(1, 2) / 32**0.5, src_mask)
    with torch.autocast(device_type="cpu", dtype=torch.bfloat16):
        scores = src_desc @ ref_desc.transpose(1, 2) / 32**0.5
        assert scores.dtype == torch.bfloat16
        out = sinkhorn(scores, src_mask)
    assert out.dtype == torch.float32
    assert torch.isfinite(out).all()
    torch.testing.assert_close(out.exp(), reference.exp(), atol=5e-3, rtol=0)
