"""The one evaluation runner: which pairs, how their scans are read and turned, the pair loop, the
journal a killed run resumes from, and the summary files. dfgat-eval (`dfgat.workflow.stages.evaluate`,
over `run_benchmark`), training's real-pairs validation (`dfgat.lit.callbacks.RealPairsValidation`)
and the bench scripts all evaluate through it, so the same seed gives the same turned pairs.

- `random_heading`: the robustness turn of a source scan, seeded by (seed, sequence, frame). It is an
  evaluation's test condition; the keypoint cache's extra headings (`dfgat.pipelines.training_cache.
  heading_rotation`) are training augmentation and keep their own generator.
- `BenchmarkPairs`: a dataset's pairs, read as `ScanPair`s with that turn applied when asked.
- `evaluate_pairs`: the pair loop over a `RegistrationBenchmark`, skipping pairs a journal holds.
- `run_benchmark`: dfgat-eval end to end from its config (conf/eval.yaml) into an output folder.
Which methods run is each method class's own answer (`BenchmarkMethod.cannot_run`), not a list here.
"""

from __future__ import annotations

import hashlib
import importlib
import json
import logging
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from dfgat.data.transforms import PairAugmentation
from dfgat.eval.benchmark import (
    METHODS,
    BenchmarkSettings,
    PairRecord,
    RegistrationBenchmark,
    ThresholdRecord,
    record_rows,
    summarise,
    threshold_summary,
)
from dfgat.eval.methods import METHOD_CLASSES, MethodInputs, needs_weights
from dfgat.files.journal import Journal
from dfgat.geometry.se3 import apply, invert

