"""dfgat-eval: the registration benchmark (every method on the same pairs; Tables 1-3)."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf

from dfgat.cli.common import (
    config_dir,
    log,
    optional_count,
    print_config,
    reports_user_errors,
    save_run_info,
)
from dfgat.files.journal import Journal

JOURNAL = "records.jsonl"
# what an evaluation writes into its folder (moved aside together by other_settings=set_aside)
OUTPUTS = (
    JOURNAL,
    "pairs.csv",
    "summary.json",
    "thresholds.csv",
    "report",
    "config.yaml",
    "git_revision.txt",
)


def load_pipelines(cfg: DictConfig) -> tuple[Any, Any]:
    """The DFGAT pipeline (bundle, with its backbone or matcher replaced when asked) and the
    MDGAT-style one (the same backbone with an mdgat-encoder matcher), or None."""
    from dfgat.pipelines.register import DenseSettings, DFGATRegistration, resolve_device
    from dfgat.weights import Weights, load_backbone, load_weights, matcher_from_checkpoint

    bundle = load_weights(cfg.weights, device=resolve_device(cfg.device))
    backbone = load_backbone(cfg.backbone_ckpt) if cfg.backbone_ckpt else bundle.backbone
    matcher = bundle.matcher
    inference = dict(bundle.inference)
    if cfg.matcher_ckpt:
        matcher, hparams = matcher_from_checkpoint(cfg.matcher_ckpt)
        inference["match_threshold"] = float(hparams.get("match_threshold", inference["match_threshold"]))
    if cfg.num_keypoints:
        inference["num_keypoints"] = int(cfg.num_keypoints)
    common = dict(
        device=cfg.device,
        pose_matches=cfg.pose_matches,
        ransac_iterations=int(cfg.ransac_iterations),
        ransac_confidence=float(cfg.ransac_confidence),
    )
    dfgat = DFGATRegistration(
        Weights(backbone, matcher, inference, bundle.metadata, bundle.path),
        candidates=str(cfg.candidates),
        solver=str(cfg.solver),
        dense=DenseSettings(**OmegaConf.to_container(cfg.dense, resolve=True)),
        fine_radius=float(cfg.fine_radius),
        fine_distances=(
            tuple(cfg.fine_distances) if OmegaConf.is_list(cfg.fine_distances) else cfg.fine_distances
        ),
        **common,
    )
    mdgat = None
    if cfg.mdgat_ckpt:
        mdgat_matcher, _ = matcher_from_checkpoint(cfg.mdgat_ckpt)
        if getattr(mdgat_matcher.encoder, "name", "") != "mdgat":
            raise ValueError(
                f"mdgat_ckpt={cfg.mdgat_ckpt}: its matcher has the {mdgat_matcher.encoder.name!r} encoder; "
                "train one with model/encoder=mdgat"
            )
        # the MDGAT-style row stays keypoints only: its fine stage would borrow DFGAT's dense descriptors
        mdgat = DFGATRegistration(
            Weights(backbone, mdgat_matcher, inference), candidates="matcher", fine_radius=0.0, **common
        )
    return dfgat, mdgat


def _journal_key(cfg: DictConfig, pairs_fingerprint: str) -> dict[str, Any]:
    """What must agree for a journal to be resumed: weights, data (its root and the full pair list
    before num_pairs, by content), methods and every setting that changes a result."""
    keys = (
        "weights",
        "backbone_ckpt",
        "matcher_ckpt",
        "mdgat_ckpt",
        "num_keypoints",
        "split",
        "robustness",
        "candidates",
        "solver",
        "ransac_iterations",
        "ransac_confidence",
        "dense",
        "pose_matches",
        "fine_radius",
        "fine_distances",
        "seed",
    )
    from dfgat.checkpoints import file_sha1
    from dfgat.weights import DEFAULT_WEIGHTS

    plain = OmegaConf.to_container(cfg, resolve=True)
    weights = Path(cfg.weights or DEFAULT_WEIGHTS).expanduser()
    return {
        "weights_sha1": file_sha1(weights) if weights.is_file() else None,
        "data": cfg.data.name,
        "data_root": str(Path(cfg.data.root).expanduser().resolve()),
        "protocol": cfg.protocol.name,
        "methods": list(plain["methods"]),
        "pairs": pairs_fingerprint,
        **{key: plain[key] for key in keys},
        "settings": plain["settings"],
    }


def import_method_modules(modules: list[str]) -> None:
    """Import the modules of a user's own benchmark methods (each registers its BenchmarkMethod)."""
    import importlib

    for name in modules:
        try:
            importlib.import_module(name)
        except ModuleNotFoundError as error:
            raise ValueError(
                f"method_modules: cannot import {name!r} ({error}); give a module on the Python path "
                "that defines a BenchmarkMethod with @register_method (dfgat.eval.methods.base)"
            ) from error


