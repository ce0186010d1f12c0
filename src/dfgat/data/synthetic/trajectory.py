"""A vehicle driving through a scene's street network, sampled as LiDAR poses.

The route is a random walk over the road graph (no U-turns; straight on is the likeliest choice),
driven in the right-hand lane; or, for drives that come back to where they were (loop closures), a
walk driven out and back (a U-turn at its far end, the same streets seen the other way round) or a
circuit round the shortest cycle of streets through a random one, driven round until long enough. Junction turns are smooth cubic curves between the lanes. The speed
profile respects a cruise speed per street (0-20 m/s), a lateral-acceleration limit in curves, stops
or slow passes at some junctions, and bounded acceleration and braking. The body pitches and rolls
with the terrain slope under it, plus a little squat, dive and lean from the accelerations.

Poses map sensor coordinates (x forward, y left, z up) into the scene frame.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.ndimage import gaussian_filter1d

from dfgat.data.synthetic.layout import RoadEdge, RoadGraph, Scene, Terrain
from dfgat.data.synthetic.meshes import polyline_arc_length, resample_polyline
from dfgat.geometry.se3 import make_transform, rotation_about_axes

PATH_STEP_M = 0.25
TIME_STEP_S = 0.01
MAX_SPEED_MPS = 20.0
LATERAL_ACCELERATION_MPS2 = 2.5
ACCELERATION_MPS2 = 2.0
BRAKING_MPS2 = 3.0
ROLL_PER_LATERAL_ACCELERATION_DEG = 0.35  # body lean: degrees per m/s^2
PITCH_PER_LONGITUDINAL_ACCELERATION_DEG = 0.4
MAX_TILT_DEG = 3.0
PARKING_LANE_M = 2.2


@dataclass(frozen=True)
class Trajectory:
    """The vehicle's ground track on a fine time grid; `poses_at` turns it into sensor poses."""

    times: np.ndarray  # (T,) seconds, TIME_STEP_S apart
    positions: np.ndarray  # (T, 2) ground point under the sensor
    yaws: np.ndarray  # (T,) radians
    speeds: np.ndarray  # (T,) m/s
    lean_roll: np.ndarray  # (T,) radians, from lateral acceleration
    lean_pitch: np.ndarray  # (T,) radians, from longitudinal acceleration
    terrain: Terrain
    mount_height: float

    def poses_at(self, times: np.ndarray) -> np.ndarray:
        """times: (N,) seconds -> sensor->scene poses (N, 4, 4) float64."""
        times = np.asarray(times, dtype=np.float64)
        x = np.interp(times, self.times, self.positions[:, 0])
        y = np.interp(times, self.times, self.positions[:, 1])
        yaw = np.interp(times, self.times, self.yaws)
        gradient = self.terrain.gradient_at(x, y)
        slope_forward = gradient[:, 0] * np.cos(yaw) + gradient[:, 1] * np.sin(yaw)
        slope_left = -gradient[:, 0] * np.sin(yaw) + gradient[:, 1] * np.cos(yaw)
        max_tilt = np.radians(MAX_TILT_DEG)
        # Nose up on an uphill slope is a negative pitch about y (left); left side up is a positive roll.
        pitch = np.clip(
            -np.arctan(slope_forward) + np.interp(times, self.times, self.lean_pitch), -max_tilt, max_tilt
        )
        roll = np.clip(
            np.arctan(slope_left) + np.interp(times, self.times, self.lean_roll), -max_tilt, max_tilt
        )
        ground_z = self.terrain.height_at(x, y)
        poses = np.empty((len(times), 4, 4))
        for index in range(len(times)):
            rotation = rotation_about_axes(roll[index], pitch[index], yaw[index])
            ground = np.array([x[index], y[index], ground_z[index]])
            poses[index] = make_transform(
                rotation, ground + rotation @ np.array([0.0, 0.0, self.mount_height])
            )
        return poses


