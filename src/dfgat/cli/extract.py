"""dfgat-extract: run a trained backbone over the frames of a pair list and write the keypoint cache."""

from __future__ import annotations

from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from dfgat.cli.common import (
    config_dir,
    log,
    optional_count,
    print_config,
    reports_user_errors,
    required_value,
    save_run_info,
)


def extract(cfg: DictConfig) -> dict:
    import torch
    from hydra.core.hydra_config import HydraConfig

    from dfgat.data.pairs import PairProtocol, pair_list_path, read_pair_list
    from dfgat.pipelines.training_cache import ExtractionSettings, build_cache
    from dfgat.weights import load_backbone

    checkpoint = required_value(
        cfg, "ckpt_path", "pass ckpt_path=<a dfgat-train-backbone checkpoint or a weights file>"
    )
    torch_threads = optional_count(cfg, "torch_threads")
    if torch_threads:
        torch.set_num_threads(torch_threads)
    protocol = PairProtocol.from_config(OmegaConf.to_container(cfg.protocol, resolve=True))
    pair_lists = {
        split: read_pair_list(pair_list_path(cfg.paths.pairs_dir, split), protocol=protocol, split=split)
        for split in cfg.splits
    }
    backbone_config = OmegaConf.to_container(cfg.backbone, resolve=True) if cfg.backbone else None
    if backbone_config:
        backbone_config.pop("_target_", None)
    backbone = load_backbone(checkpoint, config=backbone_config)
    save_run_info(cfg, HydraConfig.get().runtime.output_dir)
    summary = build_cache(
        dataset_root=Path(cfg.data.root).resolve(),
        pair_lists=pair_lists,
        backbone=backbone,
        checkpoint_path=checkpoint,
        cache_dir=Path(cfg.cache_dir).resolve(),
        settings=ExtractionSettings(**OmegaConf.to_container(cfg.settings, resolve=True)),
        headings=OmegaConf.to_container(cfg.headings, resolve=True),
        protocol_fingerprint=protocol.fingerprint,
        overwrite=bool(cfg.overwrite),
        device=cfg.device,
    )
    log.info("keypoint cache: %s", summary)
    return summary


@hydra.main(version_base="1.3", config_path=config_dir(), config_name="extract")
@reports_user_errors("dfgat-extract")
def main(cfg: DictConfig) -> None:
    print_config(cfg, ("data", "protocol", "ckpt_path", "cache_dir", "headings", "settings"))
    extract(cfg)


if __name__ == "__main__":
    main()
