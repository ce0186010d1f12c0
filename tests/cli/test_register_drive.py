"""`dfgat-register --drive`: a recording (written here from a synthetic drive) imported and registered
end to end, poses in KITTI and TUM formats with the recording's stamps, a map, a rerun that reuses
its work; and the export that wrote the recording reads back through the recording readers."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from dfgat.cli.register import main as register_main
from dfgat.data.kitti import KittiOdometry, read_poses
from dfgat.data.recording_export import START_NS, export_drive
from dfgat.data.recordings import open_recording
from dfgat.geometry.se3 import invert
from helpers.paths import every_file

pytest.importorskip("rosbags", reason="pip install 'dfgat[recordings]'")

EVERY = 6  # 4 scans of a 24-scan synthetic drive, about 5 m apart


@pytest.mark.parametrize(
    "kind, name", [("rosbag2", "drive_bag"), ("rosbag1", "drive.bag"), ("mcap", "drive.mcap")]
)
def test_an_exported_drive_reads_back_scan_for_scan_with_its_stamps(synthetic_mini, tmp_path, kind, name):
    pytest.importorskip("mcap_ros2", reason="pip install 'dfgat[recordings]'")
    drive = KittiOdometry(synthetic_mini)[1]
    written = export_drive(drive.directory, tmp_path / name, kind, topic="/lidar/points", every=EVERY)
    recording = open_recording(tmp_path / name)
    assert (recording.kind, recording.topic, len(recording)) == (kind, "/lidar/points", written["scans"])
    for scan, frame in zip(recording, written["frames"]):
        original = drive.read_scan(frame)
        np.testing.assert_array_equal(scan.xyz, original.xyz)
        np.testing.assert_array_equal(scan.intensity, original.intensity)
        assert scan.stamp_ns == START_NS + round(drive.times[frame] * 1e9)
    with pytest.raises(FileExistsError, match=name):
        export_drive(drive.directory, tmp_path / name, kind)


def test_register_drive_of_a_bag_writes_kitti_and_tum_poses_a_map_and_resumes(
    synthetic_mini, tmp_path, capsys
):
    drive = KittiOdometry(synthetic_mini)[1]
    written = export_drive(drive.directory, tmp_path / "drive_bag", "rosbag2", every=EVERY)
    out = tmp_path / "registered"
    assert register_main(["--drive", str(tmp_path / "drive_bag"), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "4 scans posed (registration odometry)" in printed, printed
    assert re.search(r"posed in \d+ s \(\d+\.\d\d scans a second\)", printed), printed

    frames = written["frames"]
    truth = invert(drive.lidar_poses[frames[0]]) @ drive.lidar_poses[frames]
    kitti = read_poses(out / "poses_kitti.txt")
    path = np.linalg.norm(np.diff(truth[:, :3, 3], axis=0), axis=1).sum()
    assert np.linalg.norm(kitti[:, :3, 3] - truth[:, :3, 3], axis=1).max() < 0.01 * path
    tum = np.loadtxt(out / "poses_tum.txt")
    stamps = [START_NS + round(drive.times[f] * 1e9) for f in frames]
    np.testing.assert_allclose(tum[:, 0], np.array(stamps) / 1e9, rtol=0, atol=1e-6)
    np.testing.assert_allclose(tum[:, 1:4], kitti[:, :3, 3], atol=1e-9)
    assert (out / "map.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["posed"]["consecutive"] + summary["posed"]["skip"] == 3
    assert summary["registration"]["loops"] == {"candidates": 0, "verified": 0, "kept": 0}  # no revisit
    # the map: every scan placed with its pose, voxelised at 0.2 m (no two points in one voxel)
    import open3d as o3d

    from dfgat.geometry.se3 import apply

    mapped = np.asarray(o3d.io.read_point_cloud(str(out / "map.ply")).points)
    scan = apply(kitti[2], drive.read_scan(frames[2]).xyz.astype(np.float64))
    nearest = o3d.geometry.KDTreeFlann(o3d.geometry.PointCloud(o3d.utility.Vector3dVector(mapped)))
    gaps = [np.sqrt(nearest.search_knn_vector_3d(p, 1)[2][0]) for p in scan[::97]]
    assert (
        len(mapped) > 1000 and np.median(gaps) < 0.2 and summary["outputs"]["map.ply"] == str(out / "map.ply")
    )
    raw = sum(len(drive.read_scan(f).xyz) for f in frames)
    assert len(mapped) < 0.5 * raw  # voxelised, not every point of every scan

    # a second run reuses the import and its edges and writes the same poses
    before = (out / "poses_kitti.txt").read_bytes()
    assert register_main(["--drive", str(tmp_path / "drive_bag"), "--out", str(out)]) == 0
    assert (out / "poses_kitti.txt").read_bytes() == before


def test_register_drive_refuses_what_it_cannot_do_in_one_line(tmp_path, capsys):
    for argv, expected in (
        (["--drive", str(tmp_path)], "--drive needs --out DIR"),
        (["a.bin", "--drive", str(tmp_path), "--out", str(tmp_path / "o")], "give it no SRC REF"),
        (["--drive", str(tmp_path / "nothing.mcap"), "--out", str(tmp_path / "o")], "nothing.mcap"),
        ([], "give two scans (SRC REF), or a whole drive"),
    ):
        assert register_main(argv) == 2
        error = capsys.readouterr().err
        assert error.startswith("dfgat-register: error: ") and error.count("\n") == 1, error
        assert expected in error, error


@pytest.mark.parametrize("flags, enabled", [([], True), (["--no-loops"], False)])
def test_loop_closures_are_on_for_a_drive_unless_no_loops_says_otherwise(
    flags, enabled, tmp_path, monkeypatch
):
    import dfgat.workflow.drive as drive_workflow

    seen = {}

    def register_whole_drive(source, out, odometry, **kwargs):
        seen.update(odometry["registration"]["loops"])
        raise ValueError("stop here")

    monkeypatch.setattr(drive_workflow, "register_whole_drive", register_whole_drive)
    assert register_main(["--drive", str(tmp_path), "--out", str(tmp_path / "o"), *flags]) == 2
    assert seen["enabled"] is enabled and seen["radius_m"] == 10.0 and seen["min_travel_m"] == 40.0


def _one_error_line(capsys, expected: str) -> None:
    """The refusal is stderr's one line after the progress bars (tqdm's carriage returns)."""
    error = capsys.readouterr().err.split("\r")[-1].splitlines()
    assert error[-1].startswith("dfgat-register: error: ") and len(error) <= 2, error
    assert expected in error[-1], error


def test_register_drive_keeps_the_users_files_and_its_folder_as_it_found_them(
    synthetic_mini, tmp_path, capsys
):
    from dfgat.data.folder_lock import folder_lock

    drive = KittiOdometry(synthetic_mini)[1]
    export_drive(drive.directory, tmp_path / "drive.mcap", "mcap", every=EVERY)
    # the user's own outputs of these names: kept, and nothing else written, unless --force
    out = tmp_path / "mine"
    out.mkdir()
    for name in ("poses_kitti.txt", "poses_tum.txt", "summary.json"):
        (out / name).write_text(f"the user's own {name}\n")
    before = every_file(out)
    assert register_main(["--drive", str(tmp_path / "drive.mcap"), "--out", str(out)]) == 2
    _one_error_line(
        capsys, "poses_kitti.txt, poses_tum.txt, summary.json, not written by a dfgat-register --drive"
    )
    assert every_file(out) == before
    # a CUDA device that is not there: refused before any import
    if not __import__("torch").cuda.is_available():
        fresh = tmp_path / "fresh"
        assert (
            register_main(["--drive", str(tmp_path / "drive.mcap"), "--out", str(fresh), "--device", "cuda"])
            == 2
        )
        _one_error_line(capsys, "device='cuda': this torch build sees no CUDA GPU")
        assert not fresh.exists()
    # a second run on a folder another run holds: one line naming the holder, nothing touched
    held = tmp_path / "held"
    with folder_lock(held, "dfgat-register --drive"):
        assert register_main(["--drive", str(tmp_path / "drive.mcap"), "--out", str(held)]) == 2
        _one_error_line(capsys, "in use by dfgat-register --drive")
        assert sorted(p.name for p in held.iterdir()) == [".dfgat.lock"]
    # a drive refused half-way (a scan without points): no folder left behind
    broken = tmp_path / "broken"
    broken.mkdir()
    for k, points in enumerate(
        (drive.read_scan(0).xyz, np.zeros((0, 3), np.float32), drive.read_scan(6).xyz)
    ):
        np.save(broken / f"{k:03d}.npy", points)
    refused = tmp_path / "refused"
    assert register_main(["--drive", str(broken), "--out", str(refused)]) == 2
    _one_error_line(capsys, "scan 1 of")
    assert not refused.exists()


def test_a_drive_of_random_points_ends_with_status_3_and_says_so(tmp_path, capsys):
    """No structure to match: every edge fails the trust rule, and the run may not end as a success."""
    folder = tmp_path / "noise"
    folder.mkdir()
    rng = np.random.default_rng(0)
    for k in range(4):
        np.save(folder / f"{k:03d}.npy", rng.uniform(-30, 30, (4000, 3)).astype(np.float32))
    out = tmp_path / "out"
    assert register_main(["--drive", str(folder), "--out", str(out), "--odometry", "registration"]) == 3
    error = capsys.readouterr().err.split("\r")[-1]
    assert "3 of 4 scans posed by an edge that cannot be trusted" in error, error
    summary = json.loads((out / "summary.json").read_text())
    assert summary["trusted"] is False and summary["posed"]["untrusted"] == 3


def test_a_deterministic_drive_resumed_from_its_journal_writes_the_same_bytes(
    synthetic_mini, tmp_path, capsys
):
    drive = KittiOdometry(synthetic_mini)[1]
    export_drive(drive.directory, tmp_path / "drive.mcap", "mcap", every=EVERY)
    clean, resumed = tmp_path / "clean", tmp_path / "resumed"
    for out in (clean, resumed):
        assert (
            register_main(["--drive", str(tmp_path / "drive.mcap"), "--out", str(out), "--deterministic"])
            == 0
        )
    # the second cut short: its last edges and its poses gone, as a kill would leave it
    journal = resumed / "kitti" / "odometry" / "edges.jsonl"
    lines = journal.read_text().splitlines(keepends=True)
    assert len(lines) > 3
    journal.write_text("".join(lines[:3]))
    manifest = json.loads((resumed / "kitti" / "import.json").read_text())
    (resumed / "kitti" / "import.json").write_text(json.dumps({**manifest, "complete": False}))
    (resumed / "kitti" / "poses" / "00.txt").unlink()
    assert (
        register_main(["--drive", str(tmp_path / "drive.mcap"), "--out", str(resumed), "--deterministic"])
        == 0
    )
    assert len(journal.read_text().splitlines()) == len(lines)  # the missing edges registered again
    for name in ("poses_kitti.txt", "poses_tum.txt"):
        assert (resumed / name).read_bytes() == (clean / name).read_bytes(), name
    capsys.readouterr()
    assert (
        register_main(
            [
                "--drive",
                str(tmp_path / "drive.mcap"),
                "--out",
                str(tmp_path / "k"),
                "--odometry",
                "auto",
                "--deterministic",
            ]
        )
        == 2
    )
    _one_error_line(capsys, "--deterministic with --odometry auto: only registration odometry repeats")