def _lane_offset(edge: RoadEdge, forward: bool) -> float:
    """Distance right of the centreline of the right-hand lane's middle, clear of a parking lane."""
    parking_on_right = edge.parking_right if forward else edge.parking_left
    usable = 0.5 * edge.width - (PARKING_LANE_M if parking_on_right else 0.0)
    return 0.5 * usable


def _random_route(
    roads: RoadGraph,
    rng: np.random.Generator,
    length_needed: float,
    start: list[tuple[int, bool]] | None = None,
) -> list[tuple[int, bool]]:
    """A walk over the graph as (edge index, driven start->end?) until it is long enough; after the
    walk `start` when given (its length counted), else from a random street."""
    if start:
        route = list(start)
    else:
        edge_index = int(rng.integers(len(roads.edges)))
        forward = bool(rng.random() < 0.5)
        route = [(edge_index, forward)]
    length = sum(roads.edges[index].length for index, _ in route)
    while length < length_needed:
        edge = roads.edges[route[-1][0]]
        node = edge.end if route[-1][1] else edge.start
        arriving = _direction_at(edge, route[-1][1], at_end=True)
        options, weights = [], []
        for other_index in roads.incident_edges(node):
            if other_index == route[-1][0]:
                continue
            other = roads.edges[other_index]
            other_forward = other.start == node
            leaving = _direction_at(other, other_forward, at_end=False)
            straightness = float(arriving @ leaving)
            options.append((other_index, other_forward))
            weights.append(3.0 if straightness > 0.8 else 1.0)
        weights_array = np.array(weights) / np.sum(weights)
        choice = options[int(rng.choice(len(options), p=weights_array))]
        route.append(choice)
        length += roads.edges[choice[0]].length
    return route


ROUTES = ("random", "out_and_back", "circuit")
TYPICAL_SPEED_MPS = 8.0  # a loop route's length: the drive's duration at about this mean speed


def _length(roads: RoadGraph, route: list[tuple[int, bool]]) -> float:
    return sum(roads.edges[index].length for index, _ in route)


def _out_and_back(roads: RoadGraph, rng: np.random.Generator, length_needed: float) -> list[tuple[int, bool]]:
    """A walk of half the length, then the same streets driven back in the other lane."""
    out = _random_route(roads, rng, 0.5 * length_needed)
    return out + [(index, not forward) for index, forward in reversed(out)]


def _shortest_cycle(roads: RoadGraph, start: tuple[int, bool]) -> list[tuple[int, bool]] | None:
    """The shortest closed walk (no U-turn) that leaves along `start` (edge index, forward) and
    comes back to drive it again -> its edges from `start` on, or None (a dead-end street)."""
    import heapq

    def successors(state: tuple[int, bool]) -> list[tuple[int, bool]]:
        edge = roads.edges[state[0]]
        node = edge.end if state[1] else edge.start
        return [
            (other, roads.edges[other].start == node)
            for other in roads.incident_edges(node)
            if other != state[0]
        ]

    queue = [(roads.edges[start[0]].length, 0, start)]
    came_from: dict[tuple[int, bool], tuple[int, bool] | None] = {start: None}
    order = 1
    while queue:
        length, _, state = heapq.heappop(queue)
        for following in successors(state):
            if following == start:
                walk = [state]
                while came_from[walk[-1]] is not None:
                    walk.append(came_from[walk[-1]])
                return walk[::-1]
            if following not in came_from:
                came_from[following] = state
                heapq.heappush(queue, (length + roads.edges[following[0]].length, order, following))
                order += 1
    return None


def _circuit(roads: RoadGraph, rng: np.random.Generator, length_needed: float) -> list[tuple[int, bool]]:
    """The shortest cycle of streets through a random street, driven round until long enough."""
    for index in rng.permutation(len(roads.edges)):
        cycle = _shortest_cycle(roads, (int(index), bool(rng.random() < 0.5)))
        if cycle is not None and len(cycle) >= 3:
            break
    else:
        raise RuntimeError("the street graph has no cycle of three streets or more to drive round")
    lap = _length(roads, cycle)
    return cycle * int(np.ceil(length_needed / lap))


