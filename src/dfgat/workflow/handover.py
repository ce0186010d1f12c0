"""Which checkpoint of a finished training run the next stage takes.

A training run folder (dfgat-train-backbone, dfgat-train) holds checkpoints/last.ckpt (the true last
state, dfgat.lit.callbacks.LastCheckpoint) and the one checkpoint that Lightning's ModelCheckpoint
kept (save_top_k 1: the best validation value of the monitored metric, or the latest epoch when no
metric is monitored). The rule is named, never a file listing's last line:
    last   checkpoints/last.ckpt
    best   the checkpoint ModelCheckpoint recorded as best in last.ckpt's callback state
"""

from __future__ import annotations

from pathlib import Path

from dfgat.checkpoints import CheckpointError, read_checkpoint

RULES = ("best", "last")


def chosen_checkpoint(run_dir: str | Path, rule: str) -> Path:
    """The checkpoint of the training run in `run_dir` that `rule` ("best" or "last") names.

    Raises ValueError for an unknown rule and CheckpointError naming the folder when the run left no
    such checkpoint (it did not finish an epoch, or it is not a training run folder)."""
    if rule not in RULES:
        raise ValueError(f"checkpoint rule {rule!r}: expected one of {', '.join(RULES)}")
    folder = Path(run_dir) / "checkpoints"
    last = folder / "last.ckpt"
    if not last.is_file():
        raise CheckpointError(f"{folder}: no last.ckpt (the training run there has not finished an epoch)")
    if rule == "last":
        return last
    best = _recorded_best(read_checkpoint(last))
    if best is not None:
        # the run folder may have moved since: the file is looked up beside last.ckpt by its name
        candidate = folder / Path(best).name
        if candidate.is_file():
            return candidate
    kept = sorted(folder.glob("epoch_*.ckpt"))
    if len(kept) == 1:
        return kept[0]
    raise CheckpointError(
        f"{folder}: the best checkpoint is not recorded in last.ckpt and {len(kept)} epoch_*.ckpt files "
        "are there (expected one): pass the checkpoint by path"
    )


def _recorded_best(checkpoint: dict) -> str | None:
    """ModelCheckpoint's best_model_path from a Lightning checkpoint's callback states, if any."""
    for key, state in (checkpoint.get("callbacks") or {}).items():
        if (
            str(key).startswith("ModelCheckpoint")
            and isinstance(state, dict)
            and state.get("best_model_path")
        ):
            return str(state["best_model_path"])
    return None
