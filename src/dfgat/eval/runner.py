"""The one evaluation runner: dfgat-eval end to end from its settings (`dfgat.eval.settings`) into an
output folder. Its parts, one module each: which pairs and how their scans are read and turned
(`dfgat.eval.pairs`), the pair loop (`dfgat.eval.loop`), the journal a killed run resumes from
(`dfgat.eval.journal`); here, which methods run and on which pipelines, and the summary files.
dfgat-eval (`dfgat.workflow.evaluation.evaluate_registration`), training's real-pairs validation
(`dfgat.lit.callbacks.RealPairsValidation`) and the bench scripts all evaluate through them, so the
same seed gives the same turned pairs. Which methods run is each method class's own answer
(`BenchmarkMethod.cannot_run`), not a list here.

    opened = open_benchmark(settings, folder)   # every check, the weights, the journal: nothing written
    ...                                         # the caller records what made the folder
    run = opened.run(num_pairs, torch_threads)  # the pairs, then pairs.csv, summary.json, report/
"""

from __future__ import annotations

import importlib
import json
import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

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
from dfgat.eval.journal import JOURNAL, evaluation_journal, read_journal, set_aside_previous
from dfgat.eval.loop import evaluate_pairs
from dfgat.eval.methods import METHOD_CLASSES, MethodInputs, needs_weights
from dfgat.eval.pairs import BenchmarkPairs, PairId, read_eval_pairs, scan_hash_cache
from dfgat.eval.settings import EvalSettings
from dfgat.files.journal import Journal

log = logging.getLogger(__name__)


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


def evaluation_inputs(settings: EvalSettings) -> MethodInputs:
    """What dfgat-eval can offer its methods: the DFGAT pipeline (the given or the shipped weights,
    loaded when a method needs them), its backbone's keypoints, and the MDGAT-style pipeline when
    mdgat_ckpt is given."""
    return MethodInputs(frozenset({"dfgat", *(["mdgat"] if settings.mdgat_ckpt else [])}), keypoints=True)


def load_pipelines(settings: EvalSettings) -> tuple[Any, Any]:
    """The DFGAT pipeline (bundle, with its backbone or matcher replaced when asked) and the
    MDGAT-style one (the same backbone with an mdgat-encoder matcher), or None."""
    from dfgat.pipelines.candidates import DenseSettings
    from dfgat.pipelines.describe import resolve_device
    from dfgat.pipelines.register import DFGATRegistration
    from dfgat.weights import Weights, load_backbone, load_weights, matcher_from_checkpoint

    bundle = load_weights(settings.weights, device=resolve_device(settings.device))
    backbone = load_backbone(settings.backbone_ckpt) if settings.backbone_ckpt else bundle.backbone
    matcher = bundle.matcher
    inference = dict(bundle.inference)
    if settings.matcher_ckpt:
        matcher, hparams = matcher_from_checkpoint(settings.matcher_ckpt)
        inference["match_threshold"] = float(hparams.get("match_threshold", inference["match_threshold"]))
    if settings.num_keypoints:
        inference["num_keypoints"] = int(settings.num_keypoints)
    common = dict(
        device=settings.device,
        pose_matches=settings.pose_matches,
        ransac_iterations=settings.ransac_iterations,
        ransac_confidence=settings.ransac_confidence,
    )
    dfgat = DFGATRegistration(
        Weights(backbone, matcher, inference, bundle.metadata, bundle.path),
        candidates=settings.candidates,
        solver=settings.solver,
        dense=DenseSettings(**settings.dense),
        fine_radius=settings.fine_radius,
        fine_distances=settings.fine_distances,
        **common,
    )
    mdgat = None
    if settings.mdgat_ckpt:
        mdgat_matcher, _ = matcher_from_checkpoint(settings.mdgat_ckpt)
        if getattr(mdgat_matcher.encoder, "name", "") != "mdgat":
            raise ValueError(
                f"mdgat_ckpt={settings.mdgat_ckpt}: its matcher has the {mdgat_matcher.encoder.name!r} encoder; "
                "train one with model/encoder=mdgat"
            )
        # the MDGAT-style row stays keypoints only: its fine stage would borrow DFGAT's dense descriptors
        mdgat = DFGATRegistration(
            Weights(backbone, mdgat_matcher, inference), candidates="matcher", fine_radius=0.0, **common
        )
    return dfgat, mdgat


@dataclass
class BenchmarkRun:
    """What a benchmark leaves: the summary (as summary.json), the report (`dfgat.report.
    build_report`'s result: its tables and file paths) and the folder."""

    summary: dict[str, Any]
    report: dict[str, Any]
    output_dir: Path


