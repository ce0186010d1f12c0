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
    pillar rows in wide halls, cabinets and benches along the walls, furniture and shelf rows in rooms;
    on request (`stairs_probability`), flights of stairs along a wall of halls 6 m wide or more.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from dfgat.data.synthetic.layout import Occupancy, RoadGraph, Scene, Terrain, yard_points
from dfgat.data.synthetic.meshes import (
    MeshBuilder,
    cylinder_mesh,
    grid_mesh,
    left_normals,
    polyline_arc_length,
    polyline_tangents,
    sweep_profile,
)
from dfgat.data.synthetic.streets import end_clearances, make_road_graph

INDOOR_SPEED_SCALE = 0.2  # street cruise speeds (8-20 m/s) scaled to a walking or robot pace
FLOOR_MARGIN_M = 6.0
WALL_THICKNESS_M = 0.2
# Stairs: a building's usual step (17 cm up, 28 cm deep), flights one storey high at most, only in halls
# wide enough that the walk passes half a metre clear of them
STEP_RISE_M = 0.17
STEP_RUN_M = 0.28
STOREY_HEIGHT_M = (2.8, 3.6)
STAIR_HALL_WIDTH_M = 6.0
# the stairs' own random stream (four seed words, never a storey seed's one), so the rest of a storey is
# the same with stairs as without
STAIRS_STREAM = (0, 2)


@dataclass(frozen=True)
class StairFlight:
    """A straight flight against one wall of a corridor, rising along the corridor's arc."""

    edge_index: int
    side: float  # -1 right, +1 left of the polyline
    start: float  # arc of the bottom step, m
    steps: int
    width: float  # across the corridor, m

    @property
    def end(self) -> float:
        """The arc of the top step's far edge and the landing beyond it (one step run plus a metre)."""
        return self.start + self.steps * STEP_RUN_M + 1.0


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
    flights: Sequence[StairFlight] = (),
) -> None:
    """Walls with doorways and pilasters on both sides of every corridor; cross beams and lights under
    the ceiling; pillar rows in wide halls; cabinets and benches against the walls, but none where a
    flight of stairs stands (drawn all the same, so the draws do not depend on the flights)."""
    profile = np.array([-0.5, -0.5, 0.5, 0.5]) * WALL_THICKNESS_M
    heights = np.array([-0.05, ceiling + 0.05, ceiling + 0.05, -0.05])
    beam_depth = rng.uniform(0.3, 0.8)
    beam_spacing = rng.uniform(3.0, 7.0)
    for edge_index, edge in enumerate(roads.edges):
        edge_flights = [flight for flight in flights if flight.edge_index == edge_index]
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
                    if _on_a_flight(edge_flights, side, spot, 0.5 * length):
                        rng.choice(["metal", "concrete", "brick"])  # the draw it would have made
                        continue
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
            bases, base_arcs = [], []
            for side in (-1.0, 1.0):
                bases.append(
                    _side_line(edge.polyline, arc, start + 2.0, end - 2.0, side * (half - 1.0))[
                        :: int(spacing / 0.5)
                    ]
                )
                arcs = np.append(np.arange(start + 2.0, end - 2.0, 0.5), end - 2.0)[:: int(spacing / 0.5)]
                base_arcs.append([not _on_a_flight(edge_flights, side, a, 0.5) for a in arcs])
            free = np.concatenate(base_arcs)
            bases_xy = np.concatenate(bases)[free]
            radius = np.full(len(bases_xy), rng.uniform(0.2, 0.35))
            starts = np.concatenate([bases_xy, np.full((len(bases_xy), 1), -0.05)], axis=1)
            ends = np.concatenate([bases_xy, np.full((len(bases_xy), 1), ceiling + 0.05)], axis=1)
            builder.add("concrete", cylinder_mesh(starts, ends, radius, radius, segments=10))


def _on_a_flight(flights: Sequence[StairFlight], side: float, arc: float, reach: float) -> bool:
    """Whether something at `arc` along a corridor's `side` wall, reaching `reach` m along it, would
    stand on one of its flights of stairs."""
    return any(flight.side == side and flight.start - reach < arc < flight.end + reach for flight in flights)


def plan_stair_flights(
    roads: RoadGraph, ceiling: float, rng: np.random.Generator, probability: float
) -> list[StairFlight]:
    """One flight against a random wall of each hall (STAIR_HALL_WIDTH_M wide or more) with
    `probability`, where the hall is long enough, a few metres from its junctions. Its width leaves the
    walk (the right half's middle, a quarter of the width from the centre) half a metre clear."""
    flights = []
    for edge_index, edge in enumerate(roads.edges):
        draws = rng.random(4)  # every hall draws the same, stairs or not
        if edge.width < STAIR_HALL_WIDTH_M or draws[0] >= probability:
            continue
        rise = min(ceiling, STOREY_HEIGHT_M[0] + draws[1] * np.ptp(STOREY_HEIGHT_M))
        steps = int(rise / STEP_RISE_M)
        reach_start, reach_end = end_clearances(roads, edge)
        first, last = reach_start + 3.0, edge.length - reach_end - 3.0
        length = steps * STEP_RUN_M + 1.0
        if last - first < length:
            continue
        flights.append(
            StairFlight(
                edge_index=edge_index,
                side=1.0 if draws[2] < 0.5 else -1.0,
                start=float(first + draws[3] * (last - first - length)),
                steps=steps,
                width=float(min(1.4, 0.25 * edge.width - 0.5)),
            )
        )
    return flights


