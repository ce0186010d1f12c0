"""Loop closures of a registered drive: revisit candidates from the chained poses, each verified by
DFGAT's global registration (a street driven back is seen the other way round), the trust rule and
the chain's drift bound, the verified edges in the pose graph, a wrong one pruned, and a killed run
that registers no edge twice."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from dfgat.data.kitti import KittiOdometry
from dfgat.geometry.se3 import apply, invert, make_transform, rotation_about_axes
from dfgat.pipelines.drive_odometry import Edge, chain_poses, edges_journal, register_drive
from dfgat.pipelines.loops import LoopSettings, revisit_candidates, travelled, within_drift
from dfgat.pipelines.poses import RegistrationResult
from helpers.drives import edges_from

TURN = make_transform(rotation_about_axes(0.0, 0.0, np.pi), np.zeros(3))  # the sensor turned round


def _out_and_back(steps: int = 30, step_m: float = 2.0) -> np.ndarray:
    """A straight drive of `steps` scans 2 m apart, then the same street driven back, 1 m beside the
    way out, facing the other way."""
    out = [make_transform(np.eye(3), np.array([k * step_m, 0.0, 0.0])) for k in range(steps)]
    back = [
        make_transform(np.eye(3), np.array([k * step_m, 1.0, 0.0])) @ TURN for k in reversed(range(steps))
    ]
    return np.stack(out + back)


def _drifted(truth: np.ndarray, drift: np.ndarray) -> np.ndarray:
    """The poses a chain makes of `truth` when every step is off by `drift` (4, 4)."""
    drifted = [truth[0]]
    for i in range(1, len(truth)):
        drifted.append(drifted[-1] @ (invert(truth[i - 1]) @ truth[i]) @ drift)
    return np.stack(drifted)


def _journal(folder, edges: list[Edge]):
    journal = edges_journal(folder, {"drive": "test"})
    with journal.appending() as append:
        for edge in edges:
            append(edge.record())
    return edges_journal(folder, {"drive": "test"})


def test_revisits_are_the_nearest_earlier_scans_after_enough_travel():
    poses = _out_and_back()
    settings = LoopSettings(radius_m=3.0, min_travel_m=20.0, spacing=5)
    found = revisit_candidates(poses, settings)
    assert found, "the way back passes every scan of the way out"
    for source, target in found:
        assert travelled(poses)[source] - travelled(poses)[target] >= 20.0
        assert np.linalg.norm(poses[source, :3, 3] - poses[target, :3, 3]) <= 3.0
        assert target == 59 - source  # the scan of the way out beside it
    assert all(b - a >= 5 for (a, _), (b, _) in zip(found, found[1:]))  # every 5th scan at most
    straight = np.stack([make_transform(np.eye(3), np.array([2.0 * k, 0.0, 0.0])) for k in range(60)])
    assert revisit_candidates(straight, settings) == []  # no revisit, no candidate
    assert revisit_candidates(poses, LoopSettings(enabled=False)) == []
    with pytest.raises(ValueError, match="radius_m=-1"):
        LoopSettings(radius_m=-1)


def test_candidates_are_spaced_by_travel_whatever_the_keyframe_spacing():
    """`spacing_m`: keyframes 2 m apart get a candidate every 9th or so (18 m), keyframes 20 m
    apart every one: the same places along the way back, not the same count of keyframes."""
    settings = LoopSettings(radius_m=3.0, min_travel_m=20.0, spacing=1, spacing_m=18.0)
    for step_m, every in ((2.0, 9), (20.0, 1)):
        poses = _out_and_back(steps=60 if step_m == 2.0 else 8, step_m=step_m)
        found = revisit_candidates(poses, settings)
        sources = [source for source, _ in found]
        assert len(found) >= 3, (step_m, found)
        assert all(b - a == every for a, b in zip(sources, sources[1:])), (step_m, sources)
        assert all(np.linalg.norm(poses[i, :3, 3] - poses[j, :3, 3]) <= 3.0 for i, j in found)
    with pytest.raises(ValueError, match="spacing_m=-2"):
        LoopSettings(spacing_m=-2.0)


def test_a_loop_edge_further_from_the_chain_than_its_drift_is_not_a_revisit():
    poses = _out_and_back()
    settings = LoopSettings(max_drift_m=0.5, max_drift_share=0.01)  # 0.5 m + 1 % of the travel
    truth = invert(poses[10]) @ poses[49]  # 78 m of travel between them: 1.28 m allowed
    assert within_drift(truth, poses, 49, 10, settings)
    near = truth @ make_transform(np.eye(3), np.array([1.0, 0.0, 0.0]))
    far = truth @ make_transform(np.eye(3), np.array([6.0, 0.0, 0.0]))  # another place that looks alike
    assert within_drift(near, poses, 49, 10, settings) and not within_drift(far, poses, 49, 10, settings)
    turned = truth @ make_transform(rotation_about_axes(0.0, 0.0, np.radians(8.0)), np.zeros(3))
    assert not within_drift(turned, poses, 49, 10, settings)  # 8 deg > 5 deg per 100 m


class _TruthRegistration:
    """A pipeline that knows the drive: each scan described as its index, its pose the true one
    (or, for the pairs in `wrong`, that pose moved by the given transform); counts the poses it
    is asked for."""

    def __init__(self, scans: list[np.ndarray], truth: np.ndarray, wrong: dict | None = None):
        self.scans, self.truth, self.wrong, self.registered = scans, truth, wrong or {}, []

    def describe(self, xyz):
        return next(
            k for k, scan in enumerate(self.scans) if scan.shape == xyz.shape and np.array_equal(scan, xyz)
        )

    def match(self, src, ref):
        return (src, ref)

    def pose(self, matches, src, ref):
        self.registered.append((src, ref))
        transform = invert(self.truth[ref]) @ self.truth[src] @ self.wrong.get((src, ref), np.eye(4))
        return RegistrationResult(transform, 1.0, 0.0, 100, {}, 100, 100)

    def untrusted_reasons(self, result, src_xyz, ref_xyz):
        return []


def _world_scans(truth: np.ndarray, seed: int = 3) -> list[np.ndarray]:
    """One static scene (ground, walls and posts along the street) seen from each pose."""
    rng = np.random.default_rng(seed)
    ground = np.column_stack([rng.uniform(-10, 70, 6000), rng.uniform(-8, 9, 6000), np.zeros(6000)])
    walls = np.column_stack(
        [rng.uniform(-10, 70, 6000), rng.choice([-8.0, 9.0], 6000), rng.uniform(0, 4, 6000)]
    )
    posts = np.column_stack(
        [rng.choice(np.arange(-10, 70, 7.3), 3000), rng.uniform(-3, 4, 3000), rng.uniform(0, 3, 3000)]
    )
    world = np.concatenate([ground, walls, posts])
    return [apply(invert(pose), world).astype(np.float64) for pose in truth]


def test_a_drifting_chain_is_pulled_back_by_its_loops_and_a_wrong_one_is_pruned(tmp_path):
    truth = _out_and_back()
    scans = _world_scans(truth)
    # the chain drifts: every 2 m step 0.08 deg of yaw off (4 deg per 100 m), which bends the street;
    # a loop sees the bend (a drift along the street, an out-and-back cannot see)
    drifted = _drifted(truth, make_transform(rotation_about_axes(0.0, 0.0, np.radians(0.08)), np.zeros(3)))
    journal = _journal(tmp_path, edges_from(drifted, skip=2))
    settings = LoopSettings(radius_m=4.0, min_travel_m=20.0, spacing=5, max_drift_m=2.0, max_drift_share=0.1)
    candidates = revisit_candidates(chain_poses(len(truth), edges_from(drifted, skip=2))[0], settings)
    wrong_pair = candidates[len(candidates) // 2]
    # one loop lands a cross-wall further along the street (they stand 7.3 m apart): ICP keeps it
    # there, and it is within the drift bound; the pose graph must drop it
    wrong = {wrong_pair: make_transform(np.eye(3), np.array([7.3, 0.0, 0.0]))}
    pipeline = _TruthRegistration(scans, truth, wrong)
    odometry = register_drive(
        scans.__getitem__, len(truth), pipeline, journal=journal, progress=False, loops=settings
    )
    assert sorted(pipeline.registered) == sorted(candidates)  # the chain came from the journal
    assert (
        odometry.loops["candidates"] == len(candidates) and odometry.loops["verified"] >= len(candidates) - 1
    )
    assert odometry.pose_graph and 1 <= odometry.loops["kept"] <= len(candidates) - 1  # the wrong one pruned
    # the loops share the cycle's drift out along it: the chain's error at least halved
    before = np.linalg.norm(drifted[:, :3, 3] - truth[:, :3, 3], axis=1).mean()
    after = np.linalg.norm(odometry.poses[:, :3, 3] - truth[:, :3, 3], axis=1).mean()
    assert before > 0.5 and after < before / 2, (before, after)

    # killed and run again: every edge, the loop edges too, comes from the journal
    again = _TruthRegistration(scans, truth, wrong)
    resumed = register_drive(
        scans.__getitem__,
        len(truth),
        again,
        journal=edges_journal(tmp_path, {"drive": "test"}),
        progress=False,
        loops=settings,
    )
    assert again.registered == [] and resumed.loops == odometry.loops
    np.testing.assert_allclose(resumed.poses, odometry.poses, atol=1e-9)


def test_a_candidate_of_another_place_is_refused_by_the_trust_rule(tmp_path):
    """A revisit whose scan is of somewhere else (random points): DFGAT's pose cannot be trusted, so
    the loop is not verified and no pose graph runs; the poses are the chain's."""
    truth = _out_and_back(steps=16)
    scans = _world_scans(truth)
    settings = LoopSettings(radius_m=3.0, min_travel_m=20.0, spacing=100)
    ((source, target),) = revisit_candidates(truth, settings)
    scans[source] = np.random.default_rng(0).uniform(-30, 30, scans[source].shape)
    journal = _journal(tmp_path, edges_from(truth, skip=2))

    class Refusing(_TruthRegistration):
        def untrusted_reasons(self, result, src_xyz, ref_xyz):
            return ["too few inliers"] if src_xyz is scans[source] or ref_xyz is scans[source] else []

    odometry = register_drive(
        scans.__getitem__, len(truth), Refusing(scans, truth), journal=journal, progress=False, loops=settings
    )
    assert odometry.loops == {"candidates": 1, "verified": 0, "kept": 0} and not odometry.pose_graph
    np.testing.assert_allclose(odometry.poses, truth, atol=1e-9)


