"""Log-domain optimal transport with a learnable dustbin, batched with padding masks."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from dfgat.models.assignment import default_mask

# Log-assignment given to padded rows/columns, and used inside the iterations to switch them off.
# Finite (not -inf) so that no `inf - inf` can appear in the forward pass or the gradients; exp() of it
# is exactly 0 in float32 and float64.
MASKED_LOG_VALUE = -1e9


def log_optimal_transport(
    scores: Tensor,
    alpha: Tensor,
    iterations: int,
    src_mask: Tensor | None = None,
    ref_mask: Tensor | None = None,
) -> Tensor:
    """Sinkhorn in log space on the dustbin-augmented score matrix.

    scores: (B, M, N), alpha: () dustbin score, src_mask: (B, M) bool, ref_mask: (B, N) bool
    -> log_assignment: (B, M+1, N+1), row M and column N being the dustbins.

    Each batch element b uses its own real counts M_b, N_b: marginals mu = [1]*M_b + [N_b] and
    nu = [1]*N_b + [M_b], both scaled by 1/(M_b+N_b); the output is Z + u + v - norm, so real rows and
    columns sum to 1 and the dustbins to N_b and M_b. Padded rows/columns carry MASKED_LOG_VALUE.
    The computation runs in float32 (float64 if the scores are float64), with autocast disabled, and
    returns that dtype.
    """
    batch, m, n = scores.shape
    device = scores.device
    dtype = torch.promote_types(scores.dtype, torch.float32)
    src_mask = default_mask(src_mask, batch, m, device)
    ref_mask = default_mask(ref_mask, batch, n, device)

    with torch.autocast(device_type=device.type, enabled=False):
        scores = scores.to(dtype)
        alpha = alpha.to(device=device, dtype=dtype)
        # The dustbin row/column is always real, whatever the padding.
        true_col = torch.ones(batch, 1, dtype=torch.bool, device=device)
        row_valid = torch.cat([src_mask, true_col], dim=1)  # (B, M+1)
        col_valid = torch.cat([ref_mask, true_col], dim=1)  # (B, N+1)
        valid = row_valid[:, :, None] & col_valid[:, None, :]  # (B, M+1, N+1)

        z = torch.cat([scores, alpha.expand(batch, m, 1)], dim=2)
        z = torch.cat([z, alpha.expand(batch, 1, n + 1)], dim=1)
        z = torch.where(valid, z, torch.full_like(z, MASKED_LOG_VALUE))

        m_real = src_mask.sum(dim=1).to(dtype)  # (B,)
        n_real = ref_mask.sum(dim=1).to(dtype)
        # clamp: an empty pair (M_b = N_b = 0) must stay finite rather than produce log(0).
        norm = -torch.log((m_real + n_real).clamp(min=1.0))  # (B,)
        log_mu = _log_marginal(src_mask, n_real, norm)  # (B, M+1)
        log_nu = _log_marginal(ref_mask, m_real, norm)  # (B, N+1)

        u = torch.zeros_like(log_mu)
        v = torch.zeros_like(log_nu)
        for _ in range(iterations):
            u = log_mu - torch.logsumexp(z + v[:, None, :], dim=2)
            v = log_nu - torch.logsumexp(z + u[:, :, None], dim=1)

        log_assignment = z + u[:, :, None] + v[:, None, :] - norm[:, None, None]
        return torch.where(valid, log_assignment, torch.full_like(log_assignment, MASKED_LOG_VALUE))


def _log_marginal(mask: Tensor, other_count: Tensor, norm: Tensor) -> Tensor:
    """mask: (B, K) bool, other_count: (B,), norm: (B,) -> log marginal (B, K+1).

    Real entries get log(1) + norm, the dustbin log(other_count) + norm, padded entries
    MASKED_LOG_VALUE (they must receive no mass).
    """
    neg = torch.full_like(mask, MASKED_LOG_VALUE, dtype=norm.dtype)
    real = torch.where(mask, norm[:, None].expand_as(neg), neg)
    # A dustbin facing an empty cloud must absorb nothing; log(0) would be -inf.
    safe_count = other_count.clamp(min=1.0)
    dustbin = torch.where(
        other_count > 0, torch.log(safe_count) + norm, torch.full_like(norm, MASKED_LOG_VALUE)
    )
    return torch.cat([real, dustbin[:, None]], dim=1)


class Sinkhorn(nn.Module):
    """Differentiable partial assignment with one learnable dustbin score `alpha` (initialised to 1.0)."""

    def __init__(self, iterations: int = 20, alpha_init: float = 1.0) -> None:
        super().__init__()
        self.iterations = iterations
        self.alpha = nn.Parameter(torch.tensor(float(alpha_init)))

    def forward(
        self, scores: Tensor, src_mask: Tensor | None = None, ref_mask: Tensor | None = None
    ) -> Tensor:
        """scores: (B, M, N), src_mask: (B, M) bool | None, ref_mask: (B, N) bool | None
        -> log_assignment: (B, M+1, N+1) (float32, or float64 for float64 scores)."""
        return log_optimal_transport(scores, self.alpha, self.iterations, src_mask, ref_mask)
