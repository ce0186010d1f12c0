"""A drive's pose graph: Open3D's global optimisation over the registered edges (consecutive
edges and loop edges certain, skip edges uncertain, pruned by its line process), each edge weighted
by the information matrix of its two clouds, and the loop edges judged against the settled poses.

Edges are `dfgat.pipelines.drive_odometry.Edge`s (source, target, transformation T_target_source,
trusted); settings the drive's DriveOdometrySettings (skip, icp_distances, edge_prune_threshold,
deterministic).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np

from dfgat.geometry.registration import to_open3d, voxel_downsample
from dfgat.geometry.se3 import invert, pose_difference
from dfgat.pipelines.loops import LoopSettings

# the information of an untrusted edge the graph needs to stay in one piece (`_weak_links`), relative
# to what its clouds give
WEAK_LINK_INFORMATION = 0.01

if TYPE_CHECKING:
    from dfgat.pipelines.drive_odometry import Edge


def edge_disagreement(edge: Edge, poses: np.ndarray) -> tuple[float, float]:
    """How far `edge` is from the poses: (metres, degrees) of P_target^-1 P_source against T."""
    return pose_difference(edge.transformation, invert(poses[edge.target]) @ poses[edge.source])


def information_matrix(
    source_xyz: np.ndarray, target_xyz: np.ndarray, distance: float, transformation: np.ndarray
) -> np.ndarray:
    """The (6, 6) information matrix of an edge, as Open3D's get_information_matrix_from_point_clouds
    defines it (for each source point moved by `transformation` within `distance` of a target point,
    the target point q adds G^T G with G = [[0, z, -y, 1, 0, 0], [-z, 0, x, 0, 1, 0], [y, -x, 0, 0, 0,
    1]] at q), but summed in one fixed order (einsum over the points, no threads)."""
    from scipy.spatial import cKDTree

    moved = np.einsum("ij,nj->ni", transformation[:3, :3], source_xyz) + transformation[:3, 3]
    found, index = cKDTree(target_xyz).query(moved, distance_upper_bound=distance, workers=1)
    q = target_xyz[index[np.isfinite(found)]]
    x, y, z = q[:, 0], q[:, 1], q[:, 2]
    zero, one = np.zeros(len(q)), np.ones(len(q))
    g = np.stack(
        [
            np.stack([zero, z, -y, one, zero, zero], axis=1),
            np.stack([-z, zero, x, zero, one, zero], axis=1),
            np.stack([y, -x, zero, zero, zero, one], axis=1),
        ],
        axis=1,
    )  # (M, 3, 6)
    return np.einsum("mri,mrj->ij", g, g)


def optimise_pose_graph(
    poses: np.ndarray,
    edges: list[Edge],
    clouds: Callable[[int], np.ndarray],
    settings: Any,
    informations: dict[tuple[int, int], np.ndarray] | None = None,
) -> tuple[np.ndarray, int, list[Edge]]:
    """Open3D's global optimisation (Levenberg-Marquardt with line processes) of `poses` over the
    trusted edges: consecutive and loop edges as certain, skip edges as uncertain (prunable), each weighted by the information matrix of its clouds at the finest ICP distance
    (kept in `informations` by (source, target), for a graph optimised again) -> (poses, edges
    pruned, the edges kept)."""
    import open3d as o3d

    registration = o3d.pipelines.registration
    graph = registration.PoseGraph()
    for pose in poses:
        graph.nodes.append(registration.PoseGraphNode(np.asarray(pose, dtype=np.float64)))
    distance = settings.icp_distances[-1]
    used = [e for e in edges if e.trusted]
    weak = _weak_links(edges)
    informations = {} if informations is None else informations
    for edge in used + weak:
        information = informations.get((edge.source, edge.target))
        if information is None:
            source = to_open3d(voxel_downsample(clouds(edge.source), distance / 3.0))
            target = to_open3d(voxel_downsample(clouds(edge.target), distance / 3.0))
            information = (
                information_matrix(
                    np.asarray(source.points), np.asarray(target.points), distance, edge.transformation
                )
                if settings.deterministic
                else registration.get_information_matrix_from_point_clouds(
                    source, target, distance, edge.transformation
                )
            )
            informations[(edge.source, edge.target)] = information
        # a skip edge may be wrong (the line process weighs and prunes it); a loop edge is judged
        # before (`_settle`): as an uncertain edge far from a drifted chain it would get no weight
        uncertain = edge.source - settings.skip <= edge.target < edge.source - 1 and edge.trusted
        if not edge.trusted:
            information = information * WEAK_LINK_INFORMATION
        graph.edges.append(
            registration.PoseGraphEdge(
                edge.source, edge.target, edge.transformation, information, uncertain=uncertain
            )
        )
    option = registration.GlobalOptimizationOption(
        max_correspondence_distance=distance,
        edge_prune_threshold=settings.edge_prune_threshold,
        reference_node=0,
    )
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        registration.global_optimization(
            graph,
            registration.GlobalOptimizationLevenbergMarquardt(),
            registration.GlobalOptimizationConvergenceCriteria(),
            option,
        )
    optimised = np.stack([np.asarray(node.pose) for node in graph.nodes])
    optimised = invert(optimised[0]) @ optimised  # scan 0 stays the frame
    kept_pairs = {(int(e.source_node_id), int(e.target_node_id)) for e in graph.edges}
    kept = [e for e in used if (e.source, e.target) in kept_pairs]
    return optimised, len(used) + len(weak) - len(graph.edges), kept


def _weak_links(edges: list[Edge]) -> list[Edge]:
    """The untrusted edges that keep the graph in one piece: for every scan with no trusted edge to
    an earlier one, its edge to the nearest earlier scan (the one the chain posed it by). Open3D
    does not optimise a graph in pieces at all (it warns and leaves every pose as it was), and a
    drive's loops must still close across one bad edge; such an edge enters with a hundredth of its
    information, so that a loop's correction bends the chain there rather than elsewhere."""
    sources = {e.source for e in edges}
    anchored = {e.source for e in edges if e.trusted and e.target < e.source}
    nearest: dict[int, Edge] = {}
    for edge in edges:
        if edge.source not in anchored and edge.target < edge.source:
            if edge.source not in nearest or edge.target > nearest[edge.source].target:
                nearest[edge.source] = edge
    return [nearest[source] for source in sorted(sources - anchored) if source in nearest]


