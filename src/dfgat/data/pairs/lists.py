"""The pair-list files: one tab-separated file per split, its header naming the protocol, the data and
the content hash of every scan its pairs use."""

from __future__ import annotations

import hashlib
import json
import logging
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from dfgat.data.ground_truth_pairs import find_pairs_file
from dfgat.data.kitti import KittiOdometry
from dfgat.data.pairs.protocol import COLUMNS, FORMAT_VERSION, Pair, PairListError, PairProtocol
from dfgat.files.atomic import atomic_output
from dfgat.files.content_hash import CACHE_NAME, ContentHashes
from dfgat.files.digests import json_sha1
from dfgat.files.journal import Journal

log = logging.getLogger(__name__)


def pair_list_path(directory: Path, split: str) -> Path:
    return Path(directory) / f"{split}.tsv"


def data_fingerprint(dataset: KittiOdometry, sequences: Iterable[int]) -> str:
    """What a pair list was built from, cheaply: each sequence's poses, calibration and given pairs
    files (bytes) and its scans' names and sizes. Regenerated or replaced data (another seed, other poses) changes it."""
    digest = hashlib.sha1()
    for number in sorted(set(sequences)):
        sequence = dataset[number]
        digest.update(f"sequence {number}\n".encode())
        for path in (sequence.poses_path, sequence.directory / "calib.txt"):
            digest.update(path.read_bytes() if path is not None and path.is_file() else b"-")
        # hashed only where there is one, so the fingerprints of drives without (every KITTI and
        # synthetic drive) stay those of earlier versions and their pair lists stay valid
        given_pairs = find_pairs_file(sequence.directory)
        if given_pairs is not None and given_pairs.is_file():
            digest.update(given_pairs.read_bytes())
        for scan in sequence.scan_paths:
            digest.update(f"{scan.name}:{scan.stat().st_size}\n".encode())
    return digest.hexdigest()[:12]


def scan_digests(dataset: Any, pairs: Iterable[Any], hashes: ContentHashes) -> dict[str, str]:
    """The content hash of every scan the pairs use (both frames of each), by the scan's path under
    the dataset root: what the pairs' ground truth rests on. `dataset`: indexed by a pair's sequence,
    each item with scan_paths (`KittiOdometry`, `dfgat.data.scan_folders.PairFolderDataset`)."""
    root = Path(dataset.root)
    frames = sorted({(pair.sequence, frame) for pair in pairs for frame in (pair.src_frame, pair.ref_frame)})
    digests = {}
    for sequence, frame in frames:
        scan = dataset[sequence].scan_paths[frame]
        digests[scan.relative_to(root).as_posix()] = hashes.digest(scan)
    return digests


def scans_fingerprint(digests: Mapping[str, str]) -> str:
    """SHA-1 (16 hex digits) of scans' content hashes (scan_digests): one value for a journal key."""
    return json_sha1(dict(digests), 16)


def check_scans(
    path: Path,
    header: Mapping[str, str],
    dataset: KittiOdometry,
    pairs: Sequence[Pair],
    hashes: ContentHashes,
) -> dict[str, str]:
    """Refuse a pair list one of whose scans changed since it was built, naming the scan (a list that
    records no content hashes is refused: it was written by an earlier dfgat); returns the scans'
    content hashes now."""
    digests = scan_digests(dataset, pairs, hashes)
    recorded = header.get("scans")
    if recorded is None:
        raise PairListError(
            f"{path}: written by an earlier dfgat (no content hashes of its scans in its header); "
            "rebuild it with `dfgat-pairs overwrite=true` (or remove the file)"
        )
    recorded_digests = json.loads(recorded)
    for name, digest in digests.items():
        if recorded_digests.get(name) != digest:
            raise PairListError(
                f"{dataset.root / name}: its content changed since the pair list {path} was built (content "
                f"hash {digest}, the list recorded {recorded_digests.get(name)}): the ground truth of its "
                "pairs is stale. Rebuild it with `dfgat-pairs overwrite=true` (or restore the scan)."
            )
    return digests


def _header(protocol: PairProtocol, split: str, data: str, scans: Mapping[str, str]) -> list[str]:
    return [
        f"# dfgat pair list, format {FORMAT_VERSION}",
        f"# protocol: {protocol.name}",
        f"# fingerprint: {protocol.fingerprint}",
        f"# data: {data}",
        f"# scans: {json.dumps(dict(scans), sort_keys=True)}",
        f"# split: {split}",
        f"# settings: {json.dumps(protocol.to_dict(), sort_keys=True)}",
        "# transform T (3x4 row-major) maps src_frame points into the ref_frame LiDAR frame",
        "\t".join(COLUMNS),
    ]


