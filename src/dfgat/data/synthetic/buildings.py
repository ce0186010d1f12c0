"""The buildings of a procedural scene: the frontages along the sidewalks, and on them rectangles,
L- and U-shapes and courtyards with pilasters, floor bands, balconies, parapets and roof boxes."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from dfgat.data.synthetic.layout import (
    CURB_HEIGHT_M,
    ROAD_SURFACE_LIFT_M,
    Occupancy,
    RoadEdge,
    RoadGraph,
    Terrain,
)
from dfgat.data.synthetic.meshes import (
    MeshBuilder,
    polyline_arc_length,
)
from dfgat.data.synthetic.streets import junction_reach


@dataclass
class Frontage:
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


def street_frontages(roads: RoadGraph) -> list[Frontage]:
    result = []
    for edge in roads.edges:
        start, end = junction_reach(roads, edge.start), edge.length - junction_reach(roads, edge.end)
        if end - start > 4.0:
            result += [Frontage(edge, 1.0, start, end), Frontage(edge, -1.0, start, end)]
    return result


def building_parts(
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


def add_building(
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


def add_buildings(
    builder: MeshBuilder,
    terrain: Terrain,
    occupancy: Occupancy,
    frontages: list[Frontage],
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
                parts = building_parts(rng, plot_width, plot_depth)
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
                    add_building(builder, terrain, rng, origin, tangent, away, parts, height)
                    for cells in part_cells:
                        occupancy.take(cells)
                    s += plot_width + rng.uniform(0.0, 6.0)
                    placed = True
                    break
            if not placed:
                s += 3.0