def test_a_loop_is_found_at_the_opposite_heading_by_dfgat(synthetic_mini, tmp_path):
    """The shipped weights register a revisit seen the other way round: a synthetic street's scans
    out (every 4th), then back (the scans between them, the sensor turned round), the chain made
    from the truth with a drift; DFGAT's loop edges pull the far end back."""
    from dfgat.pipelines.register import DFGATRegistration
    from dfgat.weights import load_weights

    drive = KittiOdometry(synthetic_mini)[0]
    lidar = invert(drive.lidar_poses[0]) @ drive.lidar_poses
    out_frames, back_frames = list(range(0, len(drive), 4)), list(range(len(drive) - 2, 0, -4))
    truth = np.stack([lidar[f] for f in out_frames] + [lidar[f] @ TURN for f in back_frames])
    scans = [drive.read_scan(f).xyz.astype(np.float64) for f in out_frames]
    scans += [apply(invert(TURN), drive.read_scan(f).xyz.astype(np.float64)) for f in back_frames]
    drift = make_transform(rotation_about_axes(0.0, 0.0, np.radians(0.5)), np.array([0.0, 0.05, 0.0]))
    drifted = _drifted(truth, drift)
    journal = _journal(tmp_path, edges_from(drifted, skip=2))
    length = travelled(truth)[-1]
    settings = LoopSettings(radius_m=4.0, min_travel_m=0.4 * length, spacing=2)
    pipeline = DFGATRegistration(load_weights())
    odometry = register_drive(
        scans.__getitem__, len(truth), pipeline, journal=journal, progress=False, loops=settings
    )
    assert odometry.loops["verified"] >= 1 and odometry.loops["kept"] >= 1, odometry.loops
    loop = next(e for e in odometry.edges if e.target < e.source - 2 and e.trusted)
    turn = np.degrees(np.arccos(np.clip((np.trace(loop.transformation[:3, :3]) - 1) / 2, -1, 1)))
    assert turn > 150  # registered at the opposite heading
    error = pose_gap(loop.transformation, invert(truth[loop.target]) @ truth[loop.source])
    assert error[0] < 0.2 and error[1] < 1.0, error
    before = np.linalg.norm(drifted[-1, :3, 3] - truth[-1, :3, 3])
    after = np.linalg.norm(odometry.poses[-1, :3, 3] - truth[-1, :3, 3])
    assert after < before / 2, (before, after)