def benchmark_summary(
    settings: EvalSettings,
    dataset: Any,
    records: Sequence[PairRecord],
    benchmark: BenchmarkSettings,
    num_pairs: int,
    weights_path: Path | None,
) -> dict[str, Any]:
    """summary.json: what was evaluated and, per method, `summarise`'s figures; a folder of sets
    (data.type=folder) adds one summary per set."""
    set_names = getattr(dataset, "set_names", None)
    summary = {
        "dataset": settings.data.name,
        "protocol": "own pairs" if set_names else settings.protocol_name,
        "split": "all" if set_names else settings.split,
        "robustness": settings.robustness,
        # how Table 1's keypoint matches were labelled (conf/ground_truth), named in every table header
        "ground_truth": {
            "rule": benchmark.gt_rule,
            "radius_m": benchmark.match_radius,
            "min_positive_share": benchmark.min_positive_share,
        },
        "num_pairs": num_pairs,
        "weights": str(weights_path) if weights_path is not None else None,
        "methods": summarise(records, benchmark.min_positive_share),
    }
    if set_names:
        summary["sets"] = {
            name: summarise([r for r in records if r.sequence == index], benchmark.min_positive_share)
            for index, name in set_names.items()
        }
    return summary


@dataclass
class OpenBenchmark:
    """An evaluation checked and ready: its pairs read, its pipelines loaded, its journal resumed
    (an earlier run with other settings refused or moved aside). Nothing of this run is written yet."""

    settings: EvalSettings
    output_dir: Path
    methods: list[str]
    dataset: Any
    pairs: list[Any]
    pipelines: tuple[Any, Any]
    journal: Journal
    done: dict[PairId, dict[str, list[dict]]]

    def run(
        self, num_pairs: int | None = None, torch_threads: int | None = None, progress: bool = True
    ) -> BenchmarkRun:
        """The pairs (the first `num_pairs`; num_pairs and torch_threads come checked, as whole numbers
        or None) into the folder: pairs.csv, thresholds.csv, summary.json, report/ and the journal
        records.jsonl, from which a rerun with the same settings resumes."""
        import torch

        from dfgat.files.atomic import atomic_write_text
        from dfgat.report import build_report
        from dfgat.report.formats import write_rows

        settings, output_dir = self.settings, self.output_dir
        if torch_threads:
            torch.set_num_threads(torch_threads)
        pairs = self.pairs[:num_pairs] if num_pairs else self.pairs
        benchmark_settings = BenchmarkSettings(**settings.benchmark, seed=settings.seed)
        dfgat, mdgat = self.pipelines
        benchmark = RegistrationBenchmark(self.methods, dfgat, mdgat, benchmark_settings)
        if self.done:
            log.info(
                "resuming %s: %d of %d pairs already evaluated", self.journal.path, len(self.done), len(pairs)
            )
        with self.journal.appending() as append:
            results = evaluate_pairs(
                BenchmarkPairs(self.dataset, pairs, settings.seed, settings.robustness),
                benchmark,
                self.done,
                append,
                progress=f"eval {settings.split}" if progress else None,
            )
        summary = benchmark_summary(
            settings,
            self.dataset,
            results.records,
            benchmark_settings,
            len(pairs),
            dfgat.weights.path if dfgat is not None else None,
        )
        write_rows(output_dir / "pairs.csv", record_rows(results.records))
        thresholds = threshold_summary([ThresholdRecord(**row) for row in results.thresholds])
        if thresholds:
            write_rows(output_dir / "thresholds.csv", thresholds)
        atomic_write_text(output_dir / "summary.json", json.dumps(summary, indent=2, allow_nan=True))
        report = build_report(
            output_dir,
            out=output_dir / "report",
            title=f"dfgat-eval {settings.data.name} / {summary['protocol']} / {summary['split']}",
        )
        return BenchmarkRun(summary, report, output_dir)


def open_benchmark(settings: EvalSettings, output_dir: str | Path) -> OpenBenchmark:
    """Every check of an evaluation into `output_dir`, before anything is written there: the
    arguments, the methods, the pairs (their scans by content), the weights (every bundle entry
    checked on load), then the journal: a folder holding an evaluation with other settings is
    refused, or moved aside (other_settings=set_aside). The caller keeps other processes out of the
    folder meanwhile (`dfgat.data.folder_lock`) and may record what made it before `run`."""
    from dfgat.files.content_hash import ContentHashes

    output_dir = Path(output_dir)
    if settings.other_settings not in ("refuse", "set_aside"):
        raise ValueError(f"other_settings={settings.other_settings!r}: expected 'refuse' or 'set_aside'")
    import_method_modules(settings.method_modules)
    methods, skipped = runnable_methods(list(settings.methods), evaluation_inputs(settings))
    hashes = ContentHashes(scan_hash_cache(settings, output_dir))
    dataset, pairs = read_eval_pairs(settings, hashes)
    pipelines = load_pipelines(settings) if needs_weights(methods) else (None, None)
    journal = evaluation_journal(settings, output_dir / JOURNAL, dataset, pairs, hashes)
    if journal.differences() and settings.other_settings == "set_aside":
        log.info(
            "the earlier evaluation in %s had other settings: moved to %s",
            output_dir,
            set_aside_previous(output_dir),
        )
    done = read_journal(journal, on_mismatch="refuse")
    hashes.save()
    for name, reason in skipped.items():
        log.warning("method %s skipped: %s", name, reason)
    return OpenBenchmark(settings, output_dir, methods, dataset, pairs, pipelines, journal, done)
