"""The streets of a procedural scene: the jittered grid of the road graph (curves, removed segments,
T-junctions), the road ribbons with curbs and sidewalks, and the terrain mesh under them."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence

import numpy as np

from dfgat.data.synthetic.layout import (
    CURB_HEIGHT_M,
    ROAD_SURFACE_LIFT_M,
    TERRAIN_GRID_STEP_M,
    TERRAIN_MARGIN_M,
    RoadEdge,
    RoadGraph,
    Terrain,
)
from dfgat.data.synthetic.meshes import (
    POLYLINE_STEP_M,
    MeshBuilder,
    extend_polyline,
    grid_mesh,
    resample_polyline,
    sub_polyline,
    sweep_profile,
)


def street_positions(rng: np.random.Generator, half: float, block_size_m: Sequence[float]) -> np.ndarray:
    """Positions of parallel streets across [-half, half], blocks of random size, both ends on the border."""
    low, high = block_size_m
    blocks = max(int(round(2.0 * half / (0.5 * (low + high)))), 1)
    sizes = rng.uniform(low, high, size=blocks)
    sizes *= 2.0 * half / sizes.sum()
    return np.concatenate([[-half], -half + np.cumsum(sizes)])


def make_road_graph(
    rng: np.random.Generator,
    extent_m: float,
    block_size_m: Sequence[float],
    road_width_m: Sequence[float],
    sidewalk_width_m: Sequence[float],
    curved_street_probability: float,
    removed_street_probability: float,
) -> RoadGraph:
    """A rotated grid of streets; family "a" runs along local v, family "b" along local u."""
    rotation = rng.uniform(-np.radians(12.0), np.radians(12.0))
    inset = min(40.0, 0.12 * extent_m)
    # Shrink the grid so that, rotated, it still fits inside the detail square.
    half = (extent_m / 2.0 - inset) / (abs(np.cos(rotation)) + abs(np.sin(rotation)))
    families = []
    for _ in range(2):
        positions = street_positions(rng, half, block_size_m)
        min_gap = np.diff(positions).min()
        curved = rng.random(len(positions)) < curved_street_probability
        curved[[0, -1]] = False  # the border streets stay straight so the grid stays closed
        families.append(
            {
                "position": positions,
                "amplitude": np.where(
                    curved, rng.uniform(0.05, 0.15, len(positions)) * min(min_gap, 80.0), 0.0
                ),
                "wavelength": rng.uniform(250.0, 500.0, len(positions)),
                "phase": rng.uniform(0.0, 2.0 * np.pi, len(positions)),
                "width": rng.uniform(*road_width_m, len(positions)),
                "sidewalk": rng.uniform(*sidewalk_width_m, len(positions)),
            }
        )
    line_a, line_b = families

    def offset(family: dict, index: int, along: np.ndarray | float) -> np.ndarray | float:
        """Cross-street coordinate of street `index` at a coordinate along it."""
        return family["position"][index] + family["amplitude"][index] * np.sin(
            2.0 * np.pi * np.asarray(along) / family["wavelength"][index] + family["phase"][index]
        )

    count_a, count_b = len(line_a["position"]), len(line_b["position"])
    # Junction (i, j) of street a_i (u = f_i(v)) and street b_j (v = g_j(u)): a contraction, as the
    # curves are gentle, so fixed-point iteration converges.
    junctions = np.zeros((count_a, count_b, 2))
    for i in range(count_a):
        for j in range(count_b):
            u, v = line_a["position"][i], line_b["position"][j]
            for _ in range(40):
                u = offset(line_a, i, v)
                v = offset(line_b, j, u)
            junctions[i, j] = (u, v)
    cos_r, sin_r = np.cos(rotation), np.sin(rotation)
    to_world = np.array([[cos_r, -sin_r], [sin_r, cos_r]])
    node_index = np.arange(count_a * count_b).reshape(count_a, count_b)
    nodes = junctions.reshape(-1, 2) @ to_world.T

    def street_segment(
        family: dict, index: int, along_start: float, along_end: float, is_a: bool
    ) -> np.ndarray:
        along = np.linspace(along_start, along_end, max(int(abs(along_end - along_start) / 0.5), 2) + 1)
        across = offset(family, index, along)
        local = np.stack([across, along], axis=1) if is_a else np.stack([along, across], axis=1)
        return resample_polyline(local @ to_world.T, POLYLINE_STEP_M)

    candidates: list[tuple[int, int, np.ndarray, float, float, bool]] = []
    for i in range(count_a):
        for j in range(count_b - 1):
            polyline = street_segment(line_a, i, junctions[i, j, 1], junctions[i, j + 1, 1], True)
            border = i in (0, count_a - 1)
            candidates.append(
                (
                    node_index[i, j],
                    node_index[i, j + 1],
                    polyline,
                    line_a["width"][i],
                    line_a["sidewalk"][i],
                    border,
                )
            )
    for j in range(count_b):
        for i in range(count_a - 1):
            polyline = street_segment(line_b, j, junctions[i, j, 0], junctions[i + 1, j, 0], False)
            border = j in (0, count_b - 1)
            candidates.append(
                (
                    node_index[i, j],
                    node_index[i + 1, j],
                    polyline,
                    line_b["width"][j],
                    line_b["sidewalk"][j],
                    border,
                )
            )

    kept = np.ones(len(candidates), dtype=bool)
    for index in rng.permutation(len(candidates)):
        if candidates[index][5] or rng.random() >= removed_street_probability:
            continue
        kept[index] = False
        if not graph_is_sound([c[:2] for c, keep in zip(candidates, kept) if keep], len(nodes)):
            kept[index] = True

    edges = []
    for (start, end, polyline, width, sidewalk, _), keep in zip(candidates, kept):
        if not keep:
            continue
        # Parking needs room for a moving lane beside it (the ego vehicle drives there).
        parking = (width >= 9.0) & (rng.random(2) < 0.7)
        edges.append(
            RoadEdge(
                start=int(start),
                end=int(end),
                polyline=polyline,
                width=float(width),
                sidewalk_width=float(sidewalk),
                parking_left=bool(parking[0]),
                parking_right=bool(parking[1]),
            )
        )
    return RoadGraph(nodes=nodes, edges=tuple(edges))


def graph_is_sound(edges: list[tuple[int, int]], node_count: int) -> bool:
    """Every node keeps two streets (no dead ends, so a drive never needs a U-turn) and all connect."""
    neighbours: dict[int, list[int]] = defaultdict(list)
    for start, end in edges:
        neighbours[start].append(end)
        neighbours[end].append(start)
    if len(neighbours) != node_count or min(len(n) for n in neighbours.values()) < 2:
        return False
    seen, stack = {0}, [0]
    while stack:
        for other in neighbours[stack.pop()]:
            if other not in seen:
                seen.add(other)
                stack.append(other)
    return len(seen) == node_count


def end_clearances(roads: RoadGraph, edge: RoadEdge) -> tuple[float, float]:
    """How far the cross streets reach into this edge at its start and end junctions (their half width),
    counting only streets that actually cross rather than continue it."""
    result = []
    for node, outward in (
        (edge.start, edge.polyline[0] - edge.polyline[1]),
        (edge.end, edge.polyline[-1] - edge.polyline[-2]),
    ):
        outward = outward / np.linalg.norm(outward)
        reach = 0.0
        for other_index in roads.incident_edges(node):
            other = roads.edges[other_index]
            if other is edge:
                continue
            leaving = (
                other.polyline[1] - other.polyline[0]
                if other.start == node
                else other.polyline[-2] - other.polyline[-1]
            )
            leaving = leaving / np.linalg.norm(leaving)
            if abs(float(leaving @ outward)) < 0.8:
                reach = max(reach, 0.5 * other.width)
        result.append(reach)
    return result[0], result[1]


def junction_reach(roads: RoadGraph, node: int) -> float:
    """Radius around a junction kept free of parked cars and street furniture (turning vehicles pass)."""
    return (
        max(0.5 * roads.edges[e].width + roads.edges[e].sidewalk_width for e in roads.incident_edges(node))
        + 4.0
    )


def add_streets(builder: MeshBuilder, terrain: Terrain, roads: RoadGraph, rng: np.random.Generator) -> None:
    """Road ribbons (prolonged through the junctions), lane markings, curbs with raised sidewalks."""
    for edge in roads.edges:
        reach_start, reach_end = end_clearances(roads, edge)
        half = 0.5 * edge.width
        ribbon = resample_polyline(extend_polyline(edge.polyline, reach_start, reach_end), POLYLINE_STEP_M)
        builder.add(
            "asphalt",
            sweep_profile(terrain, ribbon, np.array([-half, 0.0, half]), np.full(3, ROAD_SURFACE_LIFT_M)),
        )
        length = edge.length
        inner_start, inner_end = reach_start + 1.0, length - reach_end - 1.0
        if inner_end - inner_start < 4.0:
            continue
        marking_lift = np.full(2, ROAD_SURFACE_LIFT_M + 0.005)
        if rng.random() < 0.8:  # dashed centre line: 3 m dashes, 6 m gaps
            for dash_start in np.arange(inner_start, inner_end - 3.0, 9.0):
                dash = sub_polyline(edge.polyline, dash_start, dash_start + 3.0, step=1.5)
                builder.add("road_paint", sweep_profile(terrain, dash, np.array([-0.07, 0.07]), marking_lift))
        if rng.random() < 0.5:  # solid edge lines
            line = sub_polyline(edge.polyline, inner_start, inner_end)
            for side in (-1.0, 1.0):
                middle = side * (half - 0.35)
                builder.add(
                    "road_paint",
                    sweep_profile(terrain, line, np.array([middle - 0.07, middle + 0.07]), marking_lift),
                )
        # Sidewalks: a curb face at the road edge, a raised top, a back face down to the ground.
        walk = sub_polyline(edge.polyline, reach_start, length - reach_end)
        for side in (-1.0, 1.0):
            edge_offset, back_offset = side * half, side * (half + edge.sidewalk_width)
            offsets = np.array([edge_offset, edge_offset, back_offset, back_offset])
            heights = np.array(
                [
                    ROAD_SURFACE_LIFT_M - 0.05,
                    ROAD_SURFACE_LIFT_M + CURB_HEIGHT_M,
                    ROAD_SURFACE_LIFT_M + CURB_HEIGHT_M,
                    -0.1,
                ]
            )
            builder.add("concrete", sweep_profile(terrain, walk, offsets, heights))


def add_terrain(builder: MeshBuilder, terrain: Terrain, extent_m: float) -> None:
    half = extent_m / 2.0 + TERRAIN_MARGIN_M
    ticks = np.linspace(-half, half, int(round(2.0 * half / TERRAIN_GRID_STEP_M)) + 1)
    grid_x, grid_y = np.meshgrid(ticks, ticks, indexing="ij")
    lattice = np.stack([grid_x, grid_y, terrain.height_at(grid_x, grid_y)], axis=2)
    builder.add("soil", grid_mesh(lattice))
