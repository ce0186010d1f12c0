"""The pair loop: every pair of an evaluation through a `RegistrationBenchmark`, in order, skipping
the pairs a journal holds and handing each finished pair to the journal."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

from dfgat.eval.benchmark import PairRecord, RegistrationBenchmark
from dfgat.eval.pairs import BenchmarkPairs, PairId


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
