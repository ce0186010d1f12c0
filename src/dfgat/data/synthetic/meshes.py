"""Triangle soups for the procedural scenes (street and indoor layouts): materials with their albedo,
batched mesh primitives, polylines and swept profiles, and the builder that groups everything by
material for the ray caster. Plain NumPy; nothing here knows about a particular layout."""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from functools import lru_cache
from typing import Protocol

import numpy as np

POLYLINE_STEP_M = 2.0


class HeightField(Protocol):
    """Anything with a ground height: z(x, y) for (...) arrays."""

    def height_at(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray: ...


@dataclass(frozen=True)
class Material:
    name: str
    albedo: float  # diffuse reflectance at normal incidence, in [0, 1]


MATERIALS: tuple[Material, ...] = (
    Material("asphalt", 0.12),
    Material("concrete", 0.35),
    Material("brick", 0.28),
    Material("glass", 0.07),
    Material("metal", 0.45),  # poles, fences, car paint
    Material("vegetation", 0.32),
    Material("bark", 0.20),
    Material("soil", 0.24),  # grass and bare ground
    Material("sign", 0.90),  # retro-reflective paint: the brightest returns in a real scan
    Material("road_paint", 0.55),
    Material("rubber", 0.05),
)
MATERIAL_ID: dict[str, int] = {material.name: index for index, material in enumerate(MATERIALS)}


@dataclass(frozen=True)
class MaterialMesh:
    """All triangles of one material: vertices (V, 3) float32, triangles (T, 3) int32."""

    material: int
    vertices: np.ndarray
    triangles: np.ndarray


# --------------------------------------------------------------------------------------------------
# Mesh primitives, batched: each takes B objects and returns one (vertices, triangles) soup.
# --------------------------------------------------------------------------------------------------

PRISM_FACES = np.array(
    [[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7]]
    + [[k, (k + 1) % 4, (k + 1) % 4 + 4] for k in range(4)]
    + [[k, (k + 1) % 4 + 4, k + 4] for k in range(4)]
)
CORNER_SIGNS = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])


