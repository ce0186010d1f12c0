"""The fit-then-test loop every training job shares (dfgat-train-backbone, dfgat-train, the recipes)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from omegaconf import DictConfig, ListConfig

from dfgat.workflow.job import log, print_config, save_run_info

# the packages a callback or logger config may build objects of below its own `_target_` (a
# DFGAT_CONFIG_DIR file is code dfgat runs: a `_target_` anywhere else is refused, not run)
NESTED_TARGET_PACKAGES = ("lightning", "pytorch_lightning", "torch", "torchmetrics", "dfgat")


def _targets(node: Any, where: str) -> list[tuple[str, str]]:
    """(config key, `_target_`) of every node under `node` that builds an object."""
    found = []
    if isinstance(node, DictConfig):
        if "_target_" in node:
            found.append((where, str(node._target_)))
        for key in node:
            if key != "_target_":
                found += _targets(node._get_node(key), f"{where}.{key}")
    elif isinstance(node, ListConfig):
        for index, item in enumerate(node):
            found += _targets(item, f"{where}[{index}]")
    return found


def check_targets(section: DictConfig | None, kind: type, key: str) -> None:
    """Refuse, before anything is built, an entry at `key` (loggers, callbacks) whose `_target_` is
    not a `kind` class (a function, a class of another kind), or that builds objects below it from
    outside NESTED_TARGET_PACKAGES: named by key, never imported to be run."""
    from hydra.utils import get_object

    expected = f"{kind.__module__}.{kind.__name__}"
    for name, entry in (section or {}).items():
        if entry is None or "_target_" not in entry:
            continue
        where = f"{key}.{name}"
        try:
            target = get_object(str(entry._target_))  # imported, not called
        except (ImportError, ValueError) as error:
            raise ValueError(f"{where}._target_={entry._target_}: {' '.join(str(error).split())}") from error
        if not (isinstance(target, type) and issubclass(target, kind)):
            raise ValueError(f"{where}._target_={entry._target_}: not a {expected} class")
        for nested, value in _targets(entry, where)[1:]:
            if value.split(".")[0] not in NESTED_TARGET_PACKAGES:
                raise ValueError(
                    f"{nested}._target_={value}: a {key} entry builds objects of "
                    f"{', '.join(NESTED_TARGET_PACKAGES)} only"
                )


def check_loggers_and_callbacks(cfg: DictConfig) -> None:
    from lightning.pytorch.callbacks import Callback
    from lightning.pytorch.loggers import Logger

    check_targets(cfg.get("logger"), Logger, "logger")
    check_targets(cfg.get("callbacks"), Callback, "callbacks")


def instantiate_list(section: DictConfig | None) -> list[Any]:
    """A config mapping of `_target_` entries (loggers, callbacks) -> the built objects; their targets
    were checked when the job started (`check_loggers_and_callbacks`)."""
    from hydra.utils import instantiate

    return [
        instantiate(entry) for entry in (section or {}).values() if entry is not None and "_target_" in entry
    ]


def read_ckpt_path(path: str | Path) -> dict[str, Any]:
    """The Lightning checkpoint a config's `ckpt_path` names; a missing, truncated or foreign file
    raises CheckpointError with a message that names the key and the file."""
    from dfgat.checkpoints import CheckpointError, read_checkpoint

    try:
        checkpoint = read_checkpoint(path)
    except CheckpointError as error:
        raise CheckpointError(f"ckpt_path={error}") from error
    if not isinstance(checkpoint, dict) or "state_dict" not in checkpoint:
        raise CheckpointError(f"ckpt_path={path}: not a Lightning checkpoint (no 'state_dict')")
    return checkpoint


def check_checkpoint(path: str | None) -> str | None:
    """Refuse an unusable checkpoint before any work; returns the path."""
    if path is None:
        return None
    read_ckpt_path(path)
    return str(Path(path).expanduser())


# settings of a network that no weight depends on: a fine-tune may change them (the matcher's top-k
# attention edges scale with the keypoint count, so a matcher trained at 256 keypoints starts a
# 512-keypoint run with its k doubled)
RUNTIME_SETTINGS = {"matcher": ("self_k", "cross_k", "sinkhorn_iterations")}


def start_from_weights(model: Any, path: str) -> str:
    """Fine-tuning: copy the weights of a bundle's (or a checkpoint's) networks into the module's
    networks of the same names (`backbone` of BackboneModule, `matcher` of MatcherModule, both of
    JointModule). The config must build those architectures: a difference is refused by name.
    Returns the networks' names ("backbone", "matcher" or "backbone and matcher")."""
    from dfgat.checkpoints import CheckpointError
    from dfgat.files.settings import describe_differences, settings_differences
    from dfgat.weights import starting_network

    names = [name for name in ("backbone", "matcher") if hasattr(model, name)]
    starts = {name: starting_network(path, name) for name in names}
    for name, start in starts.items():
        differences = settings_differences(start.config, getattr(model, name).config)
        for key in RUNTIME_SETTINGS.get(name, ()):  # no weights depend on them: the config's own apply
            differences.pop(key, None)
        if differences:
            raise CheckpointError(
                f"init_weights={path}: its {name} is not the one this config builds "
                f"({describe_differences(differences)}; stored = the file's, now = the config's); "
                f"set model.{name} to match (experiment=backbone_finetune, experiment=finetune and "
                "experiment=joint do for the shipped weights)"
            )
    for name, start in starts.items():  # all checked before any is loaded
        getattr(model, name).load_state_dict(start.state_dict())
    return " and ".join(names)


