"""A Lightning callback that splits each training step's wall time by phase and records its loss.

Used by bench/train_throughput.py, which adds it to a real `dfgat-train` / `dfgat-train-backbone` run
of any dfgat revision (`+callbacks.step_timer={_target_: step_timer.StepTimer, ...}`, with bench/ on
PYTHONPATH), so it relies only on Lightning's hooks and torch's DataLoader, never on dfgat's code.

Phases of step i (the wall time from the end of step i-1 to the end of step i):
  data      time inside the training DataLoader iterator's __next__ (batches from the workers, or
            built in this process with num_workers=0)
  forward   on_train_batch_start -> zero_grad (training_step: the network, the loss, less `log`)
  backward  on_before_backward -> on_after_backward
  optimiser zero_grad -> backward, and on_after_backward -> on_train_batch_end (the parameter update)
  logging   LightningModule.log inside the step, and the loggers' log_metrics / save
  other     the rest: Lightning's loop, moving the batch, epoch ends
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import lightning as L
from torch.utils.data import dataloader as torch_dataloader

PHASES = ("data", "forward", "backward", "optimiser", "logging", "other")


class StepTimer(L.Callback):
    """Writes {"steps": [{"wall", phases..., "loss"}...], "config": {...}} to `out` when fitting ends."""

    def __init__(self, out: str):
        self.out = Path(out)
        self.steps: list[dict[str, float]] = []
        self._data = 0.0
        self._logging = 0.0
        self._marks: dict[str, float] = {}
        self._last_end = 0.0
        self._data_at_last_end = self._logging_at_last_end = 0.0
        self._patched: list[tuple[Any, str, Any]] = []

    # -- timing of code outside the module's hooks, by wrapping it for the run's duration
    def _wrap(self, owner: Any, name: str, counter: str) -> None:
        original = getattr(owner, name)

        def timed(*args: Any, **kwargs: Any) -> Any:
            start = time.perf_counter()
            try:
                return original(*args, **kwargs)
            finally:
                setattr(self, counter, getattr(self, counter) + time.perf_counter() - start)

        self._patched.append((owner, name, original))
        setattr(owner, name, timed)

    def on_fit_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._wrap(torch_dataloader._BaseDataLoaderIter, "__next__", "_data")
        self._wrap(pl_module, "log", "_logging")
        for logger in trainer.loggers:
            self._wrap(logger, "log_metrics", "_logging")
            self._wrap(logger, "save", "_logging")
        self._last_end = time.perf_counter()
        self._data_at_last_end = self._data
        self._logging_at_last_end = self._logging

    def on_train_batch_start(
        self, trainer: L.Trainer, pl_module: L.LightningModule, batch: Any, batch_idx: int
    ):
        self._marks = {"start": time.perf_counter(), "logging": self._logging}

    def on_before_zero_grad(self, trainer: L.Trainer, pl_module: L.LightningModule, optimizer: Any) -> None:
        self._marks.setdefault("zero_grad", time.perf_counter())
        self._marks.setdefault("logging_in_step", self._logging)

    def on_before_backward(self, trainer: L.Trainer, pl_module: L.LightningModule, loss: Any) -> None:
        self._marks["backward"] = time.perf_counter()
        self._marks.setdefault("logging_in_step", self._logging)

    def on_after_backward(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._marks["after_backward"] = time.perf_counter()

    def on_train_batch_end(
        self, trainer: L.Trainer, pl_module: L.LightningModule, outputs: Any, batch: Any, batch_idx: int
    ) -> None:
        end = time.perf_counter()
        marks = self._marks
        zero_grad = marks.get("zero_grad", marks["backward"])
        logging_in_step = marks["logging_in_step"] - marks["logging"]
        step = {
            "wall": end - self._last_end,
            "data": self._data - self._data_at_last_end,
            "forward": zero_grad - marks["start"] - logging_in_step,
            "backward": marks["after_backward"] - marks["backward"],
            "optimiser": (marks["backward"] - zero_grad) + (end - marks["after_backward"]),
            # the loggers write between a step's end and the next step's start: a step's logging is
            # what was logged since the previous step's end
            "logging": self._logging - self._logging_at_last_end,
        }
        step["other"] = step["wall"] - sum(step[phase] for phase in PHASES[:-1])
        loss = outputs["loss"] if isinstance(outputs, dict) else outputs
        step["loss"] = float(loss)
        self.steps.append(step)
        self._data_at_last_end, self._logging_at_last_end = self._data, self._logging
        self._last_end = time.perf_counter()

    def on_fit_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        for owner, name, original in reversed(self._patched):
            setattr(owner, name, original)
        self._patched.clear()
        self.out.parent.mkdir(parents=True, exist_ok=True)
        self.out.write_text(json.dumps({"steps": self.steps, "num_training_batches": _batches(trainer)}))


def _batches(trainer: L.Trainer) -> float | None:
    count = trainer.num_training_batches
    return None if count == float("inf") else float(count)
