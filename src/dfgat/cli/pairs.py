"""dfgat-pairs: build a protocol's pair lists with ICP-refined ground truth (resumable)."""

from __future__ import annotations

from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from dfgat.cli.common import config_dir, log, print_config, reports_user_errors


def build_pairs(cfg: DictConfig) -> dict:
    from dfgat.data.pairs import PairProtocol, build_pair_lists

    protocol = PairProtocol.from_config(OmegaConf.to_container(cfg.protocol, resolve=True))
    if cfg.data.get("scans"):  # data=own: a folder of scans becomes a KITTI sequence first
        from dfgat.data.scan_import import import_scan_folder, odometry_settings

        imported = import_scan_folder(
            cfg.data.scans,
            Path(cfg.data.root).resolve(),
            poses=cfg.data.poses,
            pose_format=str(cfg.data.pose_format),
            odometry=odometry_settings(OmegaConf.to_container(cfg.data.odometry, resolve=True)),
            min_points=int(cfg.data.min_points),
            pairs=cfg.data.get("pairs"),
        )
        log.info("%s: %s", "reused" if imported["reused"] else "imported", imported)
    summary = build_pair_lists(
        dataset_root=Path(cfg.data.root).resolve(),
        protocol=protocol,
        output_dir=Path(cfg.paths.pairs_dir).resolve(),
        num_workers=int(cfg.num_workers),
        overwrite=bool(cfg.overwrite),
        splits=list(cfg.splits) if cfg.get("splits") else None,
    )
    for split, info in summary.items():
        state = "reused" if info["reused"] else f"built, {info.get('dropped', 0)} dropped"
        log.info("%s: %d pairs (%s) -> %s", split, info["pairs"], state, info["path"])
    return summary


@hydra.main(version_base="1.3", config_path=config_dir(), config_name="pairs")
@reports_user_errors("dfgat-pairs")
def main(cfg: DictConfig) -> None:
    print_config(cfg, ("data", "protocol", "paths"))
    build_pairs(cfg)


if __name__ == "__main__":
    main()