def read_journal(
    journal: Any, on_mismatch: str = "refuse"
) -> tuple[dict[tuple[int, int, int], list[dict]], list[dict]]:
    """A killed run's Journal -> (records per finished pair, threshold records). Another setup is
    refused (SettingsMismatchError naming what differs) unless `on_mismatch` says otherwise."""
    done: dict[tuple[int, int, int], list[dict]] = {}
    thresholds: list[dict] = []
    for item in journal.resume(on_mismatch):
        done[tuple(item["pair"])] = item["records"]
        thresholds += item["thresholds"]
    return done, thresholds


def set_aside_previous(output_dir: Path) -> Path:
    """Move an earlier evaluation's files out of the way (into output_dir/previous-<time>/): a fixed
    folder such as make demo's can then be evaluated again with new settings, and nothing is lost."""
    import time

    stamp = time.strftime("previous-%Y%m%d-%H%M%S")
    target, suffix = output_dir / stamp, 0
    while target.exists():
        suffix += 1
        target = output_dir / f"{stamp}-{suffix}"
    target.mkdir(parents=True)
    for name in OUTPUTS:
        if (output_dir / name).exists():
            (output_dir / name).rename(target / name)
    return target


def print_report(output_dir: Path, title: str) -> None:
    """Tables 1-3 from the files just written (dfgat-report's layouts), printed and saved in report/."""
    import sys

    from rich.console import Console

    from dfgat.report import build_report
    from dfgat.report.tables import to_rich

    result = build_report(output_dir, out=output_dir / "report", title=title)
    console = Console() if sys.stdout.isatty() else Console(width=160)
    for table in result["tables"].values():
        console.print(to_rich(table))
    console.print(f"report: {result['paths']['markdown']}, {result['paths']['html']}", highlight=False)


def read_eval_pairs(cfg: DictConfig) -> tuple[Any, list[Any]]:
    """The dataset the scans come from and the full pair list to evaluate (before num_pairs):
    a KITTI-layout root with the protocol's pair lists, or (data.type=folder) scan folders with
    their own pairs files (`dfgat.data.scan_folders`)."""
    from dfgat.data.kitti import KittiOdometry
    from dfgat.data.pairs import PairProtocol, pair_list_path, read_pair_list
    from dfgat.data.scan_folders import PairFolderDataset

    if cfg.data.get("type", "kitti") == "folder":
        dataset = PairFolderDataset(
            cfg.data.root, float(cfg.data.min_fitness), cfg.data.get("max_pairs_per_set")
        )
        pairs = dataset.pairs()
        where = f"data.root={cfg.data.root} (min_fitness {cfg.data.min_fitness})"
    else:
        protocol = PairProtocol.from_config(OmegaConf.to_container(cfg.protocol, resolve=True))
        dataset = KittiOdometry(cfg.data.root)
        path = pair_list_path(cfg.paths.pairs_dir, cfg.split)
        pairs = read_pair_list(path, protocol=protocol, split=cfg.split, dataset=dataset)
        where = f"the {cfg.split!r} pair list in {cfg.paths.pairs_dir}"
    if not pairs:
        raise ValueError(f"{where}: no pairs to evaluate")
    return dataset, pairs


def pairs_fingerprint(pairs: list[Any]) -> str:
    """SHA-1 of a pair list's frames and ground-truth transforms (what a resumed journal must share)."""
    import hashlib

    digest = hashlib.sha1()
    for pair in pairs:
        digest.update(repr(pair.key).encode())
        digest.update(pair.transform.round(9).tobytes())
    return digest.hexdigest()[:16]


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
    """The benchmark into the run folder, which no other run may write meanwhile (folder_lock)."""
    from hydra.core.hydra_config import HydraConfig

    from dfgat.data.folder_lock import folder_lock

    with folder_lock(Path(HydraConfig.get().runtime.output_dir), "dfgat-eval"):
        return _evaluate(cfg)


