"""Optimisers built from the config's partial factories, shared by every LightningModule here."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

import torch


def optimizer_config(
    parameters: Iterable[torch.nn.Parameter],
    optimizer_factory: Callable[..., torch.optim.Optimizer],
    scheduler_factory: Callable[..., Any] | None,
    monitor: str | None = None,
) -> dict[str, Any]:
    """What `configure_optimizers` returns: the optimiser and, when configured, an epoch-wise scheduler.

    A ReduceLROnPlateau scheduler steps on the validation metric `monitor` (e.g. val/f1: the rate drops
    when it stops rising, the stop signal of a run with no fixed length); it needs one."""
    optimizer = optimizer_factory(params=parameters)
    if scheduler_factory is None:
        return {"optimizer": optimizer}
    scheduler = scheduler_factory(optimizer=optimizer)
    entry: dict[str, Any] = {"scheduler": scheduler, "interval": "epoch"}
    if isinstance(scheduler, torch.optim.lr_scheduler.ReduceLROnPlateau):
        if not monitor:
            raise ValueError(
                "model.scheduler is ReduceLROnPlateau: it steps on a validation metric; set "
                "model.scheduler_monitor (e.g. val/f1)"
            )
        entry["monitor"] = monitor
    return {"optimizer": optimizer, "lr_scheduler": entry}
