"""The poses of a whole drive from registration: each scan registered with DFGAT (then ICP) to the
`skip` scans before it, the consecutive edges chained into poses, and, where an edge that skips a
scan disagrees with the chain, a pose graph over every edge (Open3D's, with its line-process pruning
of wrong edges) that settles the poses.

For keyframe drives (scans metres and many degrees apart), where odometry that follows a stream of
scans (KISS-ICP) loses track: registration needs no motion prior. Edges are journalled, so a killed
run resumes with the edges it had registered.

    edge (i -> j), j < i: T_j_i maps scan i into scan j's frame; poses P_i map scan i into scan 0's
    frame, so that P_j^-1 P_i = T_j_i for an edge that agrees with the poses.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from contextlib import nullcontext
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dfgat.files.journal import Journal
from dfgat.geometry.registration import fitness_at, icp, icp_cloud
from dfgat.geometry.se3 import pose_difference
from dfgat.pipelines.loops import LoopSettings, search_loops
from dfgat.pipelines.pose_graph import edge_disagreement, settle_pose_graph

log = logging.getLogger(__name__)

# how each scan's pose was found (DriveOdometry.posed)
POSED_BY = ("first", "consecutive", "skip", "untrusted")
# the settings that choose how the edges are chained, not what an edge is (`motion_prior_edges`)
MOTION_PRIOR_FIELDS = ("motion_prior_m", "motion_prior_share", "motion_prior_deg")
# the loop closures of a drive (DriveOdometry.loops)
LOOP_COUNTS = ("candidates", "verified", "kept")


@dataclass(frozen=True)
class DriveOdometrySettings:
    """skip: edges from each scan to the `skip` scans before it (1: consecutive edges only, no check);
    icp_distances: the correspondence distances (m) of point-to-plane ICP rounds after the DFGAT pose,
    coarse to fine (each on clouds voxelised at a third of it); min_fitness: an edge whose last ICP
    round keeps fewer of its points within that distance is not trusted; max_disagreement_m / _deg: a
    skip edge further than this from the chained poses calls the pose graph; edge_prune_threshold:
    Open3D's line-process weight under which an uncertain edge is dropped by the optimisation;
    max_icp_move_m / _deg: an edge's ICP that moves the registration's pose further than this is
    not taken (the registration's pose is kept, its fitness measured where it is);
    deterministic: every edge's ICP by dfgat's own deterministic point-to-plane ICP and the pose
    graph's information matrices summed in one fixed order, so that a drive registered again, or
    resumed from its journal, writes the same poses bit for bit (the thread count kept);
    motion_prior_m / _share / _deg: a scan no edge is trusted for is chained by its nearest edge
    only where that lands within `motion_prior_m` + `motion_prior_share` x the step before, and
    `motion_prior_deg`, of the step before repeated; else by that repeated step (`motion_prior_edges`)."""

    skip: int = 2
    icp_distances: tuple[float, ...] = (1.0, 0.3)
    min_fitness: float = 0.3
    max_disagreement_m: float = 0.2
    max_disagreement_deg: float = 1.0
    edge_prune_threshold: float = 0.25
    deterministic: bool = False
    max_icp_move_m: float = 0.15
    max_icp_move_deg: float = 2.0
    motion_prior_m: float = 2.0
    motion_prior_share: float = 0.75
    motion_prior_deg: float = 90.0

    def __post_init__(self) -> None:
        if int(self.skip) != self.skip or self.skip < 1:
            raise ValueError(f"skip={self.skip}: expected a whole number >= 1")
        distances = tuple(float(d) for d in self.icp_distances)
        if not all(np.isfinite(d) and d > 0 for d in distances):
            raise ValueError(f"icp_distances={list(self.icp_distances)}: expected positive distances (m)")
        object.__setattr__(self, "icp_distances", distances)
        if not 0.0 <= self.min_fitness <= 1.0:
            raise ValueError(f"min_fitness={self.min_fitness}: expected a share in [0, 1]")
        for name in MOTION_PRIOR_FIELDS:
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"{name}={getattr(self, name)}: expected a finite number >= 0")


@dataclass
class Edge:
    """scan `source` registered into scan `target` (target < source): transformation T_target_source
    (4, 4), the last ICP round's fitness (the scans' overlap), whether it is trusted and, if not, why."""

    source: int
    target: int
    transformation: np.ndarray
    icp_fitness: float
    trusted: bool
    reason: str = ""

    def record(self) -> dict[str, Any]:
        return {
            "source": self.source,
            "target": self.target,
            "transformation": self.transformation.tolist(),
            "icp_fitness": self.icp_fitness,
            "trusted": self.trusted,
            "reason": self.reason,
        }

    @classmethod
    def from_record(cls, record: dict[str, Any]) -> Edge:
        return cls(
            int(record["source"]),
            int(record["target"]),
            np.asarray(record["transformation"], dtype=np.float64),
            float(record["icp_fitness"]),
            bool(record["trusted"]),
            str(record.get("reason", "")),
        )


@dataclass
class DriveOdometry:
    """poses (S, 4, 4) of every scan in the first scan's frame; the edges; how many scans were posed
    each way (POSED_BY: the first scan, by its consecutive edge, by a skip edge when the consecutive
    one was not trusted, by an untrusted edge when none was); how many skip edges disagreed with the
    chain, whether the pose graph ran, and the edges it pruned; the loop closures (LOOP_COUNTS:
    revisit candidates, loop edges verified, loop edges the pose graph kept; `dfgat.pipelines.loops`)."""

    poses: np.ndarray
    edges: list[Edge]
    posed: dict[str, int]
    disagreements: int
    pose_graph: bool
    pruned_edges: int = 0
    seconds: float = 0.0
    loops: dict[str, int] = field(default_factory=lambda: dict.fromkeys(LOOP_COUNTS, 0))
    loop_edges: list[tuple[int, int]] = field(default_factory=list)  # (source, target) of those kept
    predicted: int = 0  # scans chained by the step before repeated (`motion_prior_edges`)

    def summary(self) -> dict[str, Any]:
        steps = np.linalg.norm(np.diff(self.poses[:, :3, 3], axis=0), axis=1)
        return {
            "scans": len(self.poses),
            "posed": dict(self.posed),
            "edges": len(self.edges),
            "untrusted_edges": sum(not e.trusted for e in self.edges),
            "predicted": self.predicted,
            "disagreements": self.disagreements,
            "pose_graph": self.pose_graph,
            "pruned_edges": self.pruned_edges,
            "loops": dict(self.loops),
            "loop_edges": [list(pair) for pair in self.loop_edges],
            "path_length_m": float(steps.sum()),
            "seconds": self.seconds,
        }


def refine_edge(
    src_xyz: np.ndarray,
    ref_xyz: np.ndarray,
    start: np.ndarray,
    distances: tuple[float, ...],
    deterministic: bool = False,
    clouds: Callable[[str, float], Any] | None = None,
) -> tuple[np.ndarray, float]:
    """Point-to-plane ICP rounds from `start` (src -> ref), one per correspondence distance, each on
    clouds voxelised at a third of it -> (the pose, the last round's ICP fitness); `deterministic`:
    dfgat's own ICP, the same bits on every run; `clouds`: ('source' | 'target', voxel) -> that scan
    prepared by `icp_cloud` (kept by the caller: a drive's scan serves four edges at every scale)."""
    transformation, icp_fitness = np.asarray(start, dtype=np.float64), 0.0
    for distance in distances:
        voxel = distance / 3.0
        prepared = (
            None if clouds is None or deterministic else (clouds("source", voxel), clouds("target", voxel))
        )
        result = icp(
            src_xyz,
            ref_xyz,
            init=transformation,
            max_correspondence_distance=distance,
            max_iteration=50,
            voxel_size=voxel,
            method="point_to_plane",
            deterministic=deterministic,
            clouds=prepared,
        )
        transformation, icp_fitness = result.transformation, result.fitness
    return transformation, icp_fitness


def chain_poses(num_scans: int, edges: list[Edge]) -> tuple[np.ndarray, dict[str, int]]:
    """Poses from the edges, scan by scan: by the consecutive edge when trusted, else by the nearest
    trusted skip edge, else by the consecutive edge as it is (counted 'untrusted')."""
    poses, posed, _, _ = _chain(num_scans, edges, None)
    return poses, posed


# the reason a substituted edge gives (`motion_prior_edges`)
PREDICTED = "no edge trusted and the nearest one far from the step before: the step before repeated"


def motion_prior_edges(
    num_scans: int, edges: list[Edge], settings: DriveOdometrySettings
) -> tuple[list[Edge], int]:
    """The edges with the chain's last resort checked: where no edge of a scan is trusted, the chain
    takes the nearest one (`chain_poses`); when that one lands far from the step before repeated (a
    constant-velocity prediction: a failed registration that turned the scan end for end, or slid it
    a block along a street of facades), it is replaced by an untrusted edge of that prediction, so
    one failed keyframe costs the chain a speed change, not a wrong turn. The first two scans have
    no step before and keep their edges. -> (edges, how many were replaced)."""
    return _chain(num_scans, edges, settings)[2:]


def _predicted_edge(poses: np.ndarray, edge: Edge, prior: DriveOdometrySettings) -> Edge | None:
    """The motion prior for scan `edge.source` >= 2, its earlier scans' `poses` chained: None when
    the untrusted `edge` lands within the prior of the step before repeated, else the untrusted
    edge of that repeated step."""
    from dfgat.geometry.se3 import invert

    index = edge.source
    predicted = poses[index - 1] @ invert(poses[index - 2]) @ poses[index - 1]
    step_m = float(np.linalg.norm(poses[index - 1][:3, 3] - poses[index - 2][:3, 3]))
    metres, degrees = pose_difference(predicted, poses[edge.target] @ edge.transformation)
    far = (
        metres > prior.motion_prior_m + prior.motion_prior_share * step_m or degrees > prior.motion_prior_deg
    )
    if not far:
        return None
    log.warning(
        "scan %d: no edge trusted, and its nearest (to scan %d) lands %.1f m / %.1f deg from the step "
        "before repeated: chained by that step instead",
        index,
        edge.target,
        metres,
        degrees,
    )
    return Edge(
        index, edge.target, invert(poses[edge.target]) @ predicted, edge.icp_fitness, False, PREDICTED
    )


def _chain(
    num_scans: int, edges: list[Edge], prior: DriveOdometrySettings | None
) -> tuple[np.ndarray, dict[str, int], list[Edge], int]:
    """The chain of `chain_poses`, with the motion prior of `motion_prior_edges` when `prior` gives
    its settings -> (poses, how each scan was posed, the edges with the replaced ones swapped in
    place, how many were replaced)."""
    by_source: dict[int, list[Edge]] = {}
    for edge in edges:
        by_source.setdefault(edge.source, []).append(edge)
    poses = np.tile(np.eye(4), (num_scans, 1, 1))
    posed = dict.fromkeys(POSED_BY, 0)
    posed["first"] = 1 if num_scans else 0
    replaced: dict[int, Edge] = {}  # id of an edge replaced -> its replacement
    for index in range(1, num_scans):
        candidates = sorted(by_source.get(index, []), key=lambda e: index - e.target)
        trusted = [e for e in candidates if e.trusted]
        if trusted:
            edge = trusted[0]
            posed["consecutive" if edge.target == index - 1 else "skip"] += 1
        elif candidates:
            edge = candidates[0]
            posed["untrusted"] += 1
            substitute = _predicted_edge(poses, edge, prior) if prior is not None and index >= 2 else None
            if substitute is not None:
                replaced[id(edge)] = edge = substitute
        else:
            raise ValueError(f"scan {index} has no edge to an earlier scan")
        poses[index] = poses[edge.target] @ edge.transformation
    return poses, posed, [replaced.get(id(e), e) for e in edges], len(replaced)


class _Window:
    """The last few scans, read and described once each: the raw points, what the pipeline
    describes (for the matcher) and the clouds ICP refines on (voxelised per scale, a target's with
    its normals)."""

    def __init__(self, read_scan: Callable[[int], np.ndarray], pipeline: Any, size: int):
        self.read_scan, self.pipeline, self.size = read_scan, pipeline, size
        self.points: dict[int, np.ndarray] = {}
        self.described: dict[int, Any] = {}
        self.prepared: dict[tuple[int, float, bool], Any] = {}

    def scan(self, index: int) -> np.ndarray:
        if index not in self.points:
            self.points[index] = np.asarray(self.read_scan(index), dtype=np.float64)
            for old in [k for k in self.points if k < index - self.size]:
                del self.points[old]
        return self.points[index]

    def icp_cloud(self, index: int, voxel: float, normals: bool) -> Any:
        """Scan `index` voxelised for ICP at `voxel` (with its normals when a target), prepared once."""
        key = (index, voxel, normals)
        if key not in self.prepared:
            self.prepared[key] = icp_cloud(self.scan(index), voxel, normals)
            for old in [k for k in self.prepared if k[0] < index - self.size]:
                del self.prepared[old]
        return self.prepared[key]

    def description(self, index: int) -> Any:
        if index not in self.described:
            self.described[index] = self.pipeline.describe(self.scan(index))
            for old in [k for k in self.described if k < index - self.size]:
                del self.described[old]
        return self.described[index]


def register_edge(
    pipeline: Any, window: _Window, source: int, target: int, settings: DriveOdometrySettings
) -> Edge:
    """One edge: DFGAT's pose of scan `source` into scan `target` (the pipeline's own trust rule),
    refined by ICP (`refine_edge`); trusted when both hold."""
    src_xyz, ref_xyz = window.scan(source), window.scan(target)
    src, ref = window.description(source), window.description(target)
    result = pipeline.pose(pipeline.match(src, ref), src, ref)
    reasons = list(pipeline.untrusted_reasons(result, src_xyz, ref_xyz))
    transformation, icp_fitness = refine_edge(
        src_xyz,
        ref_xyz,
        result.transformation,
        settings.icp_distances,
        settings.deterministic,
        lambda role, voxel: window.icp_cloud(source if role == "source" else target, voxel, role == "target"),
    )
    if _beyond(
        pose_difference(transformation, result.transformation),
        settings.max_icp_move_m,
        settings.max_icp_move_deg,
    ):
        # ICP slid off the registration's pose (a sparse sensor's rings snap onto the rings of the
        # scan before, as if it had not moved): the registration's pose stays, judged by its own fit
        transformation = result.transformation
        icp_fitness = fitness_at(src_xyz, ref_xyz, transformation, settings.icp_distances[-1])
    if icp_fitness < settings.min_fitness:
        reasons.append(f"ICP fitness {icp_fitness:.2f} < {settings.min_fitness}")
    return Edge(source, target, transformation, icp_fitness, not reasons, "; ".join(reasons))


def register_edges(
    read_scan: Callable[[int], np.ndarray],
    wanted: list[tuple[int, int]],
    pipeline: Any,
    settings: DriveOdometrySettings,
    journal: Journal | None = None,
    progress: bool = True,
) -> dict[tuple[int, int], Edge]:
    """The edges (source, target) of `wanted` (`register_edge`), those already in `journal` read
    from it and the others appended to it as they are registered."""
    from tqdm import tqdm

    done = {(r["source"], r["target"]): Edge.from_record(r) for r in (journal.resume() if journal else [])}
    window = _Window(read_scan, pipeline, settings.skip)
    edges: dict[tuple[int, int], Edge] = {}
    with journal.appending() if journal is not None else nullcontext(lambda record: None) as append:
        for source, target in tqdm(wanted, desc="edges", unit="edge", disable=not progress):
            edge = done.get((source, target))
            if edge is None:
                edge = register_edge(pipeline, window, source, target, settings)
                append(edge.record())
            edges[(source, target)] = edge
    return edges


def register_drive(
    read_scan: Callable[[int], np.ndarray],
    num_scans: int,
    pipeline: Any,
    settings: DriveOdometrySettings = DriveOdometrySettings(),
    journal: Journal | None = None,
    progress: bool = True,
    loops: LoopSettings | None = None,
) -> DriveOdometry:
    """The poses of `num_scans` consecutive scans (`read_scan(i)` -> (N_i, 3) in the sensor's frame)
    with `pipeline` (a DFGATRegistration): the edges (module docstring), journalled when `journal`
    is given (a resumed run keeps the edges it finds there), chained into poses; with `loops`, the
    drive's revisits registered and verified (`dfgat.pipelines.loops`); and a pose graph when a skip
    edge disagrees with the chain or a loop edge is verified."""
    started = time.perf_counter()
    if num_scans < 1:
        raise ValueError("a drive needs at least one scan")
    wanted = [(i, i - d) for i in range(1, num_scans) for d in range(1, settings.skip + 1) if i - d >= 0]
    edges = list(register_edges(read_scan, wanted, pipeline, settings, journal, progress).values())
    poses, posed, edges, predicted = _chain(num_scans, edges, settings)  # its motion prior applied
    disagreeing = [
        e
        for e in edges
        if e.trusted
        and e.target != e.source - 1
        and _beyond(edge_disagreement(e, poses), settings.max_disagreement_m, settings.max_disagreement_deg)
    ]
    found = dict.fromkeys(LOOP_COUNTS, 0)
    loop_edges: list[Edge] = []
    cache = _Window(read_scan, pipeline, num_scans)  # the graph reads every trusted edge's clouds
    informations: dict[tuple[int, int], np.ndarray] = {}
    last: list[Any] = []  # [the loop edges last settled, the result]

    def settle(loop_edges: list[Edge]) -> tuple[np.ndarray, int, list[Edge], list[Edge]]:
        # the last round of the loop search settles the same loop edges the drive's graph then does
        same = (
            bool(last)
            and len(last[0]) == len(loop_edges)
            and all(a is b for a, b in zip(last[0], loop_edges))
        )
        if not same:
            result = settle_pose_graph(poses, edges, loop_edges, cache.scan, settings, loops, informations)
            last[:] = [list(loop_edges), result]
        return last[1]

    def settled_poses(loop_edges: list[Edge]) -> tuple[np.ndarray, list[Edge]]:
        poses_now, _, _, judged = settle(loop_edges)
        return poses_now, judged

    def register(pairs: list[tuple[int, int]]) -> list[Edge]:
        return list(register_edges(read_scan, pairs, pipeline, settings, journal, progress).values())

    if loops is not None and loops.enabled:
        loop_edges, found["candidates"], found["verified"] = search_loops(
            poses, register, settled_poses, loops
        )
    pose_graph, pruned, closed = False, 0, []
    if disagreeing or found["verified"]:
        poses, pruned, kept, loop_edges = settle(loop_edges)
        closed = [(e.source, e.target) for e in kept if e.target < e.source - settings.skip]
        found["kept"] = len(closed)
        pose_graph = True
    odometry = DriveOdometry(
        poses,
        edges + loop_edges,
        posed,
        len(disagreeing),
        pose_graph,
        pruned,
        time.perf_counter() - started,
        found,
        closed,
        predicted,
    )
    log.info("registration odometry: %s", odometry.summary())
    return odometry


def _beyond(disagreement: tuple[float, float], metres: float, degrees: float) -> bool:
    return disagreement[0] > metres or disagreement[1] > degrees


EDGES_FORMAT = 2


def edges_journal(folder: Path, key: dict[str, Any]) -> Journal:
    """The journal of a drive's edges in `folder` (edges.jsonl), keyed by what changes them: the
    scans, the weights and the settings."""
    # format 2: an edge's ICP overlap is icp_fitness (was fitness); a journal of format 1 is refused
    return Journal(
        Path(folder) / "edges.jsonl", {"format": EDGES_FORMAT, **key}, what="registration odometry"
    )


def settings_record(settings: DriveOdometrySettings) -> dict[str, Any]:
    record = asdict(settings)
    record["icp_distances"] = list(settings.icp_distances)
    # the motion prior chooses how edges are chained, not what an edge is: a journal of edges
    # registered before it existed (or under other values) still serves
    for name in MOTION_PRIOR_FIELDS:
        record.pop(name)
    return record
