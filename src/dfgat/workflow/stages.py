"""The data stages of dfgat, one function each: a composed config in, the stage's work done (or
reused, when an earlier run finished it with the same settings), a summary out. The entry points
(dfgat-synth, dfgat-pairs, dfgat-extract) and the recipes run these same functions; the evaluation
stage is `dfgat.workflow.evaluation`, the trainings `dfgat.workflow.training`."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from dfgat.workflow.job import log, optional_count, print_config, required_value, save_run_info


def synthesise(cfg: DictConfig) -> dict:
    """The embedded synthetic dataset in the KITTI odometry layout (conf/synth.yaml): its sequences
    written under cfg.data.root, or reused when they were written with the same settings."""
    print_config(cfg, ("data", "sensor"))
    from dfgat.data.synthetic.generate import check_generation_request, generate_dataset
    from dfgat.viz.birdseye import render_birds_eye

    root = Path(cfg.data.root).resolve()
    generator = cfg.data.generator
    # by the keys the user set, before anything is written
    check_generation_request(
        list(cfg.data.sequences),
        generator.frames_per_sequence,
        list(generator.indoor_sequences),
        keys={
            "sequences": "data.sequences",
            "frames_per_sequence": "data.generator.frames_per_sequence",
            "indoor_sequences": "data.generator.indoor_sequences",
        },
    )
    summary = generate_dataset(
        root=root,
        sequences=list(cfg.data.sequences),
        frames_per_sequence=int(generator.frames_per_sequence),
        seed=int(generator.seed),
        sensor_cfg=OmegaConf.to_container(cfg.sensor, resolve=True),
        scene_cfg=OmegaConf.to_container(generator.scene, resolve=True),
        motion_skew=bool(generator.motion_skew),
        overwrite=bool(cfg.overwrite),
        indoor_sequences=list(generator.indoor_sequences),
        indoor_scene_cfg=OmegaConf.to_container(generator.indoor_scene, resolve=True),
        route=str(generator.get("route", "random")),
    )
    if cfg.birds_eye_png:
        sequence = int(cfg.data.sequences[0])
        png = root / f"birds_eye_{sequence:02d}.png"
        render_birds_eye(root, sequence, png)
        summary["birds_eye_png"] = str(png)
    log.info("synthetic dataset at %s: %s", root, summary)
    return summary


def build_pairs(cfg: DictConfig) -> dict:
    """A protocol's pair lists with ICP-refined ground truth (conf/pairs.yaml), resumable; with
    data=own, the user's folder of scans is imported into the KITTI layout first."""
    print_config(cfg, ("data", "protocol", "paths"))
    from dfgat.data.pairs import PairProtocol, build_pair_lists

    protocol = PairProtocol.from_config(OmegaConf.to_container(cfg.protocol, resolve=True))
    if cfg.data.get("scans"):  # data=own: a folder of scans or a recording becomes a KITTI sequence first
        from dfgat.data.scan_import import import_scan_folder
        from dfgat.pipelines.odometry import drive_poser

        root = Path(cfg.data.root).resolve()
        needs_odometry = not cfg.data.poses and not cfg.data.get("pairs")
        imported = import_scan_folder(
            cfg.data.scans,
            root,
            poses=cfg.data.poses,
            pose_format=str(cfg.data.pose_format),
            min_points=int(cfg.data.min_points),
            pairs=cfg.data.get("pairs"),
            pose_drive=(
                drive_poser(OmegaConf.to_container(cfg.odometry, resolve=True), root)
                if needs_odometry
                else None
            ),
            topic=cfg.data.get("topic"),
            meta=cfg.data.get("meta"),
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


def shipped_odometry(method: str = "auto") -> dict[str, Any]:
    """conf/odometry's settings as shipped, with `method`: for callers outside a Hydra job
    (dfgat-register --drive, the benchmarks)."""
    import dfgat.conf

    path = Path(dfgat.conf.__file__).resolve().parent / "odometry" / "auto.yaml"
    return {**OmegaConf.to_container(OmegaConf.load(path)), "method": method}


def extract_keypoints(cfg: DictConfig) -> dict:
    """The keypoint cache the matcher trains on (conf/extract.yaml): a trained backbone run over the
    frames of the pair lists, resumable."""
    print_config(cfg, ("data", "protocol", "ckpt_path", "cache_dir", "headings", "settings"))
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