def prism_mesh(
    bottom_centers: np.ndarray,
    bottom_sizes: np.ndarray,
    top_sizes: np.ndarray,
    heights: np.ndarray,
    yaws: np.ndarray,
    top_shifts: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Rectangular frusta standing on z: bottom_centers (B, 3), bottom_sizes / top_sizes (B, 2)
    (length along the yaw direction, width across), heights (B,), yaws (B,), top_shifts (B,) along
    the yaw direction -> vertices (8B, 3), triangles (12B, 3)."""
    count = len(bottom_centers)
    if top_shifts is None:
        top_shifts = np.zeros(count)
    local = np.empty((count, 8, 3))
    local[:, :4, :2] = CORNER_SIGNS[None] * (0.5 * bottom_sizes)[:, None, :]
    local[:, 4:, :2] = CORNER_SIGNS[None] * (0.5 * top_sizes)[:, None, :]
    local[:, 4:, 0] += top_shifts[:, None]
    local[:, :4, 2] = 0.0
    local[:, 4:, 2] = heights[:, None]
    cos_yaw, sin_yaw = np.cos(yaws)[:, None], np.sin(yaws)[:, None]
    vertices = np.empty_like(local)
    vertices[..., 0] = cos_yaw * local[..., 0] - sin_yaw * local[..., 1]
    vertices[..., 1] = sin_yaw * local[..., 0] + cos_yaw * local[..., 1]
    vertices[..., 2] = local[..., 2]
    vertices += bottom_centers[:, None, :]
    triangles = PRISM_FACES[None] + 8 * np.arange(count)[:, None, None]
    return vertices.reshape(-1, 3), triangles.reshape(-1, 3)


def box_mesh(centers: np.ndarray, sizes: np.ndarray, yaws: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Boxes turned about z: centers (B, 3), sizes (B, 3), yaws (B,) -> vertices (8B, 3), triangles (12B, 3)."""
    bottoms = centers.copy()
    bottoms[:, 2] -= 0.5 * sizes[:, 2]
    return prism_mesh(bottoms, sizes[:, :2], sizes[:, :2], sizes[:, 2], yaws)


def cylinder_mesh(
    starts: np.ndarray, ends: np.ndarray, start_radii: np.ndarray, end_radii: np.ndarray, segments: int = 8
) -> tuple[np.ndarray, np.ndarray]:
    """Capped (possibly tapered) cylinders: starts, ends (B, 3), radii (B,) -> vertices (B(2S+2), 3),
    triangles (4BS, 3)."""
    count = len(starts)
    axis = ends - starts
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    # Any vector not parallel to the axis gives the ring's plane.
    helper = np.where(np.abs(axis[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    first = np.cross(axis, helper)
    first /= np.linalg.norm(first, axis=1, keepdims=True)
    second = np.cross(axis, first)
    angles = 2.0 * np.pi * np.arange(segments) / segments
    ring = (
        np.cos(angles)[None, :, None] * first[:, None, :] + np.sin(angles)[None, :, None] * second[:, None, :]
    )
    vertices = np.concatenate(
        [
            starts[:, None, :] + start_radii[:, None, None] * ring,
            ends[:, None, :] + end_radii[:, None, None] * ring,
            starts[:, None, :],
            ends[:, None, :],
        ],
        axis=1,
    )
    k = np.arange(segments)
    k_next = (k + 1) % segments
    start_center, end_center = 2 * segments, 2 * segments + 1
    faces = np.concatenate(
        [
            np.stack([k, k_next, k_next + segments], axis=1),
            np.stack([k, k_next + segments, k + segments], axis=1),
            np.stack([np.full(segments, start_center), k_next, k], axis=1),
            np.stack([np.full(segments, end_center), k + segments, k_next + segments], axis=1),
        ]
    )
    triangles = faces[None] + (2 * segments + 2) * np.arange(count)[:, None, None]
    return vertices.reshape(-1, 3), triangles.reshape(-1, 3)


@lru_cache(maxsize=4)
def unit_icosphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    """-> vertices (V, 3) on the unit sphere, triangles (T, 3); 2 subdivisions: 162 vertices, 320 faces."""
    golden = (1.0 + 5.0**0.5) / 2.0
    vertices = [
        [-1, golden, 0], [1, golden, 0], [-1, -golden, 0], [1, -golden, 0],
        [0, -1, golden], [0, 1, golden], [0, -1, -golden], [0, 1, -golden],
        [golden, 0, -1], [golden, 0, 1], [-golden, 0, -1], [-golden, 0, 1],
    ]  # fmt: skip
    faces = [
        [0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
        [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
        [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1],
    ]  # fmt: skip
    points = [np.array(vertex, dtype=np.float64) / np.linalg.norm(vertex) for vertex in vertices]
    for _ in range(subdivisions):
        midpoint_index: dict[tuple[int, int], int] = {}
        refined = []
        for face in faces:
            middles = []
            for a, b in ((face[0], face[1]), (face[1], face[2]), (face[2], face[0])):
                key = (min(a, b), max(a, b))
                if key not in midpoint_index:
                    middle = points[a] + points[b]
                    points.append(middle / np.linalg.norm(middle))
                    midpoint_index[key] = len(points) - 1
                middles.append(midpoint_index[key])
            ab, bc, ca = middles
            refined += [[face[0], ab, ca], [face[1], bc, ab], [face[2], ca, bc], [ab, bc, ca]]
        faces = refined
    result = np.array(points), np.array(faces)
    for array in result:
        array.setflags(write=False)
    return result


def lumpy_blob_mesh(
    centers: np.ndarray,
    radii: np.ndarray,
    rng: np.random.Generator,
    subdivisions: int = 2,
    lumpiness: float = 0.25,
) -> tuple[np.ndarray, np.ndarray]:
    """Icospheres displaced by smooth random noise (a tree crown's lobe, a bush):
    centers (B, 3), radii (B, 3) per-axis -> vertices (BV, 3), triangles (BT, 3)."""
    directions, faces = unit_icosphere(subdivisions)
    count, waves = len(centers), 4
    # Noise over the direction sphere: a few random plane waves, low frequency so the lobes stay smooth.
    wave_vectors = rng.normal(size=(count, waves, 3)) * 2.0
    phases = rng.uniform(0.0, 2.0 * np.pi, size=(count, waves))
    noise = np.sin(np.einsum("vd,bwd->bvw", directions, wave_vectors) + phases[:, None, :]).mean(axis=2)
    scale = 1.0 + lumpiness * noise
    vertices = centers[:, None, :] + directions[None] * radii[:, None, :] * scale[..., None]
    triangles = faces[None] + len(directions) * np.arange(count)[:, None, None]
    return vertices.reshape(-1, 3), triangles.reshape(-1, 3)


def grid_mesh(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A (P, K, 3) lattice of vertices (rows along a path, columns across) -> quads split in two:
    vertices (PK, 3), triangles (2(P-1)(K-1), 3)."""
    rows, columns = vertices.shape[:2]
    index = np.arange(rows * columns).reshape(rows, columns)
    a, b = index[:-1, :-1].ravel(), index[1:, :-1].ravel()
    c, d = index[1:, 1:].ravel(), index[:-1, 1:].ravel()
    triangles = np.concatenate([np.stack([a, b, c], axis=1), np.stack([a, c, d], axis=1)])
    return vertices.reshape(-1, 3), triangles


# --------------------------------------------------------------------------------------------------
# Polylines
# --------------------------------------------------------------------------------------------------


def polyline_arc_length(points: np.ndarray) -> np.ndarray:
    """points: (P, 2) -> cumulative arc length (P,)."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])


def resample_polyline(points: np.ndarray, step: float) -> np.ndarray:
    """points: (P, 2) -> (Q, 2), evenly spaced at about `step`, same end points."""
    arc = polyline_arc_length(points)
    count = max(int(np.ceil(arc[-1] / step)), 1) + 1
    targets = np.linspace(0.0, arc[-1], count)
    return np.stack([np.interp(targets, arc, points[:, 0]), np.interp(targets, arc, points[:, 1])], axis=1)


def polyline_tangents(points: np.ndarray) -> np.ndarray:
    """points: (P, 2) -> unit tangents (P, 2) (central differences)."""
    tangents = np.gradient(points, axis=0)
    return tangents / np.linalg.norm(tangents, axis=1, keepdims=True)


def left_normals(tangents: np.ndarray) -> np.ndarray:
    """tangents: (P, 2) -> left-pointing normals (P, 2)."""
    return np.stack([-tangents[:, 1], tangents[:, 0]], axis=1)


def sub_polyline(points: np.ndarray, start: float, end: float, step: float = POLYLINE_STEP_M) -> np.ndarray:
    """The part of a polyline (P, 2) between arc lengths start < end -> (Q, 2), resampled at `step`."""
    arc = polyline_arc_length(points)
    count = max(int(np.ceil((end - start) / step)), 1) + 1
    targets = np.linspace(start, end, count)
    return np.stack([np.interp(targets, arc, points[:, 0]), np.interp(targets, arc, points[:, 1])], axis=1)


def extend_polyline(points: np.ndarray, before: float, after: float) -> np.ndarray:
    """Prolong a polyline (P, 2) straight along its end tangents by `before` and `after` metres."""
    start_direction = points[0] - points[1]
    end_direction = points[-1] - points[-2]
    start_direction /= np.linalg.norm(start_direction)
    end_direction /= np.linalg.norm(end_direction)
    extended = [points]
    if before > 0.0:
        extended.insert(0, (points[0] + before * start_direction)[None])
    if after > 0.0:
        extended.append((points[-1] + after * end_direction)[None])
    return np.concatenate(extended)


def sweep_profile(
    terrain: HeightField, path: np.ndarray, offsets: np.ndarray, heights: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Sweep a cross-section along a ground path: path (P, 2), offsets (K,) to the left of the path,
    heights (K,) above the terrain -> vertices (PK, 3), triangles (2(P-1)(K-1), 3). Curbs, walls,
    road ribbons and lane markings are all sweeps."""
    normals = left_normals(polyline_tangents(path))
    xy = path[:, None, :] + offsets[None, :, None] * normals[:, None, :]
    z = terrain.height_at(xy[..., 0], xy[..., 1]) + heights[None, :]
    return grid_mesh(np.concatenate([xy, z[..., None]], axis=2))


# --------------------------------------------------------------------------------------------------
# Grouping by material
# --------------------------------------------------------------------------------------------------


class MeshBuilder:
    """Collects triangle soups and box specifications per material, then concatenates them once."""

    def __init__(self) -> None:
        self._soups: dict[int, list[tuple[np.ndarray, np.ndarray]]] = defaultdict(list)
        self._boxes: dict[int, list[np.ndarray]] = defaultdict(list)

    def add(self, material: str, mesh: tuple[np.ndarray, np.ndarray]) -> None:
        self._soups[MATERIAL_ID[material]].append(mesh)

    def add_boxes(self, material: str, centers: np.ndarray, sizes: np.ndarray, yaws: np.ndarray) -> None:
        """centers (B, 3), sizes (B, 3), yaws (B,) or a scalar."""
        centers = np.atleast_2d(centers)
        sizes = np.broadcast_to(np.atleast_2d(sizes), centers.shape)
        yaws = np.broadcast_to(np.asarray(yaws, dtype=np.float64), (len(centers),))
        self._boxes[MATERIAL_ID[material]].append(np.concatenate([centers, sizes, yaws[:, None]], axis=1))

    def meshes(self) -> tuple[MaterialMesh, ...]:
        for material, specs in self._boxes.items():
            stacked = np.concatenate(specs)
            self._soups[material].append(box_mesh(stacked[:, :3], stacked[:, 3:6], stacked[:, 6]))
        self._boxes.clear()
        result = []
        for material in sorted(self._soups):
            vertices, triangles, offset = [], [], 0
            for soup_vertices, soup_triangles in self._soups[material]:
                vertices.append(soup_vertices)
                triangles.append(soup_triangles + offset)
                offset += len(soup_vertices)
            result.append(
                MaterialMesh(
                    material=material,
                    vertices=np.concatenate(vertices).astype(np.float32),
                    triangles=np.concatenate(triangles).astype(np.int32),
                )
            )
        return tuple(result)
