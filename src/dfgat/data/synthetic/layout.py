"""The parts of a procedural outdoor scene and the grid that keeps its objects apart: the terrain,
the road graph, the scene itself, and the occupancy of its ground (dfgat.data.synthetic.scene
builds them)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import binary_dilation
from scipy.spatial import cKDTree
from scipy.special import j0

from dfgat.data.synthetic.meshes import (
    CORNER_SIGNS,
    MaterialMesh,
    resample_polyline,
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
        if len(index) == 0:  # nothing to place (a density of 0: a street without trees or bushes)
            return index[:, 0], index[:, 1]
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
