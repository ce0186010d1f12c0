"""What stands along a procedural scene's streets and in its yards: parked cars, street lamps, signs,
bollards, walls and fences, trees and bushes."""

from __future__ import annotations

import numpy as np

from dfgat.data.synthetic.buildings import Frontage
from dfgat.data.synthetic.layout import ROAD_SURFACE_LIFT_M, Occupancy, Terrain
from dfgat.data.synthetic.meshes import (
    MeshBuilder,
    cylinder_mesh,
    left_normals,
    lumpy_blob_mesh,
    polyline_tangents,
    prism_mesh,
    resample_polyline,
    sweep_profile,
)


def add_cars(
    builder: MeshBuilder,
    terrain: Terrain,
    frontages: list[Frontage],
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


def add_street_furniture(
    builder: MeshBuilder,
    terrain: Terrain,
    frontages: list[Frontage],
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


def add_walls_and_fences(
    builder: MeshBuilder,
    terrain: Terrain,
    occupancy: Occupancy,
    frontages: list[Frontage],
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


def add_trees(builder: MeshBuilder, rng: np.random.Generator, bases: np.ndarray) -> None:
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