log = logging.getLogger(__name__)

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
# the settings a journal must agree on to be resumed, besides weights, data, methods and pairs
RESULT_SETTINGS = (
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

# the checkpoints an evaluation may load besides the weights, keyed in its journal by content hash too
CHECKPOINTS = ("backbone_ckpt", "matcher_ckpt", "mdgat_ckpt")

PairId = tuple[int, int, int]  # (sequence, src_frame, ref_frame)


# ---------------------------------------------------------------------------------------------
# The pairs and their headings


def random_heading(seed: int, sequence: int, frame: int, roll_pitch_deg: float = 2.0) -> np.ndarray:
    """(4, 4): a seeded turn about the sensor, yaw over the full circle, roll and pitch of up to
    `roll_pitch_deg` (the robustness setting: loop closures, not only consecutive driving)."""
    turn = PairAugmentation(yaw_range_deg=180.0, roll_pitch_range_deg=roll_pitch_deg)
    return turn.random_rotation(np.random.default_rng([seed, 7919, sequence, frame]))


def ground_truth_after_turn(transform_gt: np.ndarray, src_turn: np.ndarray) -> np.ndarray:
    """The src -> ref ground truth once the source scan is turned: src' = R src, so T' = T inv(R)."""
    return transform_gt @ invert(src_turn)


@dataclass
class ScanPair:
    """One pair as the methods get it: src (N, 3) and ref (M, 3) float32 in their sensor frames, the
    source turned by `turn` (4, 4; the identity unless robustness), and `transform` (4, 4) mapping
    the (turned) source into the reference."""

    ids: PairId
    src: np.ndarray
    ref: np.ndarray
    transform: np.ndarray
    turn: np.ndarray = field(default_factory=lambda: np.eye(4))


@dataclass
class BenchmarkPairs:
    """The pairs of an evaluation and how their scans are read. dataset: indexed by a pair's
    sequence, each item with read_scan(frame) (`KittiOdometry`, `PairFolderDataset`); pairs: items
    with sequence, src_frame, ref_frame and transform (src -> ref, 4 x 4). With `robustness` every
    source scan is turned to its `random_heading` under `seed`."""

    dataset: Any
    pairs: Sequence[Any]
    seed: int = 0
    robustness: bool = False

    def __len__(self) -> int:
        return len(self.pairs)

    def __iter__(self) -> Iterator[ScanPair]:
        return (self.read(pair) for pair in self.pairs)

    @staticmethod
    def ids(pair: Any) -> PairId:
        return (int(pair.sequence), int(pair.src_frame), int(pair.ref_frame))

    def read(self, pair: Any) -> ScanPair:
        """One pair's scans, the source turned when robustness."""
        sequence = self.dataset[pair.sequence]
        src = sequence.read_scan(pair.src_frame).xyz.astype(np.float32)
        ref = sequence.read_scan(pair.ref_frame).xyz.astype(np.float32)
        ids = self.ids(pair)
        if not self.robustness:
            return ScanPair(ids, src, ref, pair.transform)
        turn = random_heading(self.seed, *ids[:2])
        src = apply(turn, src.astype(np.float64)).astype(np.float32)
        return ScanPair(ids, src, ref, ground_truth_after_turn(pair.transform, turn), turn)


def scan_hash_cache(cfg: DictConfig) -> Path:
    """Where an evaluation remembers its scans' content hashes: beside the pair lists, or for scan
    folders (data.type=folder), beside the scans."""
    from dfgat.files.content_hash import CACHE_NAME

    folder = cfg.data.root if cfg.data.get("type", "kitti") == "folder" else cfg.paths.pairs_dir
    return Path(folder).expanduser() / CACHE_NAME


def read_eval_pairs(cfg: DictConfig, hashes: Any = None) -> tuple[Any, list[Any]]:
    """The dataset the scans come from and the full pair list to evaluate (before num_pairs):
    a KITTI-layout root with the protocol's pair lists (refused when one of their scans changed
    since they were built; hashed through `hashes`, a ContentHashes), or (data.type=folder) scan
    folders with their own pairs files (`dfgat.data.scan_folders`)."""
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
        pairs = read_pair_list(path, protocol=protocol, split=cfg.split, dataset=dataset, hashes=hashes)
        where = f"the {cfg.split!r} pair list in {cfg.paths.pairs_dir}"
        if not pairs and cfg.split in protocol.time_split:
            start, end = protocol.time_split[cfg.split]
            # a short drive's share of a few scans spans too little path for a partner in the band
            where += (
                f" (its share of the drive, protocol.time_split.{cfg.split}=[{start:g}, {end:g}], may be "
                "too short for a partner: give it more of the drive, e.g. "
                f"protocol.time_split.{cfg.split}=[{max(0.0, start - 0.1):g}, {end:g}] with the split before it shortened)"
            )
    if not pairs:
        raise ValueError(f"{where}: no pairs to evaluate")
    return dataset, pairs


def pairs_fingerprint(pairs: Sequence[Any]) -> str:
    """SHA-1 of a pair list's frames and ground-truth transforms (what a resumed journal must share)."""
    digest = hashlib.sha1()
    for pair in pairs:
        digest.update(repr(pair.key).encode())
        digest.update(pair.transform.round(9).tobytes())
    return digest.hexdigest()[:16]


# ---------------------------------------------------------------------------------------------
# The pair loop


@dataclass
class PairResults:
    """What the pair loop hands back: one record per (method, pair), the threshold rows (as dicts,
    as the journal keeps them)."""

    records: list[PairRecord] = field(default_factory=list)
    thresholds: list[dict[str, Any]] = field(default_factory=list)


def evaluate_pairs(
    pairs: BenchmarkPairs,
    benchmark: RegistrationBenchmark,
    done: Mapping[PairId, Mapping[str, list[dict]]] | None = None,
    append: Callable[[dict[str, Any]], None] | None = None,
    progress: str | None = None,
) -> PairResults:
    """Every pair through `benchmark`, in order. A pair `done` holds (a journal's: its 'records' and
    'thresholds') is taken from there without reading its scans; each pair evaluated here is handed
    to `append` (a journal's) as soon as it is finished. `progress`: a progress bar's label."""
    from tqdm import tqdm

    done = done or {}
    results = PairResults()
    for pair in tqdm(pairs.pairs, desc=progress, unit="pair", disable=progress is None):
        ident = pairs.ids(pair)
        if ident in done:
            results.records += [PairRecord(**row) for row in done[ident]["records"]]
            results.thresholds += done[ident]["thresholds"]
            continue
        scans = pairs.read(pair)
        before = len(benchmark.threshold_records)
        pair_records = benchmark.evaluate_pair(scans.src, scans.ref, scans.transform, *scans.ids)
        pair_thresholds = [asdict(t) for t in benchmark.threshold_records[before:]]
        results.records += pair_records
        results.thresholds += pair_thresholds
        if append is not None:
            append(
                {"pair": ident, "records": [asdict(r) for r in pair_records], "thresholds": pair_thresholds}
            )
    return results


# ---------------------------------------------------------------------------------------------
# Methods and pipelines


def import_method_modules(modules: Sequence[str]) -> None:
    """Import the modules of a user's own benchmark methods (each registers its BenchmarkMethod)."""
    for name in modules:
        try:
            importlib.import_module(name)
        except ModuleNotFoundError as error:
            raise ValueError(
                f"method_modules: cannot import {name!r} ({error}); give a module on the Python path "
                "that defines a BenchmarkMethod with @register_method (dfgat.eval.methods.base)"
            ) from error


def runnable_methods(methods: Sequence[str], inputs: MethodInputs) -> tuple[list[str], dict[str, str]]:
    """The registered `methods` that can run with `inputs`, in the order given, and why each other
    one cannot (its class's `cannot_run`)."""
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise ValueError(f"methods={unknown}: unknown; expected some of {list(METHODS)}")
    reasons = {m: METHOD_CLASSES[m].cannot_run(inputs) for m in methods}
    return [m for m in methods if reasons[m] is None], {m: r for m, r in reasons.items() if r is not None}


def evaluation_inputs(cfg: DictConfig) -> MethodInputs:
    """What dfgat-eval can offer its methods: the DFGAT pipeline (the given or the shipped weights,
    loaded when a method needs them), its backbone's keypoints, and the MDGAT-style pipeline when
    mdgat_ckpt is given."""
    return MethodInputs(frozenset({"dfgat", *(["mdgat"] if cfg.mdgat_ckpt else [])}), keypoints=True)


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


# ---------------------------------------------------------------------------------------------
# The journal


def given_checkpoints(cfg: DictConfig) -> dict[str, Path | None]:
    """Each of CHECKPOINTS -> its file, or None when not given (or not there: the methods that
    would load it are not run)."""
    paths = {name: Path(cfg[name]).expanduser() if cfg[name] else None for name in CHECKPOINTS}
    return {name: path if path is not None and path.is_file() else None for name, path in paths.items()}


def journal_key(
    cfg: DictConfig, pairs_fingerprint: str, scans_fingerprint: str | None = None
) -> dict[str, Any]:
    """What must agree for a journal to be resumed: weights and checkpoints (paths and content
    hashes), data (its root, the full pair list before num_pairs and its scans, by content), the
    methods (as a set: the benchmark runs them in the registry's order whatever order they are
    given in) and every setting that changes a result."""
    from dfgat.checkpoints import file_sha1
    from dfgat.weights import DEFAULT_WEIGHTS

    plain = OmegaConf.to_container(cfg, resolve=True)
    weights = Path(cfg.weights or DEFAULT_WEIGHTS).expanduser()
    return {
        "weights_sha1": file_sha1(weights) if weights.is_file() else None,
        **{
            f"{name}_sha1": file_sha1(checkpoint) if checkpoint is not None else None
            for name, checkpoint in given_checkpoints(cfg).items()
        },
        "data": cfg.data.name,
        "data_root": str(Path(cfg.data.root).expanduser().resolve()),
        "protocol": cfg.protocol.name,
        "methods": sorted(set(plain["methods"])),
        "pairs": pairs_fingerprint,
        "scans": scans_fingerprint,
        **{key: plain[key] for key in RESULT_SETTINGS},
        "settings": plain["settings"],
    }


def evaluation_journal(
    cfg: DictConfig, path: Path, dataset: Any, pairs: Sequence[Any], hashes: Any
) -> Journal:
    """The journal of an evaluation of `pairs` (their scans hashed through `hashes`, a
    ContentHashes), keyed by the content hashes of the checkpoints and the scans, so that a refusal
    names the file whose content changed."""
    from dfgat.data.pairs import scan_digests, scans_fingerprint

    digests = scan_digests(dataset, pairs, hashes)
    content_hashes = {"scans": [Path(dataset.root) / name for name in digests]}
    for name, checkpoint in given_checkpoints(cfg).items():
        if checkpoint is not None:
            content_hashes[f"{name}_sha1"] = [checkpoint]
    return Journal(
        path,
        journal_key(cfg, pairs_fingerprint(pairs), scans_fingerprint(digests)),
        "evaluation",
        unordered=("methods",),
        content_hashes=content_hashes,
    )


def read_journal(journal: Journal, on_mismatch: str = "refuse") -> dict[PairId, dict[str, list[dict]]]:
    """A killed run's Journal -> its finished pairs: (sequence, src_frame, ref_frame) -> 'records' and
    'thresholds'. Another setup is refused (SettingsMismatchError naming what differs) unless
    `on_mismatch` says otherwise."""
    return {
        tuple(item["pair"]): {"records": item["records"], "thresholds": item["thresholds"]}
        for item in journal.resume(on_mismatch)
    }


def set_aside_previous(output_dir: Path) -> Path:
    """Move an earlier evaluation's files out of the way (into output_dir/previous-<time>/): a fixed
    folder such as make demo's can then be evaluated again with new settings, and nothing is lost."""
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


# ---------------------------------------------------------------------------------------------
# dfgat-eval end to end


@dataclass
class BenchmarkRun:
    """What `run_benchmark` leaves: the summary (as summary.json), the report (`dfgat.report.
    build_report`'s result: its tables and file paths) and the folder."""

    summary: dict[str, Any]
    report: dict[str, Any]
    output_dir: Path


def benchmark_summary(
    cfg: DictConfig,
    dataset: Any,
    records: Sequence[PairRecord],
    settings: BenchmarkSettings,
    num_pairs: int,
    weights_path: Path | None,
) -> dict[str, Any]:
    """summary.json: what was evaluated and, per method, `summarise`'s figures; a folder of sets
    (data.type=folder) adds one summary per set."""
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
        "num_pairs": num_pairs,
        "weights": str(weights_path) if weights_path is not None else None,
        "methods": summarise(records, settings.min_positive_share),
    }
    if set_names:
        summary["sets"] = {
            name: summarise([r for r in records if r.sequence == index], settings.min_positive_share)
            for index, name in set_names.items()
        }
    return summary


