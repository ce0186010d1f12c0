"""Pair protocols: which scans to pair, ICP-refined ground truth, and the resumable pair-list files.

A pair (sequence, ref_frame i, src_frame j) carries T_ij, the transform that maps the source scan j
into the reference scan i's LiDAR frame, refined by ICP from the raw poses when the protocol asks.

Partners are chosen from the poses by the protocol's rule (a distance rule, or `overlap`: partners
whose scans, placed by the poses, share enough voxels), or, for a drive whose ground-truth pairs
the user gave (a pairs file in its sequence folder, `dfgat.data.ground_truth_pairs`), are those pairs. A
protocol's `time_split` cuts one drive into splits by time: a split keeps the pairs whose two frames
both lie in its share of the drive (e.g. train on the first 65 %, test on the last 25 %).

A pair list is a tab-separated file per split with a commented header naming the protocol and a
fingerprint of its settings, so a list written under other settings is never silently reused, and the
content hash of every scan its pairs use, so a scan rewritten since (same name, same size, other
points) refuses the list by name instead of being evaluated against a stale ground truth.
"""

from __future__ import annotations

import hashlib
import json
import logging
import multiprocessing
import os
from collections import Counter
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dfgat.data.folder_lock import holds_folder_lock
from dfgat.data.ground_truth_pairs import find_pairs_file, read_pairs_file
from dfgat.data.kitti import KittiOdometry, KittiSequence
from dfgat.files.atomic import atomic_output
from dfgat.files.content_hash import CACHE_NAME, ContentHashes
from dfgat.files.journal import Journal
from dfgat.geometry.registration import icp, voxel_overlap
from dfgat.geometry.se3 import apply, pose_difference

log = logging.getLogger(__name__)

FORMAT_VERSION = 1
COLUMNS = ["sequence", "ref_frame", "src_frame", "distance", "overlap", "icp_fitness", "icp_rmse"] + [
    f"T{r}{c}" for r in range(3) for c in range(4)
]


class PairListError(ValueError):
    """A pair list that does not belong to the protocol asked for, or a malformed one."""


@dataclass(frozen=True)
class IcpSettings:
    enabled: bool = True
    max_correspondence_distance: float = 0.2
    max_iteration: int = 200
    voxel_size: float = 0.05
    method: str = "point_to_point"
    min_fitness: float = 0.0
    # a pair whose ICP moves its starting pose further than this is dropped: the start (odometry, GPS)
    # was off by more than ICP can be trusted to fix; None: no limit
    max_correction_m: float | None = None
    max_correction_deg: float | None = None