def write_pair_list(
    directory: Path,
    protocol: PairProtocol,
    split: str,
    pairs: Iterable[Pair],
    data: str,
    scans: Mapping[str, str] | None = None,
) -> Path:
    """The pairs of one split -> directory/<split>.tsv with the protocol's header, the fingerprint
    `data` of the scans and poses they come from (data_fingerprint) and the content hashes `scans` of
    the scans they use (scan_digests; none for a hand-made list), written atomically."""
    path = pair_list_path(directory, split)
    _write_atomic(
        path, _header(protocol, split, data, scans or {}) + ["\t".join(pair.to_row()) for pair in pairs]
    )
    return path


def _read_header(path: Path) -> dict[str, str]:
    header: dict[str, str] = {}
    with open(path) as handle:
        for line in handle:
            if not line.startswith("#"):
                break
            key, _, value = line[1:].partition(":")
            header[key.strip()] = value.strip()
    return header


def check_header(path: Path, protocol: PairProtocol, split: str, data: str | None = None) -> dict[str, str]:
    """Refuse a pair list written under another protocol, split or data; returns its header."""
    header = _read_header(path)
    if header.get("protocol") != protocol.name or header.get("fingerprint") != protocol.fingerprint:
        raise PairListError(
            f"{path}: written by protocol {header.get('protocol')!r} (fingerprint {header.get('fingerprint')}), "
            f"not by protocol {protocol.name!r} (fingerprint {protocol.fingerprint}); its settings differ. "
            "Remove the file, write elsewhere, or pass overwrite=true to rebuild it."
        )
    if header.get("split") != split:
        raise PairListError(f"{path}: holds split {header.get('split')!r}, expected {split!r}")
    if data is not None and header.get("data") != data:
        raise PairListError(
            f"{path}: built from other data (fingerprint {header.get('data') or 'none: an earlier dfgat'} "
            f"of its scans and poses, the dataset's now {data}): the scans or poses changed since. "
            "Rebuild it with `dfgat-pairs overwrite=true` (or remove the file)."
        )
    return header


def read_pair_list(
    path: str | Path,
    protocol: PairProtocol | None = None,
    split: str | None = None,
    dataset: KittiOdometry | None = None,
    hashes: ContentHashes | None = None,
) -> list[Pair]:
    """Read a pair list; with `protocol` (and `split`), refuse one written under other settings, and
    with `dataset` too, one built from other scans or poses than the dataset holds now, or one of
    whose scans changed content since (named; hashed through `hashes`, by default the cache beside
    the list, which is saved once the scans pass)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: pair list not found; build it with `dfgat-pairs`")
    if protocol is not None:
        split = split or path.stem
        data = data_fingerprint(dataset, protocol.splits[split]) if dataset is not None else None
        header = check_header(path, protocol, split, data)
    pairs = []
    with open(path) as handle:
        for line_number, line in enumerate(handle, start=1):
            if line.startswith("#") or line.startswith("sequence\t") or not line.strip():
                continue
            values = line.rstrip("\n").split("\t")
            if len(values) != len(COLUMNS):
                raise PairListError(f"{path}:{line_number}: {len(values)} columns, {len(COLUMNS)} expected")
            pairs.append(Pair.from_row(values))
    if protocol is not None and dataset is not None:
        hashes = hashes or ContentHashes(path.parent / CACHE_NAME)
        check_scans(path, header, dataset, pairs, hashes)
        hashes.save()
    return pairs


def _write_atomic(path: Path, lines: Iterable[str]) -> None:
    with atomic_output(path) as handle:
        for line in lines:
            handle.write(line + "\n")


def refinement_journal(path: Path, protocol: PairProtocol, data: str, scans: Mapping[str, str]) -> Journal:
    """The append-only record of refined pairs, so a killed run resumes where it stopped, keyed by
    the content hashes of the scans refined too (a scan rewritten between a kill and the resume is
    refined again). Its policy on other settings or data is `restart`: refining is cheap to redo and
    the lists it feeds are rebuilt from it, so nothing of another setup can leak into them."""
    return Journal(
        path,
        {"fingerprint": protocol.fingerprint, "data": data, "scans": scans_fingerprint(scans)},
        "ICP refinement",
    )
