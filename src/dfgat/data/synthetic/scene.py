"""A procedural outdoor scene for the simulated LiDAR: terrain, streets, buildings, cars, vegetation.

Everything is built as triangle soups with NumPy (about 0.3M triangles for a 300 m square, 0.5M for
400 m; a quarter of a second to build), grouped by material so that the ray caster can look up an
albedo per geometry. The layout, seeded by one integer:

- a gently rolling terrain (a sum of long-wavelength sinusoids, so heights and slopes are analytic);
- a slightly rotated, jittered grid of streets, some of them curved, a few segments removed so that
  blocks merge and T-junctions appear; each street has a width, raised sidewalks with a 0.15 m curb
  and optional parking lanes;
- buildings along the sidewalks (rectangles, L-shapes, U-shapes, courtyards) with pilasters, floor
  bands, balconies, parapets and roof boxes; walls and fences in the gaps;
- parked cars along the curbs, street lamps, signs, bollards, street trees, trees and bushes in yards.

Coordinates: x east, y north, z up, metres; the square [-extent/2, extent/2]^2 holds the detail and the
terrain reaches `TERRAIN_MARGIN_M` beyond it.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import binary_dilation
from scipy.spatial import cKDTree
from scipy.special import j0

from dfgat.data.synthetic.meshes import (
    CORNER_SIGNS,
    POLYLINE_STEP_M,
    MaterialMesh,
    MeshBuilder,
    cylinder_mesh,
    extend_polyline,
    grid_mesh,
    left_normals,
    lumpy_blob_mesh,
    polyline_arc_length,
    polyline_tangents,
    prism_mesh,
    resample_polyline,
    sub_polyline,
    sweep_profile,
)

TERRAIN_MARGIN_M = 40.0
TERRAIN_GRID_STEP_M = 2.0
ROAD_SURFACE_LIFT_M = 0.02  # the road ribbon floats this far above the terrain mesh it covers
CURB_HEIGHT_M = 0.15
OCCUPANCY_CELL_M = 1.0


@dataclass(frozen=True)
class Terrain:
    """z(x, y) = sum_k amplitude_k sin(wave_vector_k . (x, y) + phase_k)."""

    wave_vectors: np.ndarray  # (K, 2), radians per metre
    amplitudes: np.ndarray  # (K,)
    phases: np.ndarray  # (K,)

    def height_at(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        """x, y: (...) -> z: (...)."""
        x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
        angle = x[..., None] * self.wave_vectors[:, 0] + y[..., None] * self.wave_vectors[:, 1] + self.phases
        return np.sin(angle) @ self.amplitudes

    def gradient_at(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        """x, y: (...) -> (dz/dx, dz/dy): (..., 2)."""
        x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
        angle = x[..., None] * self.wave_vectors[:, 0] + y[..., None] * self.wave_vectors[:, 1] + self.phases
        return (np.cos(angle) * self.amplitudes) @ self.wave_vectors


@dataclass(frozen=True)
class RoadEdge:
    """One street segment between two junctions, as its centreline polyline (P, 2) from start to end."""

    start: int
    end: int
    polyline: np.ndarray
    width: float
    sidewalk_width: float
    parking_left: bool  # a parking lane along the left curb (seen driving from start to end)
    parking_right: bool

    @property
    def length(self) -> float:
        return float(np.linalg.norm(np.diff(self.polyline, axis=0), axis=1).sum())


@dataclass(frozen=True)
class RoadGraph:
    nodes: np.ndarray  # (K, 2) junction positions
    edges: tuple[RoadEdge, ...]

    def incident_edges(self, node: int) -> list[int]:
        return [index for index, edge in enumerate(self.edges) if node in (edge.start, edge.end)]


@dataclass(frozen=True)
class Scene:
    seed: int
    extent_m: float
    meshes: tuple[MaterialMesh, ...]  # one per material present
    terrain: Terrain
    roads: RoadGraph  # streets, or the corridors of an indoor storey (dfgat.data.synthetic.indoor)
    layout: str = "street"
    speed_scale: float = 1.0  # the drive's cruise speeds are scaled by this (indoor: walking pace)

    def height_at(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        """Terrain (and road) height, without curbs: x, y: (...) -> z: (...)."""
        return self.terrain.height_at(x, y)

    @property
    def num_triangles(self) -> int:
        return sum(len(mesh.triangles) for mesh in self.meshes)


# --------------------------------------------------------------------------------------------------
# Scene assembly
# --------------------------------------------------------------------------------------------------


class Occupancy:
    """A 1 m grid over the detail square: what is taken, and how far each cell is from the street
    space (road plus sidewalks), negative inside it."""

    def __init__(self, extent_m: float, roads: RoadGraph) -> None:
        self.half = extent_m / 2.0
        self.cells = int(np.ceil(extent_m / OCCUPANCY_CELL_M))
        self.taken = np.zeros((self.cells, self.cells), dtype=bool)
        centers = (np.arange(self.cells) + 0.5) * OCCUPANCY_CELL_M - self.half
        grid_x, grid_y = np.meshgrid(centers, centers, indexing="ij")
        samples, reach = [], []
        for edge in roads.edges:
            dense = resample_polyline(edge.polyline, 0.5)
            samples.append(dense)
            reach.append(np.full(len(dense), 0.5 * edge.width + edge.sidewalk_width))
        tree = cKDTree(np.concatenate(samples))
        reach_all = np.concatenate(reach)
        distance, index = tree.query(np.stack([grid_x.ravel(), grid_y.ravel()], axis=1), k=6)
        self.clearance = (distance - reach_all[index]).min(axis=1).reshape(self.cells, self.cells)

    def rectangle_cells(
        self, center: np.ndarray, half_sizes: tuple[float, float], yaw: float
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """Cells whose centres lie in an oriented rectangle, or None when it leaves the grid."""
        direction = np.array([np.cos(yaw), np.sin(yaw)])
        normal = np.array([-direction[1], direction[0]])
        corners = center + np.array(
            [[sx * half_sizes[0], sy * half_sizes[1]] for sx, sy in CORNER_SIGNS]
        ) @ np.stack([direction, normal])
        low = np.floor((corners.min(axis=0) + self.half) / OCCUPANCY_CELL_M).astype(int)
        high = np.floor((corners.max(axis=0) + self.half) / OCCUPANCY_CELL_M).astype(int)
        if low.min() < 0 or high.max() >= self.cells:
            return None
        ix, iy = np.meshgrid(np.arange(low[0], high[0] + 1), np.arange(low[1], high[1] + 1), indexing="ij")
        points = (
            np.stack([ix.ravel(), iy.ravel()], axis=1) * OCCUPANCY_CELL_M + 0.5 * OCCUPANCY_CELL_M - self.half
        )
        relative = points - center
        inside = (np.abs(relative @ direction) <= half_sizes[0]) & (
            np.abs(relative @ normal) <= half_sizes[1]
        )
        return ix.ravel()[inside], iy.ravel()[inside]

    def is_free(self, cells: tuple[np.ndarray, np.ndarray] | None, clearance: float) -> bool:
        if cells is None or len(cells[0]) == 0:
            return False
        return bool(not self.taken[cells].any() and (self.clearance[cells] > clearance).all())

    def take(self, cells: tuple[np.ndarray, np.ndarray] | None) -> None:
        if cells is not None:
            self.taken[cells] = True

    def point_cells(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """points (N, 2) -> their cells, or None when any lies outside the grid."""
        index = np.floor((points + self.half) / OCCUPANCY_CELL_M).astype(int)
        if index.min() < 0 or index.max() >= self.cells:
            return None
        return index[:, 0], index[:, 1]


def make_terrain(rng: np.random.Generator, relief_m: float) -> Terrain:
    """Five long waves (150-450 m) scaled so that the root-mean-square height change between two
    points 100 m apart is `relief_m`."""
    waves = 5
    wavelengths = rng.uniform(150.0, 450.0, size=waves)
    headings = rng.uniform(0.0, np.pi, size=waves)
    wave_numbers = 2.0 * np.pi / wavelengths
    wave_vectors = wave_numbers[:, None] * np.stack([np.cos(headings), np.sin(headings)], axis=1)
    weights = rng.uniform(0.5, 1.0, size=waves)
    # For a wave of amplitude a, the mean squared change over a random 100 m step is 2 a^2 (1 - J0(100 k)).
    mean_square_change = (2.0 * weights**2 * (1.0 - j0(100.0 * wave_numbers))).sum()
    amplitudes = weights * relief_m / np.sqrt(mean_square_change)
    return Terrain(
        wave_vectors=wave_vectors, amplitudes=amplitudes, phases=rng.uniform(0.0, 2.0 * np.pi, size=waves)
    )


def _street_positions(rng: np.random.Generator, half: float, block_size_m: Sequence[float]) -> np.ndarray:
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
        positions = _street_positions(rng, half, block_size_m)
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
        if not _graph_is_sound([c[:2] for c, keep in zip(candidates, kept) if keep], len(nodes)):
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


def _graph_is_sound(edges: list[tuple[int, int]], node_count: int) -> bool:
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


def _junction_reach(roads: RoadGraph, node: int) -> float:
    """Radius around a junction kept free of parked cars and street furniture (turning vehicles pass)."""
    return (
        max(0.5 * roads.edges[e].width + roads.edges[e].sidewalk_width for e in roads.incident_edges(node))
        + 4.0
    )


def _add_streets(builder: MeshBuilder, terrain: Terrain, roads: RoadGraph, rng: np.random.Generator) -> None:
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


def _add_terrain(builder: MeshBuilder, terrain: Terrain, extent_m: float) -> None:
    half = extent_m / 2.0 + TERRAIN_MARGIN_M
    ticks = np.linspace(-half, half, int(round(2.0 * half / TERRAIN_GRID_STEP_M)) + 1)
    grid_x, grid_y = np.meshgrid(ticks, ticks, indexing="ij")
    lattice = np.stack([grid_x, grid_y, terrain.height_at(grid_x, grid_y)], axis=2)
    builder.add("soil", grid_mesh(lattice))


@dataclass
class _Frontage:
    """A place along one side of a street: `side` +1 left, -1 right of the edge's direction."""

    edge: RoadEdge
    side: float
    start: float  # usable arc-length range, clear of the junctions
    end: float
    arc: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.arc = polyline_arc_length(self.edge.polyline)

    def frame(self, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """-> centreline point (2,), unit tangent (2,), unit normal pointing to this side (2,)."""
        polyline = self.edge.polyline
        point = np.array([np.interp(s, self.arc, polyline[:, 0]), np.interp(s, self.arc, polyline[:, 1])])
        segment = int(np.clip(np.searchsorted(self.arc, s) - 1, 0, len(polyline) - 2))
        tangent = polyline[segment + 1] - polyline[segment]
        tangent /= np.linalg.norm(tangent)
        return point, tangent, self.side * np.array([-tangent[1], tangent[0]])

    def sidewalk_point(
        self, s: float, offset: float, terrain: Terrain
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A point on the sidewalk top `offset` metres from the centreline -> (x, y, z), tangent, normal."""
        point, tangent, away = self.frame(s)
        xy = point + away * offset
        ground = float(terrain.height_at(xy[0], xy[1])) + ROAD_SURFACE_LIFT_M + CURB_HEIGHT_M
        return np.array([*xy, ground]), tangent, away


def _frontages(roads: RoadGraph) -> list[_Frontage]:
    result = []
    for edge in roads.edges:
        start, end = _junction_reach(roads, edge.start), edge.length - _junction_reach(roads, edge.end)
        if end - start > 4.0:
            result += [_Frontage(edge, 1.0, start, end), _Frontage(edge, -1.0, start, end)]
    return result


def _building_parts(
    rng: np.random.Generator, width: float, depth: float
) -> list[tuple[float, float, float, float]]:
    """Footprint rectangles (x0, x1, y0, y1) in the plot frame: x along the street, y away from it."""
    shape = rng.choice(["rectangle", "l_shape", "u_shape", "courtyard"], p=[0.45, 0.25, 0.15, 0.15])
    if shape == "rectangle" or width < 14.0 or depth < 14.0:
        return [(0.0, width, 0.0, depth)]
    front = depth * rng.uniform(0.35, 0.55)
    wing = width * rng.uniform(0.3, 0.5)
    if shape == "l_shape":
        x0 = 0.0 if rng.random() < 0.5 else width - wing
        return [(0.0, width, 0.0, front), (x0, x0 + wing, front, depth)]
    if shape == "u_shape":
        wing = min(wing, 0.4 * width)
        return [(0.0, width, 0.0, front), (0.0, wing, front, depth), (width - wing, width, front, depth)]
    ring = min(width, depth) * rng.uniform(0.25, 0.33)
    return [
        (0.0, width, 0.0, ring),
        (0.0, width, depth - ring, depth),
        (0.0, ring, ring, depth - ring),
        (width - ring, width, ring, depth - ring),
    ]


def _add_building(
    builder: MeshBuilder,
    terrain: Terrain,
    rng: np.random.Generator,
    origin: np.ndarray,
    tangent: np.ndarray,
    away: np.ndarray,
    parts: list[tuple[float, float, float, float]],
    height: float,
) -> None:
    """One building: main blocks plus facade relief, all as boxes turned to the street direction."""
    yaw = float(np.arctan2(tangent[1], tangent[0]))
    wall_material = rng.choice(["brick", "concrete", "glass"], p=[0.45, 0.35, 0.2])
    trim_material = "concrete" if wall_material != "concrete" else "brick"
    floor_height = rng.uniform(2.9, 3.6)
    has_pilasters, has_bands, has_balconies = rng.random(3) < [0.6, 0.6, 0.35]
    if not (has_pilasters or has_bands or has_balconies):
        has_pilasters = True
    pilaster_spacing, pilaster_depth = rng.uniform(3.0, 6.0), rng.uniform(0.2, 0.45)

    def world(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return origin + np.asarray(x)[..., None] * tangent + np.asarray(y)[..., None] * away

    for part_index, (x0, x1, y0, y1) in enumerate(parts):
        part_height = height if part_index == 0 else height * rng.uniform(0.6, 1.0)
        corners = world(np.array([x0, x1, x1, x0]), np.array([y0, y0, y1, y1]))
        corner_heights = terrain.height_at(corners[:, 0], corners[:, 1])
        floor_z, base_z = corner_heights.max(), corner_heights.min() - 0.5  # sunk so no gap shows on a slope
        top_z = floor_z + part_height
        center_xy = world(0.5 * (x0 + x1), 0.5 * (y0 + y1))
        length, width = x1 - x0, y1 - y0
        builder.add_boxes(
            wall_material,
            np.array([[*center_xy, 0.5 * (base_z + top_z)]]),
            np.array([[length, width, top_z - base_z]]),
            yaw,
        )
        # Facades as (start corner, direction along, outward normal, length) in the plot frame.
        facades = [
            (np.array([x0, y0]), np.array([1.0, 0.0]), np.array([0.0, -1.0]), length),
            (np.array([x1, y1]), np.array([-1.0, 0.0]), np.array([0.0, 1.0]), length),
            (np.array([x1, y0]), np.array([0.0, 1.0]), np.array([1.0, 0.0]), width),
            (np.array([x0, y1]), np.array([0.0, -1.0]), np.array([-1.0, 0.0]), width),
        ]
        floors = max(int((top_z - floor_z) / floor_height), 1)
        for facade_index, (corner, along, outward, facade_length) in enumerate(facades):
            along_world = along[0] * tangent + along[1] * away
            facade_yaw = float(np.arctan2(along_world[1], along_world[0]))
            if has_pilasters:
                count = max(int(facade_length / pilaster_spacing), 1)
                positions = (np.arange(count + 1) / count) * facade_length
                local = corner + positions[:, None] * along + (0.5 * pilaster_depth - 0.05) * outward
                centers_xy = world(local[:, 0], local[:, 1])
                centers = np.concatenate(
                    [centers_xy, np.full((len(local), 1), 0.5 * (base_z + top_z))], axis=1
                )
                builder.add_boxes(
                    trim_material, centers, np.array([0.5, pilaster_depth, top_z - base_z]), facade_yaw
                )
            if has_bands:
                band_z = floor_z + floor_height * np.arange(1, floors)
                if len(band_z):
                    local = corner + 0.5 * facade_length * along + 0.1 * outward
                    center_xy = world(local[0], local[1])
                    centers = np.concatenate([np.tile(center_xy, (len(band_z), 1)), band_z[:, None]], axis=1)
                    builder.add_boxes(
                        trim_material, centers, np.array([facade_length + 0.4, 0.3, 0.25]), facade_yaw
                    )
            if has_balconies and facade_index == 0 and floors > 1 and facade_length > 6.0:
                # Slabs with a railing on each upper floor, on the street-facing facade.
                slots = np.arange(2.5, facade_length - 2.0, rng.uniform(5.0, 8.0))
                depth = rng.uniform(1.0, 1.5)
                for level in range(1, floors):
                    slab_z = floor_z + level * floor_height
                    local = corner + slots[:, None] * along + 0.5 * depth * outward
                    slab_xy = world(local[:, 0], local[:, 1])
                    builder.add_boxes(
                        "concrete",
                        np.concatenate([slab_xy, np.full((len(slots), 1), slab_z)], axis=1),
                        np.array([3.0, depth, 0.2]),
                        facade_yaw,
                    )
                    rail_local = corner + slots[:, None] * along + (depth - 0.03) * outward
                    rail_xy = world(rail_local[:, 0], rail_local[:, 1])
                    builder.add_boxes(
                        "metal",
                        np.concatenate([rail_xy, np.full((len(slots), 1), slab_z + 0.55)], axis=1),
                        np.array([3.0, 0.06, 0.9]),
                        facade_yaw,
                    )
        if rng.random() < 0.7:  # roof parapet
            parapet_height = rng.uniform(0.5, 1.2)
            for corner, along, outward, facade_length in facades:
                local = corner + 0.5 * facade_length * along - 0.125 * outward
                center_xy = world(local[0], local[1])
                along_world = along[0] * tangent + along[1] * away
                builder.add_boxes(
                    trim_material,
                    np.array([[*center_xy, top_z + 0.5 * parapet_height]]),
                    np.array([facade_length, 0.25, parapet_height]),
                    float(np.arctan2(along_world[1], along_world[0])),
                )
        roof_boxes = rng.integers(0, 3)
        if roof_boxes and length > 6.0 and width > 6.0:
            local_x = rng.uniform(x0 + 2.0, x1 - 2.0, roof_boxes)
            local_y = rng.uniform(y0 + 2.0, y1 - 2.0, roof_boxes)
            sizes = np.stack(
                [
                    rng.uniform(1.5, 4.0, roof_boxes),
                    rng.uniform(1.5, 4.0, roof_boxes),
                    rng.uniform(1.0, 3.0, roof_boxes),
                ],
                axis=1,
            )
            centers_xy = world(local_x, local_y)
            builder.add_boxes(
                "metal",
                np.concatenate([centers_xy, (top_z + 0.5 * sizes[:, 2])[:, None]], axis=1),
                sizes,
                yaw,
            )


def _add_buildings(
    builder: MeshBuilder,
    terrain: Terrain,
    occupancy: Occupancy,
    frontages: list[_Frontage],
    rng: np.random.Generator,
    building_height_m: Sequence[float],
) -> None:
    """Walk along each frontage placing plots: gap, building, gap, ... where the ground is free."""
    low, high = building_height_m
    for frontage in frontages:
        edge = frontage.edge
        s = frontage.start - 10.0 + rng.uniform(0.0, 4.0)  # buildings may start before the corner zone
        while s < frontage.end + 5.0:
            if rng.random() < 0.15:
                s += rng.uniform(10.0, 25.0)  # an open lot: walls, fences, trees go there
                continue
            width, depth = rng.uniform(8.0, 30.0), rng.uniform(10.0, 24.0)
            setback = rng.uniform(0.5, 5.0)
            # Mostly low-rise, a few towers.
            height = low + (high - low) * rng.random() ** 2.0
            placed = False
            for shrink in (1.0, 0.6):
                plot_width, plot_depth = width * shrink, depth * shrink
                point, tangent, away = frontage.frame(min(max(s, 0.0), edge.length))
                origin = point + away * (0.5 * edge.width + edge.sidewalk_width + setback)
                parts = _building_parts(rng, plot_width, plot_depth)
                yaw = float(np.arctan2(tangent[1], tangent[0]))
                part_cells = [
                    occupancy.rectangle_cells(
                        origin + 0.5 * (x0 + x1) * tangent + 0.5 * (y0 + y1) * away,
                        (0.5 * (x1 - x0) + 0.3, 0.5 * (y1 - y0) + 0.3),
                        yaw,
                    )
                    for x0, x1, y0, y1 in parts
                ]
                if all(occupancy.is_free(cells, clearance=0.0) for cells in part_cells):
                    _add_building(builder, terrain, rng, origin, tangent, away, parts, height)
                    for cells in part_cells:
                        occupancy.take(cells)
                    s += plot_width + rng.uniform(0.0, 6.0)
                    placed = True
                    break
            if not placed:
                s += 3.0


def _add_cars(
    builder: MeshBuilder,
    terrain: Terrain,
    frontages: list[_Frontage],
    rng: np.random.Generator,
    probability: float,
) -> None:
    """Parked cars in the parking lanes: body, tapered cabin with glass, four wheels. A few sizes."""
    # (length, width, body height, cabin height) for compact, sedan, SUV, van.
    kinds = np.array(
        [[3.8, 1.70, 0.75, 0.65], [4.6, 1.80, 0.75, 0.70], [4.7, 1.90, 0.95, 0.80], [5.2, 1.95, 1.15, 0.95]]
    )
    bodies, body_sizes, cabins, cabin_bottom, cabin_top, cabin_heights, yaws = [], [], [], [], [], [], []
    wheel_starts, wheel_ends, wheel_radii = [], [], []
    for frontage in frontages:
        edge = frontage.edge
        parking = edge.parking_left if frontage.side > 0 else edge.parking_right
        if not parking:
            continue
        s = frontage.start + rng.uniform(0.0, 3.0)
        while s < frontage.end - 6.0:
            kind = kinds[rng.choice(len(kinds), p=[0.3, 0.4, 0.2, 0.1])]
            length, width, body_height, cabin_height = kind * rng.uniform(0.97, 1.03, 4)
            s_center = s + 0.5 * length
            if rng.random() < probability:
                point, tangent, away = frontage.frame(s_center)
                center = point + away * (0.5 * edge.width - 1.1 + rng.uniform(-0.1, 0.1))
                yaw = float(np.arctan2(tangent[1], tangent[0])) + rng.normal(0.0, 0.02)
                if frontage.side > 0:  # parked facing the traffic of that side
                    yaw += np.pi
                ground = float(terrain.height_at(center[0], center[1])) + ROAD_SURFACE_LIFT_M
                clearance = 0.3
                heading = np.array([np.cos(yaw), np.sin(yaw)])
                lateral = np.array([-heading[1], heading[0]])
                bodies.append([*center, ground + clearance])
                body_sizes.append([length, width, body_height])
                cabins.append([*(center - 0.05 * length * heading), ground + clearance + body_height])
                cabin_bottom.append([0.55 * length, 0.92 * width])
                cabin_top.append([0.38 * length, 0.80 * width])
                cabin_heights.append(cabin_height)
                yaws.append(yaw)
                radius = 0.32 + 0.05 * (body_height - 0.75)
                for along in (0.33 * length, -0.33 * length):
                    for across in (0.5 * width - 0.15, -0.5 * width + 0.15):
                        hub = center + along * heading + across * lateral
                        wheel_starts.append([*(hub - 0.12 * lateral), ground + radius])
                        wheel_ends.append([*(hub + 0.12 * lateral), ground + radius])
                        wheel_radii.append(radius)
            s += length + rng.uniform(0.8, 2.5)
    if not bodies:
        return
    yaws_array = np.array(yaws)
    builder.add(
        "metal",
        prism_mesh(
            np.array(bodies),
            np.array(body_sizes)[:, :2],
            np.array(body_sizes)[:, :2],
            np.array(body_sizes)[:, 2],
            yaws_array,
        ),
    )
    builder.add(
        "glass",
        prism_mesh(
            np.array(cabins), np.array(cabin_bottom), np.array(cabin_top), np.array(cabin_heights), yaws_array
        ),
    )
    radii = np.array(wheel_radii)
    builder.add(
        "rubber", cylinder_mesh(np.array(wheel_starts), np.array(wheel_ends), radii, radii, segments=12)
    )


def _add_street_furniture(
    builder: MeshBuilder,
    terrain: Terrain,
    frontages: list[_Frontage],
    rng: np.random.Generator,
    street_tree_probability: float,
) -> list[np.ndarray]:
    """Lamps, signs, bollards and street trees on the sidewalks. Returns the tree bases (x, y, z)."""
    pole_starts, pole_ends, pole_radii = [], [], []
    tree_bases = []
    for frontage in frontages:
        edge = frontage.edge
        curb_offset = 0.5 * edge.width
        taken: list[float] = []
        if rng.random() < 0.7:  # street lamps: pole, arm over the road, lamp head
            height = rng.uniform(6.0, 9.0)
            for s in np.arange(
                frontage.start + rng.uniform(0.0, 10.0), frontage.end, rng.uniform(22.0, 35.0)
            ):
                foot, tangent, away = frontage.sidewalk_point(s, curb_offset + 0.5, terrain)
                pole_starts.append(foot)
                pole_ends.append(foot + [0.0, 0.0, height])
                pole_radii.append(0.09)
                arm_center = foot[:2] - away * 0.9
                arm_yaw = float(np.arctan2(away[1], away[0]))
                builder.add_boxes(
                    "metal",
                    np.array([[*arm_center, foot[2] + height - 0.1]]),
                    np.array([1.9, 0.1, 0.1]),
                    arm_yaw,
                )
                head_center = foot[:2] - away * 1.8
                builder.add_boxes(
                    "metal",
                    np.array([[*head_center, foot[2] + height - 0.25]]),
                    np.array([0.7, 0.35, 0.2]),
                    arm_yaw,
                )
                taken.append(s)
        for s in rng.uniform(frontage.start, frontage.end, rng.integers(0, 3)):  # signs facing the traffic
            if any(abs(s - other) < 3.0 for other in taken):
                continue
            foot, tangent, away = frontage.sidewalk_point(s, curb_offset + 0.35, terrain)
            height = rng.uniform(2.2, 2.8)
            pole_starts.append(foot)
            pole_ends.append(foot + [0.0, 0.0, height])
            pole_radii.append(0.04)
            plate = rng.uniform(0.6, 0.9)
            plate_yaw = float(np.arctan2(away[1], away[0]))  # plate spans across, faces along the street
            builder.add_boxes(
                "sign",
                np.array([[*foot[:2], foot[2] + height - 0.5 * plate]]),
                np.array([plate, 0.04, plate]),
                plate_yaw,
            )
            taken.append(s)
        if rng.random() < 0.2:  # a row of bollards
            start = rng.uniform(frontage.start, max(frontage.start, frontage.end - 12.0))
            for s in np.arange(start, min(start + 12.0, frontage.end), 1.5):
                foot, _, _ = frontage.sidewalk_point(s, curb_offset + 0.3, terrain)
                pole_starts.append(foot)
                pole_ends.append(foot + [0.0, 0.0, 0.9])
                pole_radii.append(0.1)
            taken += list(np.arange(start, start + 12.0, 1.0))
        if edge.sidewalk_width >= 2.0 and rng.random() < street_tree_probability:
            for s in np.arange(frontage.start + rng.uniform(0.0, 5.0), frontage.end, rng.uniform(8.0, 14.0)):
                if any(abs(s - other) < 2.5 for other in taken):
                    continue
                foot, _, _ = frontage.sidewalk_point(s, curb_offset + edge.sidewalk_width - 0.8, terrain)
                tree_bases.append(foot)
    if pole_starts:
        radii = np.array(pole_radii)
        builder.add(
            "metal", cylinder_mesh(np.array(pole_starts), np.array(pole_ends), radii, radii * 0.8, segments=8)
        )
    return tree_bases


def _add_walls_and_fences(
    builder: MeshBuilder,
    terrain: Terrain,
    occupancy: Occupancy,
    frontages: list[_Frontage],
    rng: np.random.Generator,
) -> None:
    """Along the back of the sidewalk where no building stands: a wall or a fence (posts and rails)."""
    post_starts, post_ends = [], []
    for frontage in frontages:
        edge = frontage.edge
        offset = 0.5 * edge.width + edge.sidewalk_width + 0.4
        samples = np.arange(frontage.start, frontage.end, 1.0)
        if len(samples) < 5:
            continue
        polyline = frontage.edge.polyline
        arc = frontage.arc
        points = np.stack(
            [np.interp(samples, arc, polyline[:, 0]), np.interp(samples, arc, polyline[:, 1])], axis=1
        )
        normals = frontage.side * left_normals(polyline_tangents(points))
        line = points + offset * normals
        cells = occupancy.point_cells(line)
        if cells is None:
            continue
        free = ~occupancy.taken[cells] & (occupancy.clearance[cells] > 0.0)
        # Runs of free samples at least 4 m long.
        change = np.diff(np.concatenate([[0], free.astype(int), [0]]))
        for run_start, run_end in zip(np.flatnonzero(change == 1), np.flatnonzero(change == -1)):
            if run_end - run_start < 5 or rng.random() > 0.6:
                continue
            path = line[run_start:run_end]
            if rng.random() < 0.5:
                thickness, height = rng.uniform(0.2, 0.3), rng.uniform(0.8, 2.2)
                profile = np.array([-0.5 * thickness, -0.5 * thickness, 0.5 * thickness, 0.5 * thickness])
                heights = np.array([-0.2, height, height, -0.2])
                builder.add(
                    str(rng.choice(["brick", "concrete"])), sweep_profile(terrain, path, profile, heights)
                )
            else:
                height = rng.uniform(1.1, 1.8)
                posts = resample_polyline(path, rng.uniform(2.0, 2.8))
                post_z = terrain.height_at(posts[:, 0], posts[:, 1])
                post_starts += list(np.concatenate([posts, (post_z - 0.1)[:, None]], axis=1))
                post_ends += list(np.concatenate([posts, (post_z + height)[:, None]], axis=1))
                for rail_height in (0.3, height - 0.1):
                    rail = np.array([-0.02, -0.02, 0.02, 0.02])
                    heights = np.array(
                        [rail_height - 0.04, rail_height + 0.04, rail_height + 0.04, rail_height - 0.04]
                    )
                    builder.add("metal", sweep_profile(terrain, path, rail, heights))
            occupancy.take((cells[0][run_start:run_end], cells[1][run_start:run_end]))
    if post_starts:
        radii = np.full(len(post_starts), 0.04)
        builder.add(
            "metal", cylinder_mesh(np.array(post_starts), np.array(post_ends), radii, radii, segments=6)
        )


def _add_trees(builder: MeshBuilder, rng: np.random.Generator, bases: np.ndarray) -> None:
    """Trees at bases (T, 3): tapered trunk, crown of 3-6 lumpy lobes."""
    if len(bases) == 0:
        return
    count = len(bases)
    trunk_height = rng.uniform(2.8, 5.0, count)
    crown_radius = rng.uniform(1.6, 3.2, count)
    trunk_radius = rng.uniform(0.12, 0.25, count)
    tops = bases + np.stack([rng.normal(0.0, 0.1, count), rng.normal(0.0, 0.1, count), trunk_height], axis=1)
    trunk_ends = tops.copy()
    trunk_ends[:, 2] += 0.5 * crown_radius  # the trunk reaches into the crown
    builder.add(
        "bark",
        cylinder_mesh(bases - [0.0, 0.0, 0.2], trunk_ends, trunk_radius, 0.6 * trunk_radius, segments=8),
    )
    lobes = rng.integers(3, 7, count)
    owner = np.repeat(np.arange(count), lobes)
    # Lobes around a point one radius above the trunk top, biased upward so the crown clears the trunk.
    scatter = rng.normal(size=(len(owner), 3)) * [0.45, 0.45, 0.35]
    centers = tops[owner] + (scatter + [0.0, 0.0, 0.9]) * crown_radius[owner, None]
    radii = crown_radius[owner, None] * rng.uniform(0.55, 0.85, (len(owner), 1)) * [1.0, 1.0, 0.85]
    builder.add("vegetation", lumpy_blob_mesh(centers, radii, rng, subdivisions=2, lumpiness=0.3))


def yard_points(
    occupancy: Occupancy,
    rng: np.random.Generator,
    density_per_ha: float,
    max_clearance: float,
    keep_free: float,
) -> np.ndarray:
    """Random free ground near the streets (where the sensor can see it), at least `keep_free` metres
    from the street space and from anything already placed -> (N, 2)."""
    area_ha = (2.0 * occupancy.half) ** 2 / 1e4
    candidates = rng.uniform(-occupancy.half, occupancy.half, size=(int(density_per_ha * area_ha * 3.0), 2))
    cells = occupancy.point_cells(candidates)
    if cells is None:
        return np.zeros((0, 2))
    radius = int(np.ceil(keep_free / OCCUPANCY_CELL_M))
    near_taken = binary_dilation(
        occupancy.taken, structure=np.ones((2 * radius + 1, 2 * radius + 1), dtype=bool)
    )
    clearance = occupancy.clearance[cells]
    good = (~near_taken[cells]) & (clearance > keep_free) & (clearance < max_clearance)
    # Candidates were oversampled threefold so that the density is about right after the rejection.
    chosen = candidates[good][: int(density_per_ha * area_ha)]
    chosen_cells = occupancy.point_cells(chosen)
    if chosen_cells is not None:
        occupancy.take(chosen_cells)
    return chosen


def build_scene(
    seed: int,
    extent_m: float = 300.0,
    *,
    block_size_m: Sequence[float] = (55.0, 110.0),
    road_width_m: Sequence[float] = (7.0, 12.0),
    sidewalk_width_m: Sequence[float] = (1.5, 3.5),
    terrain_relief_m: Sequence[float] = (0.5, 1.5),
    building_height_m: Sequence[float] = (4.0, 30.0),
    curved_street_probability: float = 0.35,
    removed_street_probability: float = 0.12,
    parked_car_probability: float = 0.55,
    street_tree_probability: float = 0.5,
    yard_tree_density_per_ha: float = 6.0,
    bush_density_per_ha: float = 12.0,
    speed_scale: float = 1.0,
) -> Scene:
    """A procedural outdoor scene, the same for the same arguments.

    extent_m: side of the square that holds streets and objects (the terrain reaches 40 m beyond).
    A 300 m square with the defaults holds 0.25-0.4M triangles, a 400 m one about 0.5M.
    speed_scale: the drive's cruise speeds scaled (Scene.speed_scale): below 1 a slow drive, e.g. a
    robot or a cyclist in town.
    """
    rng = np.random.default_rng(seed)
    terrain = make_terrain(rng, rng.uniform(*terrain_relief_m))
    roads = make_road_graph(
        rng,
        extent_m,
        block_size_m,
        road_width_m,
        sidewalk_width_m,
        curved_street_probability,
        removed_street_probability,
    )
    builder = MeshBuilder()
    _add_terrain(builder, terrain, extent_m)
    _add_streets(builder, terrain, roads, rng)
    occupancy = Occupancy(extent_m, roads)
    frontages = _frontages(roads)
    _add_buildings(builder, terrain, occupancy, frontages, rng, building_height_m)
    _add_walls_and_fences(builder, terrain, occupancy, frontages, rng)
    _add_cars(builder, terrain, frontages, rng, parked_car_probability)
    street_trees = _add_street_furniture(builder, terrain, frontages, rng, street_tree_probability)
    yard_trees = yard_points(occupancy, rng, yard_tree_density_per_ha, max_clearance=30.0, keep_free=2.0)
    yard_tree_bases = np.concatenate(
        [yard_trees, terrain.height_at(yard_trees[:, 0], yard_trees[:, 1])[:, None]], axis=1
    )
    _add_trees(builder, rng, np.concatenate([np.array(street_trees).reshape(-1, 3), yard_tree_bases]))
    bushes = yard_points(occupancy, rng, bush_density_per_ha, max_clearance=20.0, keep_free=0.8)
    if len(bushes):
        radius = rng.uniform(0.5, 1.4, len(bushes))
        ground = terrain.height_at(bushes[:, 0], bushes[:, 1])
        centers = np.concatenate([bushes, (ground + 0.4 * radius)[:, None]], axis=1)
        radii = radius[:, None] * np.stack(
            [rng.uniform(0.8, 1.6, len(bushes)), np.ones(len(bushes)), rng.uniform(0.6, 0.9, len(bushes))],
            axis=1,
        )
        builder.add("vegetation", lumpy_blob_mesh(centers, radii, rng, subdivisions=1, lumpiness=0.35))
    return Scene(
        seed=seed,
        extent_m=float(extent_m),
        meshes=builder.meshes(),
        terrain=terrain,
        roads=roads,
        speed_scale=float(speed_scale),
    )
