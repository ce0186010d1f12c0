"""`dfgat-register --drive`: a recording (written here from a synthetic drive) imported and registered
end to end, poses in KITTI and TUM formats with the recording's stamps, a map, a rerun that reuses
its work; and the export that wrote the recording reads back through the recording readers."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dfgat.cli.register import main as register_main
from dfgat.data.kitti import KittiOdometry, read_poses
from dfgat.data.recording_export import START_NS, export_drive
from dfgat.data.recordings import open_recording
from dfgat.geometry.se3 import invert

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