def start_lightning_job(cfg: DictConfig, printed: tuple[str, ...]) -> tuple[Path, Any, Any]:
    """What a training or testing job does once its inputs are checked: print the config keys
    `printed`, record the run folder, set torch's threads, seed everything, and build the datamodule
    and the module -> (the run folder, datamodule, module)."""
    import lightning as L
    import torch
    from hydra.core.hydra_config import HydraConfig
    from hydra.utils import instantiate

    check_loggers_and_callbacks(cfg)  # a config folder is code: nothing built before this
    print_config(cfg, printed)
    output_dir = Path(HydraConfig.get().runtime.output_dir)
    save_run_info(cfg, output_dir)
    if cfg.get("torch_threads"):
        # on a small CPU the loader workers need the other cores: oversubscribed OpenMP is far slower
        torch.set_num_threads(int(cfg.torch_threads))
    L.seed_everything(cfg.seed, workers=True)
    return output_dir, instantiate(cfg.datamodule), instantiate(cfg.model)


def train(cfg: DictConfig) -> dict[str, float]:
    """Fit (resuming from ckpt_path when given), then test the best checkpoint; returns the metrics."""
    from hydra.utils import instantiate

    # refused before anything is written or built
    ckpt_path = check_checkpoint(cfg.get("ckpt_path"))
    if not cfg.get("train", True) and ckpt_path is None and not cfg.get("init_weights"):
        raise ValueError(
            "train=false tests a trained model: pass ckpt_path=<a checkpoint of this task> "
            "or init_weights=<a weights bundle, or shipped>"
        )
    output_dir, datamodule, model = start_lightning_job(
        cfg, ("data", "protocol", "datamodule", "model", "trainer", "seed", "ckpt_path")
    )
    if cfg.get("init_weights") and (cfg.get("train", True) or ckpt_path is None):
        # a fine-tune's start, or (train=false) the weights tested as they are
        if ckpt_path is None:
            name = start_from_weights(model, str(cfg.init_weights))
            log.info("fine-tuning: the %s starts from %s", name, cfg.init_weights)
        else:  # a resumed fine-tune: its checkpoint holds the weights trained so far
            log.info(
                "resuming from %s (init_weights=%s was read when the run began)", ckpt_path, cfg.init_weights
            )
    loggers = instantiate_list(cfg.get("logger"))
    callbacks = instantiate_list(cfg.get("callbacks"))
    trainer = instantiate(cfg.trainer, logger=loggers or False, callbacks=callbacks)
    try:
        if cfg.get("train", True):
            # Lightning's own reads of a checkpoint with the weights-only unpickler too: the file
            # could change after check_checkpoint read it
            trainer.fit(model=model, datamodule=datamodule, ckpt_path=ckpt_path, weights_only=True)
        metrics = {k: float(v) for k, v in trainer.callback_metrics.items()}
        if cfg.get("test", True):
            best = getattr(trainer.checkpoint_callback, "best_model_path", "") or None
            trainer.test(
                model=model,
                datamodule=datamodule,
                ckpt_path=best if cfg.get("train", True) else ckpt_path,
                weights_only=True,
            )
            metrics.update({k: float(v) for k, v in trainer.callback_metrics.items()})
    finally:
        # one crashed job must not leave a logger open for the rest of a multirun
        for logger in loggers:
            if type(logger).__name__ == "WandbLogger":
                import wandb

                wandb.finish()
    log.info("metrics: %s", {k: round(v, 4) for k, v in metrics.items()})
    log.info("outputs in %s", output_dir)
    return metrics


def optimized_metric(cfg: DictConfig, metrics: dict[str, float]) -> float | None:
    """The value a Hydra sweeper optimises (cfg.optimized_metric), or None."""
    name = cfg.get("optimized_metric")
    if not name:
        return None
    if name not in metrics:
        if not cfg.get("train", True):
            return None  # an evaluation-only run logs no validation metric
        raise KeyError(f"optimized_metric={name!r} was not logged; logged: {sorted(metrics)}")
    return metrics[name]
