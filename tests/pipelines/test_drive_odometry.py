"""Registration odometry: edges chained into poses, a wrong edge found by its disagreement and
pruned by the pose graph, a keyframe drive that KISS-ICP loses posed by dfgat (odometry=auto), and a
killed run resumed from its journalled edges."""

from __future__ import annotations

import json

import numpy as np
import pytest
from omegaconf import OmegaConf

from dfgat.data.kitti import KittiOdometry
from dfgat.data.scan_import import import_scan_folder
from dfgat.geometry.se3 import apply, invert, make_transform, rotation_about_axes
from dfgat.pipelines.drive_odometry import (
    PREDICTED,
    DriveOdometrySettings,
    Edge,
    chain_poses,
    edges_journal,
    motion_prior_edges,
    register_drive,
)
from dfgat.pipelines.odometry import drive_poser, kiss_icp_odometry
from dfgat.pipelines.pose_graph import edge_disagreement
from dfgat.pipelines.register import DFGATRegistration
from helpers.configs import compose_config
from helpers.drives import edges_from

KEYFRAME_STRIDE = 4  # every 4th scan of a 10 Hz synthetic drive: 3-4 m apart


def _drive_truth(count: int) -> np.ndarray:
    """A curving drive: 2 m steps, 5 degrees of yaw each."""
    poses = [np.eye(4)]
    step = make_transform(rotation_about_axes(0.0, 0.0, np.radians(5.0)), np.array([2.0, 0.1, 0.0]))
    for _ in range(count - 1):
        poses.append(poses[-1] @ step)
    return np.stack(poses)


def _uneven_drive() -> np.ndarray:
    """A drive of unlike steps: 2 m straight, a quarter turn on the spot, 3 m on with a sidestep and
    a 10 degree roll, then a turn back while climbing."""
    steps = [
        make_transform(np.eye(3), np.array([2.0, 0.0, 0.0])),
        make_transform(rotation_about_axes(0.0, 0.0, np.radians(90.0)), np.zeros(3)),
        make_transform(rotation_about_axes(np.radians(10.0), 0.0, 0.0), np.array([3.0, 0.5, 0.0])),
        make_transform(
            rotation_about_axes(0.0, np.radians(5.0), np.radians(-30.0)), np.array([1.0, -1.0, 0.2])
        ),
    ]
    poses = [np.eye(4)]
    for step in steps:
        poses.append(poses[-1] @ step)
    return np.stack(poses)


def test_the_chain_takes_a_skip_edge_where_the_consecutive_one_is_not_trusted():
    truth = _drive_truth(5)
    edges = edges_from(truth, skip=2)
    wrong = next(e for e in edges if (e.source, e.target) == (3, 2))
    wrong.transformation = wrong.transformation @ make_transform(np.eye(3), np.array([5.0, 0.0, 0.0]))
    wrong.trusted = False
    poses, posed = chain_poses(len(truth), edges)
    np.testing.assert_allclose(poses, truth, atol=1e-9)
    assert posed == {"first": 1, "consecutive": 3, "skip": 1, "untrusted": 0}
    assert max(edge_disagreement(e, poses)[0] for e in edges if e.trusted) < 1e-9
    assert edge_disagreement(wrong, poses)[0] == pytest.approx(5.0)


def test_each_edge_is_composed_after_the_pose_of_its_target():
    """P_i = P_j T_j_i: an edge maps scan i into scan j's frame, so it acts before P_j. A drive of
    equal steps cannot tell this from T_j_i P_j (the powers of one motion commute); a drive of
    unlike steps puts its last scan metres away the other way round."""
    truth = _uneven_drive()
    poses, posed = chain_poses(len(truth), edges_from(truth, skip=1))
    np.testing.assert_allclose(poses, truth, atol=1e-9)
    assert posed == {"first": 1, "consecutive": 4, "skip": 0, "untrusted": 0}


def _fail_every_edge_of(edges: list[Edge], source: int, error: np.ndarray) -> None:
    """Every edge from `source` untrusted, and its pose moved by `error` (applied in the source's frame)."""
    for edge in edges:
        if edge.source == source:
            edge.transformation = edge.transformation @ error
            edge.trusted = False


def test_a_scan_no_edge_is_trusted_for_is_not_chained_turned_end_for_end():
    """A failed registration of a keyframe on a street of facades: the scan turned by 180 degrees
    and put 20 m off. Chained as it is, every later pose follows it; the step before repeated
    (a constant-velocity drive here) puts the scan where it is."""
    truth = _drive_truth(8)
    edges = edges_from(truth, skip=2)
    _fail_every_edge_of(
        edges, 5, make_transform(rotation_about_axes(0.0, 0.0, np.pi), np.array([20.0, 0.0, 0.0]))
    )
    as_they_are, _ = chain_poses(len(truth), edges)
    assert np.linalg.norm(as_they_are[5, :3, 3] - truth[5, :3, 3]) > 15.0
    checked, replaced = motion_prior_edges(len(truth), edges, DriveOdometrySettings())
    assert replaced == 1
    substitute = next(e for e in checked if e.source == 5 and e.target == 4)
    assert not substitute.trusted and substitute.reason == PREDICTED
    poses, posed = chain_poses(len(truth), checked)
    assert posed["untrusted"] == 1
    np.testing.assert_allclose(poses, truth, atol=1e-9)  # equal steps: the prediction is exact
    assert len(checked) == len(edges) and [e.source for e in checked] == [e.source for e in edges]


