"""Building the pair lists of a protocol: the candidates of each split, each refined by ICP in a worker
process and dropped by the protocol's rules, journalled so a killed build resumes."""

from __future__ import annotations

import logging
import multiprocessing
import os
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dfgat.data.folder_lock import holds_folder_lock
from dfgat.data.ground_truth_pairs import find_pairs_file, read_pairs_file
from dfgat.data.kitti import KittiOdometry, KittiSequence
from dfgat.data.pairs.lists import (
    check_header,
    check_scans,
    data_fingerprint,
    pair_list_path,
    read_pair_list,
    refinement_journal,
    scan_digests,
    write_pair_list,
)
from dfgat.data.pairs.protocol import IcpSettings, Pair, PairListError, PairProtocol
from dfgat.data.pairs.selection import select_frame_pairs, select_overlap_pairs
from dfgat.files.content_hash import CACHE_NAME, ContentHashes
from dfgat.geometry.registration import icp, voxel_overlap
from dfgat.geometry.se3 import pose_difference

log = logging.getLogger(__name__)


@dataclass
class _Job:
    root: str
    sequence: int
    src_frame: int
    ref_frame: int
    distance: float
    raw_transform: np.ndarray
    protocol: PairProtocol


def _refine(job: _Job) -> tuple[Pair, str]:
    """Returns the pair and why the protocol drops it ("" when it keeps it)."""
    sequence = KittiOdometry(job.root)[job.sequence]
    ref_xyz = sequence.read_scan(job.ref_frame).xyz
    src_xyz = sequence.read_scan(job.src_frame).xyz
    settings = job.protocol.icp
    transform, fitness, rmse = job.raw_transform, float("nan"), float("nan")
    if settings.enabled:
        result = icp(
            source_xyz=src_xyz,
            target_xyz=ref_xyz,
            init=job.raw_transform,
            max_correspondence_distance=settings.max_correspondence_distance,
            max_iteration=settings.max_iteration,
            voxel_size=settings.voxel_size,
            method=settings.method,
        )
        transform, fitness, rmse = result.transformation, result.fitness, result.inlier_rmse
    overlap, matching_voxels = voxel_overlap(
        src_xyz, ref_xyz, transform, voxel_size=job.protocol.overlap_voxel_size
    )
    pair = Pair(job.sequence, job.src_frame, job.ref_frame, job.distance, transform, overlap, fitness, rmse)
    if overlap < job.protocol.min_overlap:
        return pair, "overlap"
    if matching_voxels < job.protocol.min_matching_voxels:
        return pair, "matching_voxels"
    return pair, icp_drop_reason(settings, fitness, job.raw_transform, transform) if settings.enabled else ""


def icp_drop_reason(settings: IcpSettings, fitness: float, start: np.ndarray, end: np.ndarray) -> str:
    """Why the ICP refinement of a pair (from pose `start` to `end`, both (4, 4)) is not to be
    trusted: "icp_fitness", "icp_correction" (it moved the start further than allowed) or ""."""
    if fitness < settings.min_fitness:
        return "icp_fitness"
    moved_m, moved_deg = pose_difference(start, end)
    if (settings.max_correction_m is not None and moved_m > settings.max_correction_m) or (
        settings.max_correction_deg is not None and moved_deg > settings.max_correction_deg
    ):
        return "icp_correction"
    return ""


def _sequence_candidates(
    sequence: KittiSequence, protocol: PairProtocol, sequence_id: int, frames: tuple[int, int]
) -> list[tuple[int, int, float, np.ndarray]]:
    """(ref_frame, src_frame, distance, raw src -> ref transform) of one sequence within `frames`:
    the user's given pairs when its folder holds a pairs file, else partners chosen from the poses."""
    first, stop = frames
    given = find_pairs_file(sequence.directory)
    if given is not None:
        excluded = {(s, i, j) for s, i, j in protocol.exclude}
        return [
            (row.i, row.j, row.distance, row.transform)
            for row in read_pairs_file(given, num_scans=len(sequence))
            if first <= min(row.i, row.j)
            and max(row.i, row.j) < stop
            and (sequence_id, row.i, row.j) not in excluded
        ]
    if protocol.partner == "overlap":
        chosen = select_overlap_pairs(sequence, protocol, sequence_id, frames)
    else:
        chosen = select_frame_pairs(sequence.positions(), protocol, sequence_id, frames)
    return [(i, j, distance, sequence.relative_transform(i, j)) for i, j, distance in chosen]


def _candidate_jobs(
    dataset: KittiOdometry, protocol: PairProtocol, splits: Sequence[str]
) -> dict[str, list[_Job]]:
    jobs: dict[str, list[_Job]] = {}
    for split in splits:
        jobs[split] = []
        for sequence_id in protocol.splits[split]:
            sequence = dataset[sequence_id]
            frames = protocol.frame_range(split, len(sequence))
            for ref_frame, src_frame, distance, raw in _sequence_candidates(
                sequence, protocol, sequence_id, frames
            ):
                jobs[split].append(
                    _Job(str(dataset.root), sequence_id, src_frame, ref_frame, distance, raw, protocol)
                )
    return jobs