def settle_pose_graph(
    chained: np.ndarray,
    edges: list[Edge],
    loop_edges: list[Edge],
    clouds: Callable[[int], np.ndarray],
    settings: Any,
    loops: LoopSettings | None,
    informations: dict[tuple[int, int], np.ndarray] | None = None,
) -> tuple[np.ndarray, int, list[Edge], list[Edge]]:
    """The pose graph from the chained poses over the drive's edges and its verified loop edges;
    while a verified loop edge (kept or pruned) disagrees with the settled poses beyond the loops'
    bound, the worst of them is dropped (marked untrusted) and the graph settled again from the
    chain: one wrong loop bends the graph, and the line process then prunes the right ones too.
    `informations`: the edges' information matrices (optimise_pose_graph), kept for the next call.
    -> (poses, edges pruned, edges kept, the loop edges as judged)."""
    informations = {} if informations is None else informations
    loop_edges = list(loop_edges)
    while True:
        poses, pruned, kept = optimise_pose_graph(chained, edges + loop_edges, clouds, settings, informations)
        judged = [e for e in loop_edges if e.trusted]  # those the line process pruned too
        if loops is None or not judged:
            return poses, pruned, kept, loop_edges
        gap = {
            id(e): max(m / loops.max_residual_m, d / loops.max_residual_deg)
            for e in judged
            for m, d in [edge_disagreement(e, poses)]
        }
        worst = max(judged, key=lambda e: gap[id(e)])
        if gap[id(worst)] <= 1.0:
            return poses, pruned, kept, loop_edges
        at = loop_edges.index(worst)
        loop_edges[at] = replace(worst, trusted=False, reason="disagrees with the other loops")