def pose_gap(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    from dfgat.geometry.se3 import pose_difference

    return pose_difference(a, b)


def test_the_revisits_a_drifted_chain_hides_are_found_in_the_poses_its_loops_settle(tmp_path):
    """0.5 deg of yaw off every step bends the way back away from the way out: in the chained poses
    the last revisits lie beyond the candidate radius; searched again in the poses the first loops
    settled, every true revisit is closed."""
    truth = _out_and_back()
    scans = _world_scans(truth)
    drifted = _drifted(truth, make_transform(rotation_about_axes(0.0, 0.0, np.radians(0.5)), np.zeros(3)))
    base = dict(radius_m=4.0, min_travel_m=20.0, spacing=5, max_drift_share=0.2, max_drift_deg_per_100m=30.0)
    revisits = revisit_candidates(truth, LoopSettings(**base))
    found = {}
    for rounds in (1, 10):
        (tmp_path / str(rounds)).mkdir()
        journal = _journal(tmp_path / str(rounds), edges_from(drifted, skip=2))
        found[rounds] = register_drive(
            scans.__getitem__,
            len(truth),
            _TruthRegistration(scans, truth),
            journal=journal,
            progress=False,
            loops=LoopSettings(**base, max_rounds=rounds),
        )
    assert len(found[1].loop_edges) < len(revisits), "the chain alone hides some revisits"
    assert sorted(found[10].loop_edges) == sorted(revisits), "the rounds close every one"
    errors = {k: np.linalg.norm(o.poses[:, :3, 3] - truth[:, :3, 3], axis=1).mean() for k, o in found.items()}
    assert errors[10] < errors[1], errors
    with pytest.raises(ValueError, match="max_rounds=0"):
        LoopSettings(max_rounds=0)


def test_the_loops_close_across_a_scan_whose_edges_cannot_be_trusted(tmp_path):
    """Scan 3's two edges and the edge over it (4 -> 2) fail the trust rule (the chain poses scan 3 by
    its edge to scan 2 all the same): the pose graph keeps that edge as a weak link, else it is in
    two pieces, which Open3D does not optimise at all, and the loops of the way back move nothing."""
    truth = _out_and_back()
    scans = _world_scans(truth)
    drifted = _drifted(truth, make_transform(rotation_about_axes(0.0, 0.0, np.radians(0.3)), np.zeros(3)))
    edges = [
        replace(e, trusted=False, reason="ICP fitness 0.2 < 0.3")
        if e.source == 3 or (e.source, e.target) == (4, 2)
        else e
        for e in edges_from(drifted, skip=2)
    ]
    settings = LoopSettings(
        radius_m=4.0, min_travel_m=20.0, spacing=5, max_drift_share=0.2, max_drift_deg_per_100m=30.0
    )
    odometry = register_drive(
        scans.__getitem__,
        len(truth),
        _TruthRegistration(scans, truth),
        journal=_journal(tmp_path, edges),
        progress=False,
        loops=settings,
    )
    assert odometry.posed["untrusted"] == 1 and odometry.loops["kept"] >= 4, odometry.loops
    before = np.linalg.norm(drifted[:, :3, 3] - truth[:, :3, 3], axis=1).mean()
    after = np.linalg.norm(odometry.poses[:, :3, 3] - truth[:, :3, 3], axis=1).mean()
    assert after < before / 2, (before, after)