def _run_jobs(jobs: list[_Job], num_workers: int) -> Iterator[tuple[Pair, str]]:
    if num_workers <= 1 or len(jobs) <= 1:
        yield from map(_refine, jobs)
        return
    # spawn: Open3D's thread pools do not survive a fork cleanly
    with multiprocessing.get_context("spawn").Pool(processes=num_workers) as pool:
        yield from pool.imap_unordered(_refine, jobs, chunksize=1)


@holds_folder_lock("output_dir", "dfgat-pairs")
def build_pair_lists(
    dataset_root: str | Path,
    protocol: PairProtocol,
    output_dir: str | Path,
    num_workers: int | None = None,
    overwrite: bool = False,
    progress: bool = True,
    splits: Sequence[str] | None = None,
) -> dict[str, dict[str, Any]]:
    """Build (or reuse) one pair list per split under `output_dir`; resumable after a kill.
    `splits` limits the work to some of the protocol's splits (e.g. only `test` for an evaluation
    on a dataset that holds only the test sequences); the lists keep the whole protocol's fingerprint.

    Holds the output folder's lock meanwhile (a second writer fails fast by name).
    Returns per split: path, number of pairs kept and dropped, and whether the list was reused.
    """
    from tqdm import tqdm

    dataset = KittiOdometry(dataset_root)
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    num_workers = num_workers or min(os.cpu_count() or 1, 8)
    summary: dict[str, dict[str, Any]] = {}

    unknown = sorted(set(splits or ()) - set(protocol.splits))
    if unknown:
        raise PairListError(
            f"splits={unknown}: protocol {protocol.name!r} has splits {sorted(protocol.splits)}"
        )
    pending_splits = []
    hashes = ContentHashes(output_dir / CACHE_NAME)
    data = {split: data_fingerprint(dataset, protocol.splits[split]) for split in splits or protocol.splits}
    for split in splits or protocol.splits:
        path = pair_list_path(output_dir, split)
        if path.is_file() and not overwrite:
            header = check_header(path, protocol, split, data[split])
            reused = read_pair_list(path)
            check_scans(path, header, dataset, reused, hashes)
            summary[split] = {"path": str(path), "pairs": len(reused), "reused": True}
        else:
            pending_splits.append(split)
    if not pending_splits:
        hashes.save()
        return summary

    all_jobs = _candidate_jobs(dataset, protocol, pending_splits)
    journal = refinement_journal(
        output_dir / f".{protocol.name}.journal.jsonl",
        protocol,
        "+".join(data[s] for s in pending_splits),
        scan_digests(dataset, [job for split in pending_splits for job in all_jobs[split]], hashes),
    )
    if overwrite:
        journal.remove()
    elif journal.differences():
        log.warning("%s: written under other settings or data; refining every pair again", journal.path)
    done: dict[tuple[int, int, int], tuple[Pair, str]] = {}
    for record in journal.resume(on_mismatch="restart"):
        pair = Pair.from_row(record["row"])
        done[pair.key] = (pair, "" if record["keep"] else record.get("reason", "dropped"))
    todo = [
        job
        for split in pending_splits
        for job in all_jobs[split]
        if (job.sequence, job.ref_frame, job.src_frame) not in done
    ]
    if done:
        log.info("resuming %s: %d pairs already refined, %d to go", protocol.name, len(done), len(todo))
    with journal.appending() as append:
        bar = tqdm(
            total=len(todo),
            desc=f"ICP {protocol.name} pairs",
            unit="pair",
            disable=not progress,
            initial=0,
            postfix={"resumed": len(done)},
        )
        for pair, reason in _run_jobs(todo, num_workers):
            append({"row": pair.to_row(), "keep": not reason, "reason": reason})
            done[pair.key] = (pair, reason)
            bar.update(1)
        bar.close()

    for split in pending_splits:
        results = [done[(job.sequence, job.ref_frame, job.src_frame)] for job in all_jobs[split]]
        kept = [pair for pair, reason in results if not reason]
        dropped_by = dict(Counter(reason for _, reason in results if reason))
        if dropped_by:
            log.warning(
                "%s/%s: %d of %d pairs dropped (%s)",
                protocol.name,
                split,
                len(results) - len(kept),
                len(results),
                ", ".join(f"{count} by {reason}" for reason, count in sorted(dropped_by.items())),
            )
        path = write_pair_list(
            output_dir, protocol, split, kept, data[split], scan_digests(dataset, kept, hashes)
        )
        summary[split] = {
            "path": str(path),
            "pairs": len(kept),
            "dropped": len(results) - len(kept),
            "dropped_by": dropped_by,
            "reused": False,
        }
    journal.remove()
    hashes.save()
    return summary