def _evaluate(cfg: DictConfig) -> dict[str, Any]:
    import numpy as np
    import torch
    from hydra.core.hydra_config import HydraConfig
    from tqdm import tqdm

    from dfgat.eval.benchmark import (
        METHODS,
        BenchmarkSettings,
        PairRecord,
        RegistrationBenchmark,
        ThresholdRecord,
        ground_truth_after_turn,
        random_heading,
        record_rows,
        summarise,
        threshold_summary,
    )
    from dfgat.eval.methods import needs_weights
    from dfgat.files.atomic import atomic_write_text
    from dfgat.geometry.kiss_matcher import kiss_matcher_available
    from dfgat.geometry.se3 import apply
    from dfgat.report.tables import write_rows

    print_config(
        cfg, ("data", "protocol", "weights", "matcher_ckpt", "mdgat_ckpt", "methods", "split", "robustness")
    )
    # the arguments first, before anything is read or written
    num_pairs = optional_count(cfg, "num_pairs")
    torch_threads = optional_count(cfg, "torch_threads")
    if cfg.other_settings not in ("refuse", "set_aside"):
        raise ValueError(f"other_settings={cfg.other_settings!r}: expected 'refuse' or 'set_aside'")
    import_method_modules(cfg.method_modules)
    unknown = [m for m in cfg.methods if m not in METHODS]
    if unknown:
        raise ValueError(f"methods={unknown}: unknown; expected some of {list(METHODS)}")
    output_dir = Path(HydraConfig.get().runtime.output_dir)
    dataset, pairs = read_eval_pairs(cfg)
    # the journal first: an earlier run with other settings is refused or moved aside before this
    # run writes anything into the folder
    key = _journal_key(cfg, pairs_fingerprint(pairs))
    journal_path = output_dir / JOURNAL
    journal = Journal(journal_path, key, "evaluation")
    if journal.differences() and cfg.other_settings == "set_aside":
        log.info(
            "the earlier evaluation in %s had other settings: moved to %s",
            output_dir,
            set_aside_previous(output_dir),
        )
    done, threshold_rows = read_journal(journal, on_mismatch="refuse")
    save_run_info(cfg, output_dir)
    if torch_threads:
        torch.set_num_threads(torch_threads)
    methods = list(cfg.methods)
    if "mdgat" in methods and not cfg.mdgat_ckpt:
        log.warning(
            "method mdgat skipped: pass mdgat_ckpt=<a dfgat-train checkpoint with model/encoder=mdgat>"
        )
        methods.remove("mdgat")
    for name in ("kiss_matcher", "dense_robin"):
        if name in methods and not kiss_matcher_available():
            log.warning("method %s skipped: kiss-matcher is not installed (pip install kiss-matcher)", name)
            methods.remove(name)
    if num_pairs:
        pairs = pairs[:num_pairs]
    dfgat, mdgat = load_pipelines(cfg) if needs_weights(methods) else (None, None)
    settings = BenchmarkSettings(**OmegaConf.to_container(cfg.settings, resolve=True), seed=int(cfg.seed))
    benchmark = RegistrationBenchmark(methods, dfgat, mdgat, settings)

    if done:
        log.info("resuming %s: %d of %d pairs already evaluated", journal_path, len(done), len(pairs))
    records: list[PairRecord] = []
    with journal.appending() as append:
        for pair in tqdm(pairs, desc=f"eval {cfg.split}", unit="pair"):
            ident = (pair.sequence, pair.src_frame, pair.ref_frame)
            if ident in done:
                records += [PairRecord(**row) for row in done[ident]]
                continue
            sequence = dataset[pair.sequence]
            src = sequence.read_scan(pair.src_frame).xyz.astype(np.float32)
            ref = sequence.read_scan(pair.ref_frame).xyz.astype(np.float32)
            transform = pair.transform
            if cfg.robustness:
                turn = random_heading(int(cfg.seed), *ident[:2])
                src = apply(turn, src.astype(np.float64)).astype(np.float32)
                transform = ground_truth_after_turn(transform, turn)
            before = len(benchmark.threshold_records)
            pair_records = benchmark.evaluate_pair(src, ref, transform, *ident)
            records += pair_records
            pair_thresholds = [asdict(t) for t in benchmark.threshold_records[before:]]
            threshold_rows += pair_thresholds
            append(
                {"pair": ident, "records": [asdict(r) for r in pair_records], "thresholds": pair_thresholds}
            )

    set_names = getattr(dataset, "set_names", None)
    summary = {
        "dataset": cfg.data.name,
        "protocol": "own pairs" if set_names else cfg.protocol.name,
        "split": "all" if set_names else cfg.split,
        "robustness": bool(cfg.robustness),
        # how Table 1's keypoint matches were labelled (conf/ground_truth), named in every table header
        "ground_truth": {
            "rule": settings.gt_rule,
            "radius_m": settings.match_radius,
            "min_positive_share": settings.min_positive_share,
        },
        "num_pairs": len(pairs),
        "weights": str(dfgat.weights.path) if dfgat is not None else None,
        "methods": summarise(records, settings.min_positive_share),
    }
    if set_names:  # a folder of sets: one summary per set beside the overall one
        summary["sets"] = {
            name: summarise([r for r in records if r.sequence == index], settings.min_positive_share)
            for index, name in set_names.items()
        }
    write_rows(output_dir / "pairs.csv", record_rows(records))
    thresholds = threshold_summary([ThresholdRecord(**row) for row in threshold_rows])
    if thresholds:
        write_rows(output_dir / "thresholds.csv", thresholds)
    atomic_write_text(output_dir / "summary.json", json.dumps(summary, indent=2, allow_nan=True))
    print_report(output_dir, f"dfgat-eval {cfg.data.name} / {summary['protocol']} / {summary['split']}")
    if set_names:
        print_set_summary(summary["sets"])
    log.info("outputs in %s", output_dir)
    return summary


@hydra.main(version_base="1.3", config_path=config_dir(), config_name="eval")
@reports_user_errors("dfgat-eval")
def main(cfg: DictConfig) -> dict[str, Any]:
    return evaluate(cfg)


if __name__ == "__main__":
    main()