@dataclass(frozen=True)
class PairProtocol:
    """The rules of one pair protocol."""

    name: str
    splits: Mapping[str, Sequence[int]]
    partner: str = "last_within"  # last_within | first_beyond | random_within | overlap
    min_distance: float = 10.0
    max_distance: float | None = None
    lookahead: int = 100
    hop: bool = True  # after a pair (i, j), continue from j + 1 rather than i + 1
    frame_stride: int = 1
    exclude: Sequence[Sequence[int]] = ()  # (sequence, ref_frame, src_frame) triples to drop
    min_overlap: float = 0.0
    min_matching_voxels: int = 0
    overlap_voxel_size: float = 0.3
    icp: IcpSettings = field(default_factory=IcpSettings)
    seed: int = 0
    # split -> [start, end): the share of each sequence's frames (in time order) both frames of the
    # split's pairs lie in; a split not named here uses every frame
    time_split: Mapping[str, Sequence[float]] = field(default_factory=dict)
    # random_within only: more [min, max] distance bands (metres), each giving every frame one more
    # random partner (a dense protocol: partners at 0-11 m and 5-30 m from every frame)
    extra_bands: Sequence[Sequence[float]] = ()
    # overlap only (partners chosen by the overlap their scans are predicted to have, from the poses):
    # up to `partners_per_frame` partners per frame whose predicted shared-voxel share (voxels of
    # `predicted_overlap_voxel_size` m) lies in [min_predicted_overlap, max_predicted_overlap], spread
    # over the candidates' distances; with `distance_band_of_median_range` [low, high] the distance
    # band is that many times the drive's median point range instead of [min_distance, max_distance]
    partners_per_frame: int = 1
    min_predicted_overlap: float = 0.3
    max_predicted_overlap: float = 1.0
    predicted_overlap_voxel_size: float = 0.5
    distance_band_of_median_range: Sequence[float] | None = None

    PARTNERS = ("last_within", "first_beyond", "random_within", "overlap")
    # the overlap partner's settings: hashed only when set otherwise than their field defaults, so
    # the lists of the distance rules keep the fingerprints they were written with
    OVERLAP_SETTINGS = (
        "partners_per_frame",
        "min_predicted_overlap",
        "max_predicted_overlap",
        "predicted_overlap_voxel_size",
        "distance_band_of_median_range",
    )

    def _overlap_settings_changed(self) -> list[str]:
        """The overlap settings that differ from their field defaults."""
        fields = self.__dataclass_fields__
        return [key for key in self.OVERLAP_SETTINGS if getattr(self, key) != fields[key].default]

    def __post_init__(self) -> None:
        if self.partner not in self.PARTNERS:
            raise ValueError(
                f"protocol {self.name!r}: partner {self.partner!r} is not one of {self.PARTNERS}"
            )
        if self.max_distance is not None and self.max_distance < self.min_distance:
            raise ValueError(
                f"protocol {self.name!r}: max_distance {self.max_distance} < min_distance {self.min_distance}"
            )
        for band in self.extra_bands:
            if self.partner != "random_within" or self.hop:
                raise ValueError(
                    f"protocol {self.name!r}: extra_bands need partner 'random_within' and hop false "
                    f"(got partner {self.partner!r}, hop {self.hop})"
                )
            if len(band) != 2 or not 0.0 <= band[0] <= band[1]:
                raise ValueError(
                    f"protocol {self.name!r}: extra band {list(band)}; expected [min, max] metres with 0 <= min <= max"
                )
        self._check_overlap_settings()
        for split, share in self.time_split.items():
            if split not in self.splits:
                raise ValueError(
                    f"protocol {self.name!r}: time_split names split {split!r}; its splits are {sorted(self.splits)}"
                )
            if len(share) != 2 or not 0.0 <= share[0] < share[1] <= 1.0:
                raise ValueError(
                    f"protocol {self.name!r}: time_split.{split} = {list(share)}; expected [start, end) "
                    "with 0 <= start < end <= 1 (shares of the drive's frames)"
                )

    def _check_overlap_settings(self) -> None:
        changed = sorted(self._overlap_settings_changed())
        if changed and self.partner != "overlap":
            raise ValueError(
                f"protocol {self.name!r}: {', '.join(changed)} apply to partner 'overlap' only "
                f"(got partner {self.partner!r})"
            )
        if self.partners_per_frame < 1:
            raise ValueError(
                f"protocol {self.name!r}: partners_per_frame {self.partners_per_frame}; expected >= 1"
            )
        if not 0.0 <= self.min_predicted_overlap <= self.max_predicted_overlap <= 1.0:
            raise ValueError(
                f"protocol {self.name!r}: predicted overlap band [{self.min_predicted_overlap}, "
                f"{self.max_predicted_overlap}]; expected 0 <= min <= max <= 1"
            )
        if self.predicted_overlap_voxel_size <= 0:
            raise ValueError(
                f"protocol {self.name!r}: predicted_overlap_voxel_size {self.predicted_overlap_voxel_size}; "
                "expected > 0 metres"
            )
        band = self.distance_band_of_median_range
        if band is not None and (len(band) != 2 or not 0.0 <= band[0] <= band[1]):
            raise ValueError(
                f"protocol {self.name!r}: distance_band_of_median_range {list(band)}; expected "
                "[low, high] multiples of the drive's median point range, 0 <= low <= high"
            )

    @classmethod
    def from_config(cls, config: Mapping[str, Any]) -> PairProtocol:
        settings = dict(config)
        unknown = set(settings) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValueError(
                f"protocol {settings.get('name')!r}: unknown settings {sorted(unknown)}; "
                f"expected some of {sorted(cls.__dataclass_fields__)}"
            )
        settings["icp"] = IcpSettings(**dict(settings.get("icp") or {}))
        settings["splits"] = {
            split: [int(s) for s in seqs] for split, seqs in dict(settings["splits"]).items()
        }
        settings["exclude"] = tuple(tuple(int(v) for v in triple) for triple in settings.get("exclude") or ())
        settings["time_split"] = {
            split: [float(v) for v in share]
            for split, share in dict(settings.get("time_split") or {}).items()
        }
        settings["extra_bands"] = tuple(
            tuple(float(v) for v in band) for band in settings.get("extra_bands") or ()
        )
        if settings.get("distance_band_of_median_range") is not None:
            settings["distance_band_of_median_range"] = tuple(
                float(v) for v in settings["distance_band_of_median_range"]
            )
        return cls(**settings)

    def to_dict(self) -> dict[str, Any]:
        """Every setting as plain JSON values (what the fingerprint hashes)."""
        settings = asdict(self)
        # settings added later are hashed only when set, so lists built before them keep their fingerprint
        for key in ("max_correction_m", "max_correction_deg"):
            if settings["icp"].get(key) is None:
                settings["icp"].pop(key, None)
        settings["time_split"] = {split: list(share) for split, share in self.time_split.items()}
        if not settings["time_split"]:
            settings.pop("time_split")
        settings["extra_bands"] = [list(band) for band in self.extra_bands]
        if not settings["extra_bands"]:
            settings.pop("extra_bands")
        changed = self._overlap_settings_changed()
        for key in self.OVERLAP_SETTINGS:
            if key not in changed:
                settings.pop(key)
        if self.distance_band_of_median_range is not None:
            settings["distance_band_of_median_range"] = list(self.distance_band_of_median_range)
        settings["splits"] = {split: list(sequences) for split, sequences in self.splits.items()}
        settings["exclude"] = [list(triple) for triple in self.exclude]
        return settings

    @property
    def fingerprint(self) -> str:
        return hashlib.sha1(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()[:12]

    def frame_range(self, split: str, num_frames: int) -> tuple[int, int]:
        """The frames [first, stop) a split's pairs may use in a sequence of `num_frames` scans."""
        start, end = self.time_split.get(split, (0.0, 1.0))
        return int(round(start * num_frames)), int(round(end * num_frames))


@dataclass
class Pair:
    """One registration pair: the source scan `src_frame` and the reference scan `ref_frame` of a
    sequence, and T mapping source points into the reference frame (src first, as everywhere in
    dfgat; the pair-list rows and the protocols' exclude triples keep KITTI's (sequence, i, j) order,
    i the reference)."""

    sequence: int
    src_frame: int
    ref_frame: int
    distance: float
    transform: np.ndarray  # (4, 4) src -> ref, ICP-refined when the protocol refines
    overlap: float = float("nan")
    icp_fitness: float = float("nan")
    icp_rmse: float = float("nan")

    @property
    def key(self) -> tuple[int, int, int]:
        """(sequence, ref_frame, src_frame): the order of the pair-list rows and the exclude triples."""
        return (self.sequence, self.ref_frame, self.src_frame)

    def to_row(self) -> list[str]:
        values = [str(self.sequence), str(self.ref_frame), str(self.src_frame)]
        values += [f"{v:.6f}" for v in (self.distance, self.overlap, self.icp_fitness, self.icp_rmse)]
        values += [f"{v:.10e}" for v in self.transform[:3, :4].reshape(-1)]
        return values

    @classmethod
    def from_row(cls, values: Sequence[str]) -> Pair:
        transform = np.eye(4)
        transform[:3, :4] = np.array(values[7:19], dtype=np.float64).reshape(3, 4)
        return cls(
            sequence=int(values[0]),
            ref_frame=int(values[1]),
            src_frame=int(values[2]),
            distance=float(values[3]),
            overlap=float(values[4]),
            icp_fitness=float(values[5]),
            icp_rmse=float(values[6]),
            transform=transform,
        )


# ---------------------------------------------------------------------------------------------
# Choosing partners


def select_frame_pairs(
    positions: np.ndarray, protocol: PairProtocol, sequence: int, frames: tuple[int, int] | None = None
) -> list[tuple[int, int, float]]:
    """positions: (F, 3) LiDAR centres -> [(ref_frame, src_frame, distance)] under the protocol's rule,
    both frames within `frames` = [first, stop) (default: all).

    last_within: the last frame before the first one more than min_distance away within the next
    `lookahead` frames ("about 10 m", FCGF / D3Feat). first_beyond: the first frame at least
    min_distance (and at most max_distance) away. random_within: one random frame whose distance lies
    in [min_distance, max_distance], and one more per `extra_bands` entry (a frame drawn twice counts once).
    The `overlap` rule needs the scans too: `select_overlap_pairs`.
    """
    if protocol.partner == "overlap":
        raise ValueError(
            f"protocol {protocol.name!r}: partner 'overlap' chooses from the scans as well as the poses "
            "(select_overlap_pairs)"
        )
    rng = np.random.default_rng([protocol.seed, sequence])
    excluded = {(s, i, j) for s, i, j in protocol.exclude}
    upper = np.inf if protocol.max_distance is None else protocol.max_distance
    bands = [(protocol.min_distance, upper), *protocol.extra_bands]
    frame, stop = frames if frames is not None else (0, len(positions))
    pairs: list[tuple[int, int, float]] = []
    while frame < stop:
        window = np.arange(frame + 1, min(frame + 1 + protocol.lookahead, stop))
        distances = np.linalg.norm(positions[window] - positions[frame], axis=1)
        partners: list[int] = []
        if protocol.partner == "last_within":
            beyond = np.flatnonzero(distances > protocol.min_distance)
            if len(beyond) and beyond[0] > 0:
                partners.append(int(window[beyond[0] - 1]))
        else:
            for low, high in bands:
                candidates = np.flatnonzero((distances >= low) & (distances <= high))
                if len(candidates):
                    pick = candidates[0] if protocol.partner == "first_beyond" else rng.choice(candidates)
                    if int(window[pick]) not in partners:  # two bands may draw the same frame
                        partners.append(int(window[pick]))
        partners = [p for p in partners if (sequence, frame, p) not in excluded]
        for partner in partners:
            distance = float(np.linalg.norm(positions[partner] - positions[frame]))
            pairs.append((frame, partner, distance))
        if partners and protocol.hop:
            frame = partners[0] + 1
        else:
            frame += protocol.frame_stride
    return pairs


def world_voxel_keys(xyz: np.ndarray, lidar_pose: np.ndarray, voxel_size: float) -> np.ndarray:
    """xyz: (N, 3) in the LiDAR frame, lidar_pose: (4, 4) LiDAR -> world -> the sorted unique keys
    (V,) int64 of the world-frame voxels of `voxel_size` m the scan's points fall in."""
    cells = np.floor(apply(lidar_pose, xyz) / voxel_size).astype(np.int64)
    # 21 bits a coordinate: +-1e6 voxels, far more than a drive spans
    cells = (cells + (1 << 20)) & ((1 << 21) - 1)
    return np.unique((cells[:, 0] << 42) | (cells[:, 1] << 21) | cells[:, 2])


def shared_voxel_share(keys_a: np.ndarray, keys_b: np.ndarray) -> float:
    """The share of voxels two scans have in common, of the larger one's: (A,), (B,) sorted unique
    keys -> |A and B| / max(|A|, |B|) in [0, 1]; both scans see at least that share of each other."""
    if len(keys_a) == 0 or len(keys_b) == 0:
        return 0.0
    common = len(np.intersect1d(keys_a, keys_b, assume_unique=True))
    return common / max(len(keys_a), len(keys_b))


def overlap_distance_band(
    protocol: PairProtocol, scans: Mapping[int, np.ndarray], frames: tuple[int, int]
) -> tuple[float, float]:
    """[low, high] metres between partners: the protocol's min/max distance, or with
    distance_band_of_median_range that many times the drive's median point range (the median of
    each scan's median range, over at most 50 scans of `frames` evenly spaced; `scans`: frame ->
    (N, 3) in the LiDAR frame), so an indoor drive (ranges of 2-5 m) and a street drive (10-30 m)
    each get a band of their own scale."""
    if protocol.distance_band_of_median_range is None:
        upper = np.inf if protocol.max_distance is None else protocol.max_distance
        return protocol.min_distance, upper
    first, stop = frames
    sample = np.unique(np.linspace(first, stop - 1, num=min(50, stop - first)).round().astype(int))
    scale = float(np.median([np.median(np.linalg.norm(scans[int(f)], axis=1)) for f in sample]))
    low, high = protocol.distance_band_of_median_range
    return low * scale, high * scale


def select_overlap_pairs(
    sequence: KittiSequence, protocol: PairProtocol, sequence_id: int, frames: tuple[int, int]
) -> list[tuple[int, int, float]]:
    """Partners by predicted overlap -> [(ref_frame, src_frame, distance)], both frames in `frames`.

    Every `frame_stride`-th frame i is paired with up to `partners_per_frame` later frames j (within
    `lookahead`) whose scans, placed in the world by the poses, share a voxel share in
    [min_predicted_overlap, max_predicted_overlap] (`shared_voxel_share`) and whose distance lies in
    the band (`overlap_distance_band`). The candidates are sorted by distance and cut into
    `partners_per_frame` equal runs, one seeded random partner from each: near and far partners both,
    where a distance rule would have missed every partner of an indoor drive or turned a narrow-field
    sensor's partners out of its view.
    """
    first, stop = frames
    if stop - first < 2:
        return []
    rng = np.random.default_rng([protocol.seed, sequence_id])
    excluded = {(s, i, j) for s, i, j in protocol.exclude}
    # every scan read once: for the drive's scale and for its voxels
    scans = {frame: sequence.read_scan(frame).xyz for frame in range(first, stop)}
    low, high = overlap_distance_band(protocol, scans, frames)
    poses = sequence.lidar_poses
    positions = poses[:, :3, 3]
    keys = {
        frame: world_voxel_keys(xyz, poses[frame], protocol.predicted_overlap_voxel_size)
        for frame, xyz in scans.items()
    }
    pairs: list[tuple[int, int, float]] = []
    for frame in range(first, stop, protocol.frame_stride):
        window = np.arange(frame + 1, min(frame + 1 + protocol.lookahead, stop))
        distances = np.linalg.norm(positions[window] - positions[frame], axis=1)
        distance_to = {int(j): float(d) for j, d in zip(window, distances)}
        candidates = [
            j
            for j, d in distance_to.items()
            if low <= d <= high
            if protocol.min_predicted_overlap
            <= shared_voxel_share(keys[frame], keys[j])
            <= protocol.max_predicted_overlap
            and (sequence_id, frame, j) not in excluded
        ]
        if not candidates:
            continue
        candidates.sort(key=lambda j: (distance_to[j], j))
        runs = np.array_split(np.asarray(candidates), min(protocol.partners_per_frame, len(candidates)))
        for run in runs:
            partner = int(rng.choice(run))
            pairs.append((frame, partner, distance_to[partner]))
    return pairs


# ---------------------------------------------------------------------------------------------
# Refining one pair (runs in a worker process)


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


# ---------------------------------------------------------------------------------------------
# Files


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
    return hashlib.sha1(json.dumps(dict(digests), sort_keys=True).encode()).hexdigest()[:16]


def _check_scans(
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


def _check_header(path: Path, protocol: PairProtocol, split: str, data: str | None = None) -> dict[str, str]:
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
        header = _check_header(path, protocol, split, data)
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
        _check_scans(path, header, dataset, pairs, hashes)
        hashes.save()
    return pairs


def _write_atomic(path: Path, lines: Iterable[str]) -> None:
    with atomic_output(path) as handle:
        for line in lines:
            handle.write(line + "\n")


def _refinement_journal(path: Path, protocol: PairProtocol, data: str, scans: Mapping[str, str]) -> Journal:
    """The append-only record of refined pairs, so a killed run resumes where it stopped, keyed by
    the content hashes of the scans refined too (a scan rewritten between a kill and the resume is
    refined again). Its policy on other settings or data is `restart`: refining is cheap to redo and
    the lists it feeds are rebuilt from it, so nothing of another setup can leak into them."""
    return Journal(
        path,
        {"fingerprint": protocol.fingerprint, "data": data, "scans": scans_fingerprint(scans)},
        "ICP refinement",
    )


# ---------------------------------------------------------------------------------------------
# Building the lists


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
            header = _check_header(path, protocol, split, data[split])
            reused = read_pair_list(path)
            _check_scans(path, header, dataset, reused, hashes)
            summary[split] = {"path": str(path), "pairs": len(reused), "reused": True}
        else:
            pending_splits.append(split)
    if not pending_splits:
        hashes.save()
        return summary

    all_jobs = _candidate_jobs(dataset, protocol, pending_splits)
    journal = _refinement_journal(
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