def run_benchmark(
    cfg: DictConfig,
    output_dir: str | Path,
    num_pairs: int | None = None,
    torch_threads: int | None = None,
    save_run_info: Callable[[DictConfig, Path], None] | None = None,
    progress: bool = True,
) -> BenchmarkRun:
    """The benchmark of `cfg` (conf/eval.yaml's keys; num_pairs and torch_threads come checked, as
    whole numbers or None) into `output_dir`: pairs.csv, thresholds.csv, summary.json, report/ and
    the journal records.jsonl, from which a rerun with the same settings resumes. A folder holding an
    evaluation with other settings is refused, or moved aside (other_settings=set_aside), before
    anything is written; `save_run_info` then records what made the folder (config, revision).
    The caller keeps other processes out of the folder meanwhile (`dfgat.data.folder_lock`)."""
    import torch

    from dfgat.files.atomic import atomic_write_text
    from dfgat.files.content_hash import ContentHashes
    from dfgat.report import build_report
    from dfgat.report.tables import write_rows

    output_dir = Path(output_dir)
    # the arguments first, before anything is read or written
    if cfg.other_settings not in ("refuse", "set_aside"):
        raise ValueError(f"other_settings={cfg.other_settings!r}: expected 'refuse' or 'set_aside'")
    import_method_modules(cfg.method_modules)
    methods, skipped = runnable_methods(list(cfg.methods), evaluation_inputs(cfg))
    hashes = ContentHashes(scan_hash_cache(cfg))
    dataset, pairs = read_eval_pairs(cfg, hashes)
    # the weights next (every bundle entry checked on load), still before anything is written
    dfgat, mdgat = load_pipelines(cfg) if needs_weights(methods) else (None, None)
    # the journal next: an earlier run with other settings is refused or moved aside before this
    # run writes anything into the folder
    journal_path = output_dir / JOURNAL
    journal = evaluation_journal(cfg, journal_path, dataset, pairs, hashes)
    if journal.differences() and cfg.other_settings == "set_aside":
        log.info(
            "the earlier evaluation in %s had other settings: moved to %s",
            output_dir,
            set_aside_previous(output_dir),
        )
    done = read_journal(journal, on_mismatch="refuse")
    hashes.save()
    if save_run_info is not None:
        save_run_info(cfg, output_dir)
    if torch_threads:
        torch.set_num_threads(torch_threads)
    for name, reason in skipped.items():
        log.warning("method %s skipped: %s", name, reason)
    if num_pairs:
        pairs = pairs[:num_pairs]
    settings = BenchmarkSettings(**OmegaConf.to_container(cfg.settings, resolve=True), seed=int(cfg.seed))
    benchmark = RegistrationBenchmark(methods, dfgat, mdgat, settings)

    if done:
        log.info("resuming %s: %d of %d pairs already evaluated", journal_path, len(done), len(pairs))
    with journal.appending() as append:
        results = evaluate_pairs(
            BenchmarkPairs(dataset, pairs, int(cfg.seed), bool(cfg.robustness)),
            benchmark,
            done,
            append,
            progress=f"eval {cfg.split}" if progress else None,
        )

    summary = benchmark_summary(
        cfg, dataset, results.records, settings, len(pairs), dfgat.weights.path if dfgat is not None else None
    )
    write_rows(output_dir / "pairs.csv", record_rows(results.records))
    thresholds = threshold_summary([ThresholdRecord(**row) for row in results.thresholds])
    if thresholds:
        write_rows(output_dir / "thresholds.csv", thresholds)
    atomic_write_text(output_dir / "summary.json", json.dumps(summary, indent=2, allow_nan=True))
    report = build_report(
        output_dir,
        out=output_dir / "report",
        title=f"dfgat-eval {cfg.data.name} / {summary['protocol']} / {summary['split']}",
    )
    return BenchmarkRun(summary, report, output_dir)
