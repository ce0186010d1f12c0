"""Loop closures of a drive posed by registration: where the drive comes back to a place it has
been, the scan there is registered to the earlier one by DFGAT's global registration (any heading:
a street driven back is seen the other way round), and the edges that are trusted join the pose
graph, which spreads the drift of the chain along the loop.

    candidates  for every `spacing`-th scan i that is also `spacing_m` metres of travel on from the
                last candidate, the nearest earlier scan j within `radius_m` of it by the chained
                poses, once the drive has travelled at least `min_travel_m` from j to i (a revisit,
                not the scan before it); spaced by metres (`spacing: 1, spacing_m: 18`; 0, off, by
                default), keyframes 20 m apart get a candidate each and keyframes 4 m apart one
                every 4th or so
    verified    DFGAT's pose of i into j, then ICP (the drive edges' own rule: its trust rule and
                ICP fitness), and the chain's disagreement with it no more than the drift the chain
                can have gathered over the travel between them (`max_drift_share` of it, plus
                `max_drift_m`); a scan of another place that happens to match is refused there
    kept        the verified edges the pose graph keeps: its line process prunes, and while a kept
                loop edge is further than `max_residual_m` / `_deg` from the settled poses, the
                worst one is dropped and the graph settled again
    rounds      the candidates are searched again in the poses the verified loops settled: a long
                drive's chain drifts further than `radius_m` from the places it comes back to, and
                each closed loop brings the next stretch of the revisit within reach (`max_rounds`)

Loop edges are journalled with the drive's other edges, so a killed run registers none twice.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from dfgat.geometry.se3 import invert

if TYPE_CHECKING:
    from dfgat.pipelines.drive_odometry import Edge


@dataclass(frozen=True)
class LoopSettings:
    """enabled: look for loops at all (`dfgat-register --drive --no-loops` switches it off);
    radius_m, min_travel_m, spacing, spacing_m: the candidates (module docstring); max_drift_share,
    max_drift_m: how far a verified loop edge may be from the chained poses (metres, over the
    travel between its scans); max_drift_deg_per_100m: the same in degrees; max_residual_m / _deg:
    how far a loop edge the pose graph kept may be from the settled poses (the worst one beyond is
    dropped and the graph settled again); max_rounds: how many times the candidates are searched
    again in the settled poses (module docstring; 1: in the chained poses alone)."""

    enabled: bool = True
    radius_m: float = 10.0
    min_travel_m: float = 40.0
    spacing: int = 5
    spacing_m: float = 0.0
    max_drift_share: float = 0.05
    max_drift_m: float = 2.0
    max_drift_deg_per_100m: float = 5.0
    max_residual_m: float = 0.5
    max_residual_deg: float = 2.0
    max_rounds: int = 10

    def __post_init__(self) -> None:
        for name in (
            "radius_m",
            "min_travel_m",
            "spacing_m",
            "max_drift_share",
            "max_drift_m",
            "max_drift_deg_per_100m",
            "max_residual_m",
            "max_residual_deg",
        ):
            value = float(getattr(self, name))
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"{name}={getattr(self, name)}: expected a finite value >= 0")
        if int(self.spacing) != self.spacing or self.spacing < 1:
            raise ValueError(f"spacing={self.spacing}: expected a whole number >= 1")
        if int(self.max_rounds) != self.max_rounds or self.max_rounds < 1:
            raise ValueError(f"max_rounds={self.max_rounds}: expected a whole number >= 1")


def travelled(poses: np.ndarray) -> np.ndarray:
    """(S, 4, 4) poses -> (S,) metres travelled from the first scan to each."""
    steps = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


def revisit_candidates(poses: np.ndarray, settings: LoopSettings) -> list[tuple[int, int]]:
    """(source i, target j) pairs, j < i: for each `spacing`-th scan `spacing_m` on from the last
    candidate, the nearest earlier scan within `radius_m` that the drive left at least
    `min_travel_m` before (module docstring)."""
    if not settings.enabled or len(poses) < 2:
        return []
    positions, distance = poses[:, :3, 3], travelled(poses)
    found: list[tuple[int, int]] = []
    last = None
    for i in range(1, len(poses)):
        if last is not None and (
            i - last < settings.spacing or distance[i] - distance[last] < settings.spacing_m
        ):
            continue
        earlier = np.flatnonzero(distance[:i] <= distance[i] - settings.min_travel_m)
        if len(earlier) == 0:
            continue
        gaps = np.linalg.norm(positions[earlier] - positions[i], axis=1)
        nearest = int(np.argmin(gaps))
        if gaps[nearest] <= settings.radius_m:
            found.append((i, int(earlier[nearest])))
            last = i
    return found


def within_drift(
    transformation: np.ndarray, poses: np.ndarray, source: int, target: int, settings: LoopSettings
) -> bool:
    """Whether a loop edge T_target_source is as close to the chained poses as the chain's drift
    over the travel between the two scans allows (else it joins two places that are not one)."""
    from dfgat.geometry.se3 import pose_difference

    metres, degrees = pose_difference(transformation, invert(poses[target]) @ poses[source])
    distance = travelled(poses)
    travel = float(distance[source] - distance[target])
    return (
        metres <= settings.max_drift_m + settings.max_drift_share * travel
        and degrees <= settings.max_drift_deg_per_100m * max(travel, 100.0) / 100.0
    )


def search_loops(
    chained: np.ndarray,
    register: Callable[[list[tuple[int, int]]], list[Edge]],
    settle: Callable[[list[Edge]], tuple[np.ndarray, list[Edge]]],
    settings: LoopSettings,
) -> tuple[list[Edge], int, int]:
    """The loop edges of a drive in rounds (module docstring): the candidates in the poses so far
    (the `chained` ones first), registered by `register` (pairs -> edges), verified against the
    drift, then `settle` (the loop edges so far -> the settled poses, the loop edges as the pose
    graph judged them) gives the poses of the next round; until a round finds no candidate it has
    not tried or verifies none, or after `max_rounds`. -> (every loop edge, the candidates tried,
    those verified)."""
    poses, loop_edges, tried, verified = chained, [], {}, 0
    for _ in range(settings.max_rounds):
        distance = travelled(poses)
        fresh = [
            (i, j)
            for i, j in revisit_candidates(poses, settings)
            if not _tried(tried, i, j, settings, distance)
        ]
        if not fresh:
            break
        verified_before = verified
        for edge in register(fresh):
            tried.setdefault(edge.source, []).append(edge)
            if edge.trusted and not within_drift(
                edge.transformation, poses, edge.source, edge.target, settings
            ):
                edge = replace(edge, trusted=False, reason="beyond the drift")
                tried[edge.source][-1] = edge
            verified += edge.trusted
            loop_edges.append(edge)
        if verified == verified_before:
            break
        poses, loop_edges = settle(loop_edges)
    return loop_edges, sum(len(edges) for edges in tried.values()), verified


def _tried(
    tried: dict[int, list[Edge]], source: int, target: int, settings: LoopSettings, distance: np.ndarray
) -> bool:
    """Whether scan `source` has a verified loop edge, or was tried with a target within `spacing`
    scans or `spacing_m` metres of travel (`distance`) of `target` (the same place: a candidate is
    tried again only where the settled poses moved it to another one)."""
    return any(
        e.trusted
        or abs(e.target - target) < settings.spacing
        or abs(distance[e.target] - distance[target]) < settings.spacing_m
        for e in tried.get(source, [])
    )
