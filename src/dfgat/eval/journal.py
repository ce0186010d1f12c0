"""The journal a killed evaluation resumes from: its key (everything that changes a result, the
weights and scans by content), its records per pair, and moving an earlier evaluation aside."""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from dfgat.eval.pairs import PairId, pairs_fingerprint
from dfgat.eval.settings import RESULT_SETTINGS, EvalSettings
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
# the checkpoints an evaluation may load besides the weights, keyed in its journal by content hash too
CHECKPOINTS = ("backbone_ckpt", "matcher_ckpt", "mdgat_ckpt")


def given_checkpoints(settings: EvalSettings) -> dict[str, Path | None]:
    """Each of CHECKPOINTS -> its file, or None when not given (or not there: the methods that
    would load it are not run)."""
    given = {name: getattr(settings, name) for name in CHECKPOINTS}
    paths = {name: Path(value).expanduser() if value else None for name, value in given.items()}
    return {name: path if path is not None and path.is_file() else None for name, path in paths.items()}


def journal_key(
    settings: EvalSettings, pairs_fingerprint: str, scans_fingerprint: str | None = None
) -> dict[str, Any]:
    """What must agree for a journal to be resumed: weights and checkpoints (paths and content
    hashes), data (its root, the full pair list before num_pairs and its scans, by content), the
    methods (as a set: the benchmark runs them in the registry's order whatever order they are
    given in) and every setting that changes a result."""
    from dfgat.files.digests import file_sha1
    from dfgat.weights import weights_path

    weights = weights_path(settings.weights)
    return {
        "weights_sha1": file_sha1(weights) if weights.is_file() else None,
        **{
            f"{name}_sha1": file_sha1(checkpoint) if checkpoint is not None else None
            for name, checkpoint in given_checkpoints(settings).items()
        },
        "data": settings.data.name,
        "data_root": str(Path(settings.data.root).expanduser().resolve()),
        "protocol": settings.protocol_name,
        "methods": sorted(set(settings.methods)),
        "pairs": pairs_fingerprint,
        "scans": scans_fingerprint,
        **{key: settings.results[key] for key in RESULT_SETTINGS},
        "settings": dict(settings.benchmark),
    }


def evaluation_journal(
    settings: EvalSettings, path: Path, dataset: Any, pairs: Sequence[Any], hashes: Any
) -> Journal:
    """The journal of an evaluation of `pairs` (their scans hashed through `hashes`, a
    ContentHashes), keyed by the content hashes of the checkpoints and the scans, so that a refusal
    names the file whose content changed."""
    from dfgat.data.pairs import scan_digests, scans_fingerprint

    digests = scan_digests(dataset, pairs, hashes)
    content_hashes = {"scans": [Path(dataset.root) / name for name in digests]}
    for name, checkpoint in given_checkpoints(settings).items():
        if checkpoint is not None:
            content_hashes[f"{name}_sha1"] = [checkpoint]
    return Journal(
        path,
        journal_key(settings, pairs_fingerprint(pairs), scans_fingerprint(digests)),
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