def _direction_at(edge: RoadEdge, forward: bool, at_end: bool) -> np.ndarray:
    """Unit driving direction at the start or end of an edge driven forward or backward."""
    polyline = edge.polyline if forward else edge.polyline[::-1]
    direction = polyline[-1] - polyline[-2] if at_end else polyline[1] - polyline[0]
    return direction / np.linalg.norm(direction)


def _lane_polyline(edge: RoadEdge, forward: bool) -> np.ndarray:
    """The middle of the right-hand lane along an edge, in driving order -> (P, 2)."""
    centre = resample_polyline(edge.polyline if forward else edge.polyline[::-1], PATH_STEP_M)
    tangents = np.gradient(centre, axis=0)
    tangents /= np.linalg.norm(tangents, axis=1, keepdims=True)
    right = np.stack([tangents[:, 1], -tangents[:, 0]], axis=1)
    return centre + _lane_offset(edge, forward) * right


def _hermite(
    start: np.ndarray, start_direction: np.ndarray, end: np.ndarray, end_direction: np.ndarray
) -> np.ndarray:
    """A cubic between two lane points with the given unit tangents; handle length 0.39 chord makes a
    quarter turn close to a circular arc -> (Q, 2)."""
    chord = float(np.linalg.norm(end - start))
    handle = 0.39 * chord
    controls = np.array([start, start + handle * start_direction, end - handle * end_direction, end])
    t = np.linspace(0.0, 1.0, max(int(chord / (0.5 * PATH_STEP_M)), 4))[:, None]
    basis = [(1 - t) ** 3, 3 * (1 - t) ** 2 * t, 3 * (1 - t) * t**2, t**3]
    return sum(weight * control for weight, control in zip(basis, controls))


@dataclass(frozen=True)
class _Path:
    points: np.ndarray  # (P, 2), PATH_STEP_M apart
    arc: np.ndarray  # (P,)
    cruise_speed: np.ndarray  # (P,) m/s, the street's speed
    junction_arcs: np.ndarray  # (J,) arc length at which each junction is entered


def _route_path(
    roads: RoadGraph, route: list[tuple[int, bool]], rng: np.random.Generator, start_offset: float
) -> _Path:
    """Lanes of the route joined by junction curves, resampled evenly."""
    pieces, speeds, junction_marks = [], [], []
    previous_tail: tuple[np.ndarray, np.ndarray] | None = None
    for position, (edge_index, forward) in enumerate(route):
        edge = roads.edges[edge_index]
        lane = _lane_polyline(edge, forward)
        lane_arc = polyline_arc_length(lane)
        # Stay out of the junction box: the curve to the next lane starts where the cross street begins.
        if position == 0:
            entry = min(start_offset, 0.5 * lane_arc[-1])
        else:
            entry = min(0.5 * _widest_other(roads, edge, forward, at_end=False) + 2.0, 0.4 * lane_arc[-1])
        exit_margin = min(0.5 * _widest_other(roads, edge, forward, at_end=True) + 2.0, 0.4 * lane_arc[-1])
        keep = (lane_arc >= entry) & (lane_arc <= lane_arc[-1] - exit_margin)
        lane = lane[keep]
        cruise = min(MAX_SPEED_MPS, rng.uniform(8.0, 14.0) + 1.2 * (edge.width - 7.0))
        if previous_tail is not None:
            tail, tail_direction = previous_tail
            head_direction = lane[1] - lane[0]
            head_direction /= np.linalg.norm(head_direction)
            curve = _hermite(tail, tail_direction, lane[0], head_direction)[1:-1]
            junction_marks.append(sum(len(piece) for piece in pieces))
            pieces.append(curve)
            speeds.append(np.full(len(curve), cruise))
        pieces.append(lane)
        speeds.append(np.full(len(lane), cruise))
        tail_direction = lane[-1] - lane[-2]
        previous_tail = (lane[-1], tail_direction / np.linalg.norm(tail_direction))
    raw = np.concatenate(pieces)
    raw_arc = polyline_arc_length(raw)
    arc = np.arange(0.0, raw_arc[-1], PATH_STEP_M)
    points = np.stack([np.interp(arc, raw_arc, raw[:, 0]), np.interp(arc, raw_arc, raw[:, 1])], axis=1)
    raw_speed = np.concatenate(speeds)
    cruise_speed = raw_speed[np.clip(np.searchsorted(raw_arc, arc), 0, len(raw_speed) - 1)]
    return _Path(
        points=points,
        arc=arc,
        cruise_speed=cruise_speed,
        junction_arcs=raw_arc[np.array(junction_marks, dtype=int)],
    )


