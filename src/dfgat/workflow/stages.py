"""The data stages of dfgat, one function each: a composed config in, the stage's work done (or
reused, when an earlier run finished it with the same settings), a summary out. The entry points
(dfgat-synth, dfgat-pairs, dfgat-extract, dfgat-eval) and the recipes run these same functions."""

from __future__ import annotations

import sys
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


def print_tables(report: dict[str, Any]) -> None:
    """Tables 1-3 of a run's report (dfgat-report's layouts) and where its files are."""
    from rich.console import Console

    from dfgat.report.tables import to_rich

    console = Console() if sys.stdout.isatty() else Console(width=160)
    for table in report["tables"].values():
        console.print(to_rich(table))
    console.print(f"report: {report['paths']['markdown']}, {report['paths']['html']}", highlight=False)


def print_set_summary(sets: dict[str, dict[str, Any]]) -> None:
    """Success, and the median RTE / RRE of the successful pairs, per set and method."""
    from rich.console import Console
    from rich.table import Table

    methods = list(dict.fromkeys(m for entry in sets.values() for m in entry))
    table = Table(title="per set: success % (pairs), median RTE cm / RRE deg of the successful pairs")
    table.add_column("set")
    for method in methods:
        table.add_column(method, justify="right")
    for name, entry in sets.items():
        cells = [
            f"{entry[m]['success']:.1f} ({entry[m]['pairs']}) "
            f"{entry[m]['rte_cm_median']:.1f} / {entry[m]['rre_deg_median']:.2f}"
            if m in entry
            else ""
            for m in methods
        ]
        table.add_row(name, *cells)
    Console(width=160).print(table)


def evaluate(cfg: DictConfig) -> dict[str, Any]:
    """The benchmark into the Hydra run folder, which no other run may write meanwhile (folder_lock)
    -> the summary (summary.json's content)."""
    from hydra.core.hydra_config import HydraConfig

    from dfgat.data.folder_lock import folder_lock
    from dfgat.eval.runner import open_benchmark
    from dfgat.eval.settings import eval_settings

    print_config(
        cfg, ("data", "protocol", "weights", "matcher_ckpt", "mdgat_ckpt", "methods", "split", "robustness")
    )
    num_pairs = optional_count(cfg, "num_pairs")
    torch_threads = optional_count(cfg, "torch_threads")
    output_dir = Path(HydraConfig.get().runtime.output_dir)
    settings = eval_settings(OmegaConf.to_container(cfg, resolve=True))
    with folder_lock(output_dir, "dfgat-eval"):
        opened = open_benchmark(settings, output_dir)  # every check first: nothing written yet
        save_run_info(cfg, output_dir)
        run = opened.run(num_pairs, torch_threads)
    print_tables(run.report)
    if "sets" in run.summary:
        print_set_summary(run.summary["sets"])
    log.info("outputs in %s", output_dir)
    return run.summary
