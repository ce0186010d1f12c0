"""Optimisers built from the config's partial factories, shared by every LightningModule here."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

import torch


def optimizer_config(
    parameters: Iterable[torch.nn.Parameter],
    optimizer_factory: Callable[..., torch.optim.Optimizer],
    scheduler_factory: Callable[..., Any] | None,
) -> dict[str, Any]:
    """What `configure_optimizers` returns: the optimiser and, when configured, an epoch-wise scheduler."""
    optimizer = optimizer_factory(params=parameters)
    if scheduler_factory is None:
        return {"optimizer": optimizer}
    return {
        "optimizer": optimizer,
        "lr_scheduler": {"scheduler": scheduler_factory(optimizer=optimizer), "interval": "epoch"},
    }