def _widest_other(roads: RoadGraph, edge: RoadEdge, forward: bool, at_end: bool) -> float:
    node = (edge.end if forward else edge.start) if at_end else (edge.start if forward else edge.end)
    return max(
        (roads.edges[e].width for e in roads.incident_edges(node) if roads.edges[e] is not edge),
        default=edge.width,
    )


def _speed_profile(
    path: _Path, rng: np.random.Generator, initial_speed: float
) -> tuple[np.ndarray, np.ndarray]:
    """Speed limit along the path, then bounded acceleration and braking.
    -> speeds (P,) m/s, dwell (P,) seconds stopped at each sample."""
    heading = np.unwrap(np.arctan2(np.gradient(path.points[:, 1]), np.gradient(path.points[:, 0])))
    curvature = gaussian_filter1d(np.gradient(heading) / PATH_STEP_M, sigma=4.0)
    limit = np.minimum(
        path.cruise_speed, np.sqrt(LATERAL_ACCELERATION_MPS2 / np.maximum(np.abs(curvature), 1e-6))
    )
    dwell = np.zeros(len(path.arc))
    for junction_arc in path.junction_arcs:
        index = int(np.searchsorted(path.arc, junction_arc))
        if index >= len(limit):
            continue
        behaviour = rng.random()
        if behaviour < 0.25:  # stop at the junction for a while
            limit[index] = 0.0
            dwell[index] = rng.uniform(0.5, 4.0)
        elif behaviour < 0.5:  # slow pass
            limit[max(index - 4, 0) : index + 40] = np.minimum(
                limit[max(index - 4, 0) : index + 40], rng.uniform(2.5, 5.0)
            )
    speed = limit.copy()
    speed[0] = min(initial_speed, limit[0])
    for index in range(1, len(speed)):  # accelerate no faster than the engine allows
        speed[index] = min(
            speed[index], np.sqrt(speed[index - 1] ** 2 + 2.0 * ACCELERATION_MPS2 * PATH_STEP_M)
        )
    for index in range(len(speed) - 2, -1, -1):  # brake early enough for what comes
        speed[index] = min(speed[index], np.sqrt(speed[index + 1] ** 2 + 2.0 * BRAKING_MPS2 * PATH_STEP_M))
    return speed, dwell