def test_an_untrusted_edge_near_the_step_before_is_kept():
    """Too few inliers but the right place (a 30 cm, 2 degree error): the edge stays, not the
    prediction; and a motion prior switched off (0 m, 0 deg, no share) replaces it."""
    truth = _drive_truth(8)
    edges = edges_from(truth, skip=2)
    small = make_transform(rotation_about_axes(0.0, 0.0, np.radians(2.0)), np.array([0.3, 0.0, 0.0]))
    _fail_every_edge_of(edges, 5, small)
    checked, replaced = motion_prior_edges(len(truth), edges, DriveOdometrySettings())
    assert replaced == 0 and all(a is b for a, b in zip(checked, edges))
    strict = DriveOdometrySettings(motion_prior_m=0.0, motion_prior_share=0.0, motion_prior_deg=0.0)
    assert motion_prior_edges(len(truth), edges, strict)[1] == 1


def test_the_motion_prior_settings_are_checked_and_not_in_the_edge_journal_key():
    from dfgat.pipelines.drive_odometry import settings_record

    with pytest.raises(ValueError, match="motion_prior_deg=-1"):
        DriveOdometrySettings(motion_prior_deg=-1.0)
    record = settings_record(DriveOdometrySettings(motion_prior_m=9.0))
    assert record == settings_record(DriveOdometrySettings()) and "motion_prior_m" not in record


class _NoRegistration:
    """The pipeline of a drive whose edges are all in its journal: asking it for anything is a bug."""

    def __getattr__(self, name):
        raise AssertionError(f"pipeline.{name}: an edge in the journal was registered again")


def test_a_skip_edge_off_in_metres_alone_or_in_degrees_alone_calls_the_pose_graph(tmp_path):
    """max_disagreement_m and max_disagreement_deg are two bounds, either one enough: a skip edge
    0.5 m off with no turn, or 3 degrees off about the scan's own origin (no shift), calls the pose
    graph, and the poses stay on the truth (the clouds hardly support the wrong edge); edges that
    all agree call none."""
    truth = _uneven_drive()
    world = np.random.default_rng(3).uniform(-20, 20, (3000, 3))
    scans = [apply(invert(pose), world) for pose in truth]  # one static scene seen from each pose
    wrong_by = {
        "none": np.eye(4),
        "metres": make_transform(np.eye(3), np.array([0.5, 0.0, 0.0])),
        "degrees": make_transform(rotation_about_axes(0.0, 0.0, np.radians(3.0)), np.zeros(3)),
    }
    for name, error in wrong_by.items():
        edges = edges_from(truth, skip=2)
        wrong = next(e for e in edges if (e.source, e.target) == (3, 1))
        wrong.transformation = wrong.transformation @ error
        folder = tmp_path / name
        folder.mkdir()
        with edges_journal(folder, {"drive": name}).appending() as append:
            for edge in edges:
                append(edge.record())
        odometry = register_drive(
            scans.__getitem__,
            len(truth),
            _NoRegistration(),
            journal=edges_journal(folder, {"drive": name}),
            progress=False,
        )
        assert (odometry.disagreements, odometry.pose_graph) == (
            (0, False) if name == "none" else (1, True)
        ), name
        assert np.abs(odometry.poses[:, :3, 3] - truth[:, :3, 3]).max() < 0.05, name


def test_an_edges_journal_of_the_earlier_format_is_refused_not_misread(tmp_path):
    """Format 2 names an edge's ICP overlap icp_fitness (it was `fitness`, the word dfgat keeps for the
    share of a pose's correspondences): a format-1 journal is refused by its key, not read as
    edges without a fitness."""
    from dfgat.files.journal import Journal
    from dfgat.files.settings import SettingsMismatchError

    edges = edges_from(_drive_truth(4), skip=1)
    with edges_journal(tmp_path, {"drive": "d"}).appending() as append:
        for edge in edges:
            append(edge.record())
    resumed = [Edge.from_record(r) for r in edges_journal(tmp_path, {"drive": "d"}).resume()]
    assert [(e.source, e.target, e.icp_fitness) for e in resumed] == [
        (e.source, e.target, 0.9) for e in edges
    ]
    (tmp_path / "edges.jsonl").unlink()
    with Journal(
        tmp_path / "edges.jsonl", {"drive": "d"}, what="registration odometry"
    ).appending() as append:
        append({**edges[0].record(), "fitness": 0.9})  # what format 1 wrote
    with pytest.raises(SettingsMismatchError, match="format"):
        edges_journal(tmp_path, {"drive": "d"}).resume()


