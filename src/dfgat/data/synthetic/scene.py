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

from collections.abc import Sequence

import numpy as np

from dfgat.data.synthetic.buildings import add_buildings, street_frontages
from dfgat.data.synthetic.layout import Occupancy, Scene, make_terrain, yard_points
from dfgat.data.synthetic.meshes import (
    MeshBuilder,
    lumpy_blob_mesh,
)
from dfgat.data.synthetic.street_objects import (
    add_cars,
    add_street_furniture,
    add_trees,
    add_walls_and_fences,
)
from dfgat.data.synthetic.streets import add_streets, add_terrain, make_road_graph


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
    add_terrain(builder, terrain, extent_m)
    add_streets(builder, terrain, roads, rng)
    occupancy = Occupancy(extent_m, roads)
    frontages = street_frontages(roads)
    add_buildings(builder, terrain, occupancy, frontages, rng, building_height_m)
    add_walls_and_fences(builder, terrain, occupancy, frontages, rng)
    add_cars(builder, terrain, frontages, rng, parked_car_probability)
    street_trees = add_street_furniture(builder, terrain, frontages, rng, street_tree_probability)
    yard_trees = yard_points(occupancy, rng, yard_tree_density_per_ha, max_clearance=30.0, keep_free=2.0)
    yard_tree_bases = np.concatenate(
        [yard_trees, terrain.height_at(yard_trees[:, 0], yard_trees[:, 1])[:, None]], axis=1
    )
    add_trees(builder, rng, np.concatenate([np.array(street_trees).reshape(-1, 3), yard_tree_bases]))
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