def plan_trajectory(
    scene: Scene, duration_s: float, mount_height: float, rng: np.random.Generator, route_kind: str = "random"
) -> Trajectory:
    """A drive of at least `duration_s` seconds through `scene` along a route of `route_kind`
    (ROUTES), deterministic given `rng`."""
    if route_kind not in ROUTES:
        raise ValueError(f"route={route_kind!r}: expected one of {', '.join(ROUTES)}")
    length_needed = duration_s * MAX_SPEED_MPS * scene.speed_scale + 100.0
    if route_kind == "random":
        route = _random_route(scene.roads, rng, length_needed)
    else:
        # the loop sized to what the drive covers at a typical pace, then a walk on from where it
        # ends, so that the drive never runs out of road; a drive cut short still comes back over
        # the streets it drove last
        plan = {"out_and_back": _out_and_back, "circuit": _circuit}[route_kind]
        loop = plan(scene.roads, rng, duration_s * TYPICAL_SPEED_MPS * scene.speed_scale)
        route = _random_route(scene.roads, rng, length_needed + _length(scene.roads, loop), start=loop)
    # Start a little into the first street, moving, so even a short sequence travels some metres.
    path = _route_path(scene.roads, route, rng, start_offset=rng.uniform(5.0, 15.0))
    path = replace(path, cruise_speed=path.cruise_speed * scene.speed_scale)
    speed, dwell = _speed_profile(path, rng, initial_speed=rng.uniform(5.0, 12.0) * scene.speed_scale)

    # Constant acceleration between path samples: each segment takes 2 ds / (v_i + v_i+1) and is
    # covered quadratically in time; a stop adds its dwell before the vehicle departs again.
    segment_speed = np.maximum(speed[:-1] + speed[1:], 0.1) / 2.0
    segment_time = PATH_STEP_M / segment_speed
    segment_acceleration = (speed[1:] - speed[:-1]) / segment_time
    departure = np.concatenate([[0.0], np.cumsum(segment_time + dwell[1:])])[:-1] + dwell[0]
    if departure[-1] + segment_time[-1] < duration_s:
        raise RuntimeError("the planned route is too short for the requested duration")
    times = np.arange(0.0, duration_s + 2.0 * TIME_STEP_S, TIME_STEP_S)
    segment = np.clip(np.searchsorted(departure, times, side="right") - 1, 0, len(segment_time) - 1)
    elapsed = np.clip(
        times - departure[segment], 0.0, segment_time[segment]
    )  # clipped: dwelling at the next sample
    arc = path.arc[segment] + speed[segment] * elapsed + 0.5 * segment_acceleration[segment] * elapsed**2
    positions = np.stack(
        [np.interp(arc, path.arc, path.points[:, 0]), np.interp(arc, path.arc, path.points[:, 1])], axis=1
    )
    heading = np.unwrap(np.arctan2(np.gradient(path.points[:, 1]), np.gradient(path.points[:, 0])))
    yaws = np.interp(arc, path.arc, gaussian_filter1d(heading, sigma=2.0))
    speeds = np.gradient(arc, TIME_STEP_S)
    # Body motion reacts to accelerations with some lag: smooth them over 0.3 s.
    longitudinal = gaussian_filter1d(np.gradient(speeds, TIME_STEP_S), sigma=0.3 / TIME_STEP_S)
    lateral = gaussian_filter1d(speeds * np.gradient(yaws, TIME_STEP_S), sigma=0.3 / TIME_STEP_S)
    # Leaning outward in a left turn lifts the left side: positive roll. Accelerating lifts the nose: negative pitch.
    lean_roll = np.radians(ROLL_PER_LATERAL_ACCELERATION_DEG) * lateral
    lean_pitch = -np.radians(PITCH_PER_LONGITUDINAL_ACCELERATION_DEG) * longitudinal
    return Trajectory(
        times=times,
        positions=positions,
        yaws=yaws,
        speeds=speeds,
        lean_roll=lean_roll,
        lean_pitch=lean_pitch,
        terrain=scene.terrain,
        mount_height=mount_height,
    )


def frame_timestamps(
    frames: int, rng: np.random.Generator, period_s: float = 0.1, jitter_s: float = 2e-4
) -> np.ndarray:
    """Scan times: `period_s` apart with a little clock jitter, the first at 0 -> (frames,) seconds."""
    jitter = np.clip(rng.normal(0.0, jitter_s, size=frames), -3.0 * jitter_s, 3.0 * jitter_s)
    jitter[0] = 0.0
    return np.arange(frames) * period_s + jitter