@pytest.fixture(scope="module")
def keyframe_drive(synthetic_mini, tmp_path_factory):
    """Drive 0 of synthetic_mini as keyframes (every 4th scan, every 3rd point, .npy files): KISS-ICP
    loses it."""
    drive = KittiOdometry(synthetic_mini)[0]
    frames = list(range(0, len(drive), KEYFRAME_STRIDE))
    folder = tmp_path_factory.mktemp("keyframes")
    for k, frame in enumerate(frames):
        np.save(folder / f"scan_{k:03d}.npy", drive.read_scan(frame).xyz[::3])
    truth = invert(drive.lidar_poses[0]) @ drive.lidar_poses[frames]
    return folder, truth


def test_auto_odometry_poses_a_keyframe_drive_kiss_icp_loses_and_resumes_its_edges(
    keyframe_drive, tmp_path, monkeypatch
):
    pytest.importorskip("kiss_icp", reason="pip install kiss-icp (the baselines extra)")
    folder, truth = keyframe_drive
    clouds = [np.load(p) for p in sorted(folder.glob("*.npy"))]
    # the premise: KISS-ICP stalls on these keyframes (it puts the last scan metres from the truth)
    kiss = kiss_icp_odometry(clouds)
    assert np.linalg.norm(kiss[-1, :3, 3] - truth[-1, :3, 3]) > 5.0

    odometry = OmegaConf.to_container(compose_config("pairs", ["data=own", "data.scans=x"]).odometry)
    assert odometry["method"] == "auto"
    out = tmp_path / "own"

    def run() -> dict:
        return import_scan_folder(
            folder, out, progress=False, pose_drive=drive_poser(odometry, out, progress=False)
        )

    summary = run()
    assert summary["poses"].startswith("registration odometry")
    assert summary["posed"]["first"] == 1 and sum(summary["posed"].values()) == len(truth)
    assert summary["posed"]["untrusted"] == 0
    estimate = KittiOdometry(out)[0].lidar_poses
    path = np.linalg.norm(np.diff(truth[:, :3, 3], axis=0), axis=1).sum()
    error = np.linalg.norm(estimate[:, :3, 3] - truth[:, :3, 3], axis=1)
    assert error.max() < 0.01 * path, (error.max(), path)

    # a killed import runs again: every edge comes from the journal, none is registered again
    manifest = out / "import.json"
    manifest.write_text(json.dumps({**json.loads(manifest.read_text()), "complete": False}))

    def no_registration(*args, **kwargs):
        raise AssertionError("an edge in the journal was registered again")

    monkeypatch.setattr(DFGATRegistration, "pose", no_registration)
    again = run()
    assert not again["reused"]
    np.testing.assert_array_equal(KittiOdometry(out)[0].lidar_poses, estimate)


def test_an_icp_that_slides_off_the_registration_is_not_taken(monkeypatch):
    """A 16-beam sensor's rings snap onto the rings of the scan before, as if it had not moved (a
    synthetic VLP-16 drive: DFGAT 3 cm off, its ICP 3.6 m off, with fitness 0.46): past 0.5 m or 2 deg
    from the registration's pose, ICP's pose is not taken and the registration's is judged by its fit."""
    import dfgat.pipelines.drive_odometry as drive_odometry
    from dfgat.geometry.se3 import apply
    from dfgat.pipelines.drive_odometry import DriveOdometrySettings, _Window, register_edge
    from dfgat.pipelines.poses import RegistrationResult

    world = np.random.default_rng(1).uniform(-20, 20, (4000, 3))
    truth = _drive_truth(2)
    scans = [apply(invert(pose), world) for pose in truth]
    step = invert(truth[0]) @ truth[1]

    class Registration:
        def describe(self, xyz):
            return xyz

        def match(self, src, ref):
            return None

        def pose(self, matches, src, ref):
            return RegistrationResult(step, 1.0, 0.0, 100, {}, 100, 100)

        def untrusted_reasons(self, result, src_xyz, ref_xyz):
            return []

    slid = make_transform(np.eye(3), np.zeros(3))  # no motion at all
    monkeypatch.setattr(drive_odometry, "refine_edge", lambda *args: (slid, 0.46))
    registration = Registration()
    edge = register_edge(
        registration, _Window(scans.__getitem__, registration, 2), 1, 0, DriveOdometrySettings()
    )
    np.testing.assert_array_equal(edge.transformation, step)
    assert edge.trusted and edge.icp_fitness > 0.99  # the registration's pose fits the scene exactly
    nudged = step @ make_transform(np.eye(3), np.array([0.1, 0.0, 0.0]))  # a correction ICP may make
    monkeypatch.setattr(drive_odometry, "refine_edge", lambda *args: (nudged, 0.9))
    edge = register_edge(
        registration, _Window(scans.__getitem__, registration, 2), 1, 0, DriveOdometrySettings()
    )
    np.testing.assert_array_equal(edge.transformation, nudged)
