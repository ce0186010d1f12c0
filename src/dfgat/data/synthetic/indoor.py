"""A procedural indoor scene: one storey of corridors and halls under a ceiling, with rooms behind.

Real indoor scans (a 90-degree-field-of-view sensor carried through halls, e.g. the shared
`balm_os0_indoor` drive) look nothing like a street: a ceiling in every scan, walls 1-5 m away on
both sides, doorways, pillars and furniture, no vegetation, a flat floor. The street scenes teach a
backbone none of that, so the generator builds such storeys too (`layout: indoor`).

The floor plan reuses the street generator's grid (`scene.make_road_graph`) with corridor widths and
block sizes of a building: corridors are the streets, the blocks between them are rooms seen through
doorways. Everything stands on a flat floor at z = 0, so the drive's poses stay exact; the sensor
moves at walking pace (`Scene.speed_scale`).

    corridor walls with doorway gaps, pilasters and a few glass fronts;
    a ceiling with cross beams and light boxes, at 2.8-7 m (one height per scene);
    pillar rows in wide halls, cabinets and benches along the walls, furniture and shelf rows in rooms.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from dfgat.data.synthetic.meshes import (
    MeshBuilder,
    cylinder_mesh,
    grid_mesh,
    left_normals,
    polyline_arc_length,
    polyline_tangents,
    sweep_profile,
)
from dfgat.data.synthetic.scene import (
    Occupancy,
    RoadGraph,
    Scene,
    Terrain,
    end_clearances,
    make_road_graph,
    yard_points,
)

INDOOR_SPEED_SCALE = 0.2  # street cruise speeds (8-20 m/s) scaled to a walking or robot pace
FLOOR_MARGIN_M = 6.0
WALL_THICKNESS_M = 0.2


def flat_terrain() -> Terrain:
    """z = 0 everywhere (one wave of zero amplitude)."""
    return Terrain(wave_vectors=np.zeros((1, 2)), amplitudes=np.zeros(1), phases=np.zeros(1))


def _plane(half: float, height: float, step: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """A horizontal square [-half, half]^2 at `height` -> vertices, triangles."""
    ticks = np.linspace(-half, half, int(round(2.0 * half / step)) + 1)
    grid_x, grid_y = np.meshgrid(ticks, ticks, indexing="ij")
    return grid_mesh(np.stack([grid_x, grid_y, np.full_like(grid_x, height)], axis=2))


def _wall_runs(
    length: float, rng: np.random.Generator, doorway_probability: float
) -> list[tuple[float, float]]:
    """Arc ranges of wall along a side of `length` m, separated by doorways of 0.9-2.5 m."""
    runs, position = [], 0.0
    while position < length:
        run = rng.uniform(3.0, 12.0)
        end = min(position + run, length)
        runs.append((position, end))
        position = end + (rng.uniform(0.9, 2.5) if rng.random() < doorway_probability else 0.0)
    return runs


def _side_line(polyline: np.ndarray, arc: np.ndarray, start: float, end: float, offset: float) -> np.ndarray:
    """Points every 0.5 m from arc `start` to `end` along the polyline, `offset` m to its left -> (P, 2)."""
    samples = np.append(np.arange(start, end, 0.5), end)
    points = np.stack(
        [np.interp(samples, arc, polyline[:, 0]), np.interp(samples, arc, polyline[:, 1])], axis=1
    )
    return points + offset * left_normals(polyline_tangents(points))


def _add_corridors(
    builder: MeshBuilder,
    terrain: Terrain,
    roads: RoadGraph,
    ceiling: float,
    rng: np.random.Generator,
    doorway_probability: float,
) -> None:
    """Walls with doorways and pilasters on both sides of every corridor; cross beams and lights under
    the ceiling; pillar rows in wide halls; cabinets and benches against the walls."""
    profile = np.array([-0.5, -0.5, 0.5, 0.5]) * WALL_THICKNESS_M
    heights = np.array([-0.05, ceiling + 0.05, ceiling + 0.05, -0.05])
    beam_depth = rng.uniform(0.3, 0.8)
    beam_spacing = rng.uniform(3.0, 7.0)
    for edge in roads.edges:
        reach_start, reach_end = end_clearances(roads, edge)
        arc = polyline_arc_length(edge.polyline)
        start, end = reach_start, arc[-1] - reach_end
        if end - start < 1.0:
            continue
        half = 0.5 * edge.width
        for side in (-1.0, 1.0):
            material = str(rng.choice(["concrete", "brick", "glass", "metal"], p=[0.55, 0.25, 0.12, 0.08]))
            for run_start, run_end in _wall_runs(end - start, rng, doorway_probability):
                if run_end - run_start < 0.5:
                    continue
                line = _side_line(edge.polyline, arc, start + run_start, start + run_end, side * (half + 0.1))
                builder.add(material, sweep_profile(terrain, line, profile, heights))
            # pilasters: a shallow box on the wall every few metres
            if rng.random() < 0.6:
                spacing = rng.uniform(3.0, 8.0)
                where = _side_line(edge.polyline, arc, start + 0.5, end - 0.5, side * (half - 0.05))[
                    :: max(int(spacing / 0.5), 1)
                ]
                if len(where):
                    yaw = _yaw_at(edge.polyline, arc, start, end, len(where))
                    sizes = np.tile([0.4, 0.3, ceiling], (len(where), 1))
                    centers = np.concatenate([where, np.full((len(where), 1), 0.5 * ceiling)], axis=1)
                    builder.add_boxes("concrete", centers, sizes, yaw)
            # cabinets and benches along wider corridors (the drive keeps a metre clear)
            if edge.width >= 5.0 and end - start > 3.0:
                count = int(rng.poisson((end - start) / 8.0))
                spots = np.sort(rng.uniform(start + 1.0, end - 1.0, count)) if count else np.zeros(0)
                for spot in spots:
                    depth, length, height = (
                        rng.uniform(0.35, 0.6),
                        rng.uniform(0.6, 2.5),
                        rng.uniform(0.4, 2.0),
                    )
                    point = _side_line(edge.polyline, arc, spot, spot + 0.01, side * (half - 0.5 * depth))[0]
                    yaw = _yaw_at(edge.polyline, arc, spot, spot + 0.01, 1)
                    builder.add_boxes(
                        str(rng.choice(["metal", "concrete", "brick"])),
                        np.array([[point[0], point[1], 0.5 * height]]),
                        np.array([[length, depth, height]]),
                        yaw,
                    )
        # cross beams and light boxes under the ceiling
        stations = np.arange(start + 0.5 * beam_spacing, end, beam_spacing)
        if len(stations):
            centre = _side_line(edge.polyline, arc, 0.0, arc[-1], 0.0)
            centre_arc = polyline_arc_length(centre)
            points = np.stack(
                [
                    np.interp(stations, centre_arc, centre[:, 0]),
                    np.interp(stations, centre_arc, centre[:, 1]),
                ],
                axis=1,
            )
            yaw = _yaw_at(edge.polyline, arc, stations[0], stations[-1] + 0.01, len(stations))
            beams = np.concatenate([points, np.full((len(points), 1), ceiling - 0.5 * beam_depth)], axis=1)
            builder.add_boxes("concrete", beams, np.array([0.3, edge.width + 0.2, beam_depth]), yaw)
            lights = np.concatenate([points, np.full((len(points), 1), ceiling - beam_depth - 0.05)], axis=1)
            lights[:, :2] += 0.5 * beam_spacing * np.stack([np.cos(yaw), np.sin(yaw)], axis=1)
            builder.add_boxes("sign", lights, np.array([1.2, 0.3, 0.08]), yaw)
        # pillar rows a metre inside both walls of the widest halls
        if edge.width >= 8.0 and end - start > 6.0:
            spacing = rng.uniform(4.0, 9.0)
            bases = []
            for side in (-1.0, 1.0):
                bases.append(
                    _side_line(edge.polyline, arc, start + 2.0, end - 2.0, side * (half - 1.0))[
                        :: int(spacing / 0.5)
                    ]
                )
            bases_xy = np.concatenate(bases)
            radius = np.full(len(bases_xy), rng.uniform(0.2, 0.35))
            starts = np.concatenate([bases_xy, np.full((len(bases_xy), 1), -0.05)], axis=1)
            ends = np.concatenate([bases_xy, np.full((len(bases_xy), 1), ceiling + 0.05)], axis=1)
            builder.add("concrete", cylinder_mesh(starts, ends, radius, radius, segments=10))


def _yaw_at(polyline: np.ndarray, arc: np.ndarray, start: float, end: float, count: int) -> np.ndarray:
    """Headings (count,) of the polyline at `count` stations spread over [start, end]."""
    stations = np.linspace(start, end, max(count, 1))
    tangents = polyline_tangents(polyline)
    angle = np.unwrap(np.arctan2(tangents[:, 1], tangents[:, 0]))
    return np.interp(stations, arc, angle)[:count]


def _add_rooms(
    builder: MeshBuilder, occupancy: Occupancy, ceiling: float, rng: np.random.Generator, density: float
) -> None:
    """Furniture seen through the doorways: tables, boxes, and tall shelf rows that split a room."""
    spots = yard_points(occupancy, rng, density, max_clearance=15.0, keep_free=0.8)
    if len(spots) == 0:
        return
    count = len(spots)
    shelf = rng.random(count) < 0.3
    length = np.where(shelf, rng.uniform(2.0, 6.0, count), rng.uniform(0.5, 2.0, count))
    width = np.where(shelf, rng.uniform(0.4, 0.7, count), rng.uniform(0.5, 1.5, count))
    height = np.where(shelf, rng.uniform(1.8, min(2.6, ceiling - 0.2), count), rng.uniform(0.4, 1.2, count))
    centers = np.concatenate([spots, (0.5 * height)[:, None]], axis=1)
    yaws = rng.choice([0.0, 0.5 * np.pi], count) + rng.normal(0.0, 0.05, count)
    builder.add_boxes("metal", centers[shelf], np.stack([length, width, height], axis=1)[shelf], yaws[shelf])
    builder.add_boxes(
        "concrete", centers[~shelf], np.stack([length, width, height], axis=1)[~shelf], yaws[~shelf]
    )


def build_indoor_scene(
    seed: int,
    extent_m: float = 120.0,
    *,
    block_size_m: Sequence[float] = (12.0, 32.0),
    corridor_width_m: Sequence[float] = (2.8, 11.0),
    ceiling_height_m: Sequence[float] = (2.8, 7.0),
    curved_corridor_probability: float = 0.1,
    removed_corridor_probability: float = 0.2,
    doorway_probability: float = 0.3,
    furniture_density_per_ha: float = 300.0,
) -> Scene:
    """One storey, the same for the same arguments; a 120 m square holds about 0.1M triangles.

    extent_m: side of the square that holds the corridors (the floor and ceiling reach 6 m beyond).
    """
    rng = np.random.default_rng(seed)
    ceiling = float(rng.uniform(*ceiling_height_m))
    roads = make_road_graph(
        rng,
        extent_m,
        block_size_m,
        corridor_width_m,
        (0.0, 0.0),
        curved_corridor_probability,
        removed_corridor_probability,
    )
    terrain = flat_terrain()
    builder = MeshBuilder()
    half = extent_m / 2.0 + FLOOR_MARGIN_M
    builder.add("concrete", _plane(half, 0.0))
    builder.add("concrete", _plane(half, ceiling))
    _add_corridors(builder, terrain, roads, ceiling, rng, doorway_probability)
    _add_rooms(builder, Occupancy(extent_m, roads), ceiling, rng, furniture_density_per_ha)
    return Scene(
        seed=seed,
        extent_m=float(extent_m),
        meshes=builder.meshes(),
        terrain=terrain,
        roads=roads,
        layout="indoor",
        speed_scale=INDOOR_SPEED_SCALE,
    )