def pose_facing_flight(roads: RoadGraph, flight: StairFlight, back_m: float, height_m: float) -> np.ndarray:
    """A sensor->scene pose (4, 4) `back_m` before a flight's bottom step, a metre clear of its open side,
    `height_m` above the floor and looking along the corridor up the flight (x forward, z up)."""
    edge = roads.edges[flight.edge_index]
    arc = polyline_arc_length(edge.polyline)
    station = flight.start - back_m
    here, ahead = (
        np.array([np.interp(a, arc, edge.polyline[:, 0]), np.interp(a, arc, edge.polyline[:, 1])])
        for a in (station, station + 0.5)
    )
    forward = (ahead - here) / np.linalg.norm(ahead - here)
    left = np.array([-forward[1], forward[0]])
    across = flight.side * (0.5 * edge.width - flight.width - 1.0)
    pose = np.eye(4)
    pose[:3, :3] = [[forward[0], -forward[1], 0.0], [forward[1], forward[0], 0.0], [0.0, 0.0, 1.0]]
    pose[:3, 3] = [*(here + across * left), height_m]
    return pose


def _add_stairs(builder: MeshBuilder, roads: RoadGraph, flights: Sequence[StairFlight]) -> None:
    """Each flight as solid steps against its wall (the step k box from the floor up to (k + 1) rises),
    a landing one metre long at the top, and balusters along the open side of every other step."""
    for flight in flights:
        edge = roads.edges[flight.edge_index]
        arc = polyline_arc_length(edge.polyline)
        half = 0.5 * edge.width
        stations = flight.start + (np.arange(flight.steps + 1) + 0.5) * STEP_RUN_M
        lengths = np.full(flight.steps + 1, STEP_RUN_M)
        stations[-1] = flight.start + flight.steps * STEP_RUN_M + 0.5  # the landing
        lengths[-1] = 1.0
        heights = STEP_RISE_M * np.minimum(np.arange(flight.steps + 1) + 1, flight.steps)
        middle = flight.side * (half - 0.5 * flight.width)
        where = np.stack([_side_line(edge.polyline, arc, a, a + 0.01, middle)[0] for a in stations])
        yaw = _yaw_at(edge.polyline, arc, stations[0], stations[-1], len(stations))
        centers = np.concatenate([where, (0.5 * heights)[:, None]], axis=1)
        sizes = np.stack([lengths, np.full(len(lengths), flight.width), heights], axis=1)
        builder.add_boxes("concrete", centers, sizes, yaw)
        # balusters 0.9 m tall on the open edge
        open_edge = flight.side * (half - flight.width + 0.03)
        posts = np.arange(0, flight.steps, 2)
        post_xy = np.stack(
            [_side_line(edge.polyline, arc, a, a + 0.01, open_edge)[0] for a in stations[posts]]
        )
        post_centers = np.concatenate([post_xy, (heights[posts] + 0.45)[:, None]], axis=1)
        builder.add_boxes("metal", post_centers, np.array([0.04, 0.04, 0.9]), yaw[posts])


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
    stairs_probability: float = 0.0,
    speed_scale: float = INDOOR_SPEED_SCALE,
) -> Scene:
    """One storey, the same for the same arguments; a 120 m square holds about 0.1M triangles.

    extent_m: side of the square that holds the corridors (the floor and ceiling reach 6 m beyond).
    stairs_probability: share of halls 6 m wide or more that get a flight of stairs along a wall (the
    walk stays on the floor beside it); 0, the default, adds none and draws nothing.
    speed_scale: the walk's pace as a share of the street cruise speeds (Scene.speed_scale).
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
    flights = []
    if stairs_probability > 0.0:
        flights = plan_stair_flights(
            roads, ceiling, np.random.default_rng([seed, *STAIRS_STREAM]), stairs_probability
        )
    _add_corridors(builder, terrain, roads, ceiling, rng, doorway_probability, flights)
    _add_stairs(builder, roads, flights)
    _add_rooms(builder, Occupancy(extent_m, roads), ceiling, rng, furniture_density_per_ha)
    return Scene(
        seed=seed,
        extent_m=float(extent_m),
        meshes=builder.meshes(),
        terrain=terrain,
        roads=roads,
        layout="indoor",
        speed_scale=float(speed_scale),
    )
