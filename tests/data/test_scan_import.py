"""Your own drive: a folder of scans (sorted, any format, optional timestamps) becomes a KITTI sequence
with poses from a poses file or from KISS-ICP odometry; pairs whose starting pose is wrong are dropped
and counted, never kept."""

from __future__ import annotations

import json
import shutil

import numpy as np
import open3d as o3d
import pytest
from omegaconf import OmegaConf

from dfgat.data.kitti import KittiOdometry
from dfgat.data.pairs import PairProtocol, build_pair_lists, pair_list_path, read_pair_list
from dfgat.data.pose_files import read_pose_file
from dfgat.data.scan_import import ScanImportError, import_scan_folder
from dfgat.files.settings import SettingsMismatchError
from dfgat.geometry.se3 import invert, make_transform, rotation_about_axes
from helpers.configs import compose_config
from helpers.paths import every_file


def _turn(yaw_deg: float, xyz=(0.0, 0.0, 0.0)) -> np.ndarray:
    return make_transform(rotation_about_axes(0.0, 0.0, np.radians(yaw_deg)), np.array(xyz, dtype=float))


@pytest.fixture(scope="module")
def user_drive(synthetic_mini, tmp_path_factory):
    """Sequence 00 of synthetic_mini as a user would hand it over: scans named scan_1 .. scan_24 in
    mixed formats (.bin, .npy, .pcd), a times.txt, and the true LiDAR poses as a KITTI poses file."""
    drive = KittiOdometry(synthetic_mini)[0]
    folder = tmp_path_factory.mktemp("user_drive")
    for frame in range(len(drive)):
        xyz = drive.read_scan(frame).xyz
        name = folder / f"scan_{frame + 1}"
        if frame % 3 == 0:
            shutil.copy(drive.scan_paths[frame], name.with_suffix(".bin"))
        elif frame % 3 == 1:
            np.save(name.with_suffix(".npy"), xyz)
        else:
            cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz.astype(np.float64)))
            o3d.io.write_point_cloud(str(name.with_suffix(".pcd")), cloud)
    np.savetxt(folder / "times.txt", drive.times)
    truth = invert(drive.lidar_poses[0]) @ drive.lidar_poses
    np.savetxt(folder / "poses_kitti.txt", truth[:, :3, :4].reshape(-1, 12))
    return folder, drive, truth


def test_poses_files_of_each_format_read_the_same_poses(user_drive, tmp_path):
    _, _, truth = user_drive
    kitti = read_pose_file(user_drive[0] / "poses_kitti.txt")
    np.testing.assert_allclose(kitti, truth, atol=1e-9)
    # TUM: timestamp tx ty tz qx qy qz qw, from the rotations' quaternions
    rows = []
    for index, pose in enumerate(truth):
        w = np.sqrt(max(1.0 + np.trace(pose[:3, :3]), 1e-12)) / 2.0
        x = (pose[2, 1] - pose[1, 2]) / (4 * w)
        y = (pose[0, 2] - pose[2, 0]) / (4 * w)
        z = (pose[1, 0] - pose[0, 1]) / (4 * w)
        rows.append([0.1 * index, *pose[:3, 3], x, y, z, w])
    np.savetxt(tmp_path / "poses.tum", rows, header="timestamp tx ty tz qx qy qz qw")
    np.testing.assert_allclose(read_pose_file(tmp_path / "poses.tum"), truth, atol=1e-9)
    # 4x4 rows as CSV with a header line
    header = ",".join(f"r{i}{j}" for i in range(4) for j in range(4))
    np.savetxt(tmp_path / "poses.csv", truth.reshape(-1, 16), delimiter=",", header=header, comments="")
    np.testing.assert_allclose(read_pose_file(tmp_path / "poses.csv"), truth, atol=1e-12)
    # bad rows by line
    (tmp_path / "bad.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 2 0\n")
    with pytest.raises(ScanImportError, match=r"bad.txt:2: the rotation is not a rotation"):
        read_pose_file(tmp_path / "bad.txt")
    (tmp_path / "short.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1\n")
    with pytest.raises(ScanImportError, match=r"short.txt:2: 6 values; expected 12 \(KITTI\)"):
        read_pose_file(tmp_path / "short.txt")
    (tmp_path / "nan.txt").write_text("1 0 0 nan 0 1 0 0 0 0 1 0\n")
    with pytest.raises(ScanImportError, match=r"nan.txt:1: a value is not finite"):
        read_pose_file(tmp_path / "nan.txt")
    with pytest.raises(ScanImportError, match=r"a tum row has 8"):
        read_pose_file(user_drive[0] / "poses_kitti.txt", "tum")


def test_an_imported_drive_reads_as_kitti_resumes_and_refuses_another_source(user_drive, tmp_path):
    folder, drive, truth = user_drive
    out = tmp_path / "own"
    summary = import_scan_folder(folder, out, poses=folder / "poses_kitti.txt", progress=False)
    assert summary["scans"] == len(drive) and not summary["reused"]
    imported = KittiOdometry(out)[0]
    assert len(imported) == len(drive)
    np.testing.assert_allclose(imported.lidar_poses, truth, atol=1e-9)
    np.testing.assert_allclose(imported.times, drive.times)
    for frame in (0, 1, 2):  # .bin, .npy, .pcd: the same points
        np.testing.assert_allclose(imported.read_scan(frame).xyz, drive.read_scan(frame).xyz, atol=1e-5)
    # a killed import resumes: a missing scan is written again, the rest kept
    (out / "import.json").write_text(
        json.dumps({**json.loads((out / "import.json").read_text()), "complete": False})
    )
    (out / "sequences" / "00" / "velodyne" / "000005.bin").unlink()
    again = import_scan_folder(folder, out, poses=folder / "poses_kitti.txt", progress=False)
    assert not again["reused"] and (out / "sequences" / "00" / "velodyne" / "000005.bin").is_file()
    assert import_scan_folder(folder, out, poses=folder / "poses_kitti.txt", progress=False)["reused"]
    with pytest.raises(
        SettingsMismatchError, match=r"holds an import of other scans or settings \(.*pose_format: stored"
    ):
        import_scan_folder(folder, out, poses=folder / "poses_kitti.txt", pose_format="kitti", progress=False)
    # a drive with nothing to pose it is refused before anything is written
    with pytest.raises(ScanImportError, match="no poses file, no ground-truth pairs and no odometry"):
        import_scan_folder(folder, tmp_path / "unposed", progress=False)
    assert not (tmp_path / "unposed" / "import.json").exists()
    # an import by an earlier dfgat (its manifest of another format) is refused with what to do
    manifest = json.loads((out / "import.json").read_text())
    (out / "import.json").write_text(json.dumps({k: v for k, v in manifest.items() if k != "format"}))
    with pytest.raises(
        SettingsMismatchError, match=r"an import by an earlier dfgat .* remove .* import the drive again"
    ):
        import_scan_folder(folder, out, poses=folder / "poses_kitti.txt", progress=False)
    # an unreadable scan is refused by its place in the drive and its name
    broken = tmp_path / "broken"
    shutil.copytree(folder, broken)
    (broken / "scan_8.npy").write_bytes(b"not a numpy file")
    with pytest.raises(ScanImportError, match=r"scan 7 of .*broken: .*scan_8.npy"):
        import_scan_folder(broken, tmp_path / "own2", poses=folder / "poses_kitti.txt", progress=False)
    with pytest.raises(ScanImportError, match="24 scans"):
        np.savetxt(tmp_path / "few.txt", truth[:5, :3, :4].reshape(-1, 12))
        import_scan_folder(folder, tmp_path / "own3", poses=tmp_path / "few.txt", progress=False)


def test_a_pair_whose_starting_pose_is_wrong_is_dropped_and_counted(user_drive, tmp_path):
    folder, drive, truth = user_drive
    corrupted = truth.copy()
    corrupted[12] = corrupted[12] @ _turn(4.0, (1.5, 0.8, 0.0))  # odometry gone wrong at one scan
    np.savetxt(tmp_path / "poses.txt", corrupted[:, :3, :4].reshape(-1, 12))
    out = tmp_path / "own"
    import_scan_folder(folder, out, poses=tmp_path / "poses.txt", progress=False)
    config = OmegaConf.to_container(
        compose_config("pairs", ["data=own", "protocol=own_drive"]).protocol, resolve=True
    )
    protocol = PairProtocol.from_config({**config, "frame_stride": 1, "min_distance": 2.0, "seed": 3})
    summary = build_pair_lists(out, protocol, tmp_path / "pairs", num_workers=1, progress=False)
    pairs = read_pair_list(pair_list_path(tmp_path / "pairs", "all"), protocol=protocol, split="all")
    assert all(12 not in (p.ref_frame, p.src_frame) for p in pairs)  # no pair through the bad pose
    assert summary["all"]["dropped"] >= 1 and set(summary["all"]["dropped_by"]) <= {
        "icp_fitness",
        "icp_correction",
        "overlap",
    }
    # the kept pairs carry the true relative poses (ICP from good starts)
    for pair in pairs[:5]:
        expected = invert(truth[pair.ref_frame]) @ truth[pair.src_frame]
        assert np.linalg.norm(pair.transform[:3, 3] - expected[:3, 3]) < 0.05


def _own_finetune(**changes) -> PairProtocol:
    config = OmegaConf.to_container(
        compose_config("pairs", ["data=own", "protocol=own_finetune"]).protocol, resolve=True
    )
    return PairProtocol.from_config({**config, **changes})


def test_a_time_split_keeps_each_split_inside_its_share_of_the_drive(user_drive, tmp_path):
    folder, drive, truth = user_drive
    out = tmp_path / "own"
    import_scan_folder(folder, out, poses=folder / "poses_kitti.txt", progress=False)
    protocol = _own_finetune(
        min_distance=0.3,
        distance_band_of_median_range=None,
        min_predicted_overlap=0.0,
        icp={"enabled": False},
        min_overlap=0.0,
    )
    summary = build_pair_lists(out, protocol, tmp_path / "pairs", num_workers=1, progress=False)
    frames = {}
    for split, (first, stop) in {"train": (0, 16), "val": (16, 18), "test": (18, 24)}.items():
        assert protocol.frame_range(split, len(drive)) == (first, stop)
        pairs = read_pair_list(pair_list_path(tmp_path / "pairs", split), protocol=protocol, split=split)
        assert len(pairs) == summary[split]["pairs"] > 0
        frames[split] = {f for p in pairs for f in (p.ref_frame, p.src_frame)}
        assert min(frames[split]) >= first and max(frames[split]) < stop, (split, sorted(frames[split]))
        for pair in pairs:  # relative poses of the right frames
            expected = invert(truth[pair.ref_frame]) @ truth[pair.src_frame]
            np.testing.assert_allclose(pair.transform, expected, atol=1e-6)
    assert not frames["train"] & frames["test"]
    with pytest.raises(ValueError, match=r"time_split.test = \[0.5, 0.4\]; expected \[start, end\)"):
        _own_finetune(time_split={"test": [0.5, 0.4]})
    with pytest.raises(ValueError, match=r"time_split names split 'tset'"):
        _own_finetune(time_split={"tset": [0.5, 1.0]})
    # protocols without a time split keep the fingerprint they had before time splits existed
    own_drive = OmegaConf.to_container(
        compose_config("pairs", ["data=own", "protocol=own_drive"]).protocol, resolve=True
    )
    assert "time_split" not in PairProtocol.from_config(own_drive).to_dict()


def test_given_ground_truth_pairs_replace_odometry_and_are_split_by_time(user_drive, tmp_path):
    """A drive whose pairs the user has (a pairs.jsonl of `i j T_i_j`): no odometry runs, the pair lists
    are those pairs within each split's share, and a bad row is refused by line before anything is
    written."""
    folder, drive, truth = user_drive
    rows = []
    for i in range(0, len(drive) - 3, 2):
        j = i + 3
        relative = invert(truth[i]) @ truth[j]
        rows.append(json.dumps({"i": i, "j": j, "T_i_j": relative[:3].reshape(-1).tolist(), "fitness": 0.9}))
    pairs_file = tmp_path / "my_pairs.jsonl"
    pairs_file.write_text("\n".join(rows) + "\n")
    out = tmp_path / "own"
    summary = import_scan_folder(folder, out, pairs=pairs_file, progress=False)
    assert summary["poses"].startswith("none") and summary["given_pairs"] == len(rows)
    assert not (out / "poses" / "00.txt").exists() and (out / "sequences" / "00" / "pairs.jsonl").is_file()
    protocol = _own_finetune(icp={"enabled": False}, min_overlap=0.0)
    build_pair_lists(out, protocol, tmp_path / "pairs", num_workers=1, progress=False)
    kept = {}
    for split in ("train", "val", "test"):
        first, stop = protocol.frame_range(split, len(drive))
        kept[split] = read_pair_list(
            pair_list_path(tmp_path / "pairs", split), protocol=protocol, split=split
        )
        expected = [(i, i + 3) for i in range(0, len(drive) - 3, 2) if i >= first and i + 3 < stop]
        assert [(p.ref_frame, p.src_frame) for p in kept[split]] == expected
        for pair in kept[split]:
            np.testing.assert_allclose(
                pair.transform, invert(truth[pair.ref_frame]) @ truth[pair.src_frame], atol=1e-6
            )
    assert kept["train"] and kept["test"]
    bad = tmp_path / "bad.jsonl"
    bad.write_text(
        rows[0] + "\n" + json.dumps({"i": 2, "j": 99, "T_i_j": np.eye(4)[:3].reshape(-1).tolist()}) + "\n"
    )
    with pytest.raises(
        ScanImportError, match=r"data.pairs: .*bad.jsonl:2: j = 99 but the drive holds 24 scans"
    ):
        import_scan_folder(folder, tmp_path / "own2", pairs=bad, progress=False)
    assert not (tmp_path / "own2" / "sequences").exists()


def test_a_refused_import_leaves_the_folder_as_it_found_it(user_drive, tmp_path):
    """Refused at scan 7, after scans 0-6 were written: a new folder is gone, lock and all; a
    resumed import's folder holds exactly what it held before."""
    folder, drive, truth = user_drive
    broken = tmp_path / "broken"
    shutil.copytree(folder, broken)
    (broken / "scan_8.npy").write_bytes(b"not a numpy file")
    fresh = tmp_path / "fresh"
    with pytest.raises(ScanImportError, match=r"scan 7 of .*scan_8.npy"):
        import_scan_folder(broken, fresh, poses=folder / "poses_kitti.txt", progress=False)
    assert not fresh.exists()
    # a finished import asked to take another source: refused, and the folder holds what it held
    out = tmp_path / "own"
    import_scan_folder(folder, out, poses=folder / "poses_kitti.txt", progress=False)
    before = every_file(out)
    with pytest.raises(SettingsMismatchError, match=r"scan_8.npy: another file"):
        import_scan_folder(broken, out, poses=folder / "poses_kitti.txt", progress=False)
    assert every_file(out) == before


def test_a_source_rewritten_at_the_same_size_is_not_the_import_already_made(user_drive, tmp_path):
    folder, drive, truth = user_drive
    source = tmp_path / "drive"
    shutil.copytree(folder, source)
    out = tmp_path / "own"
    import_scan_folder(source, out, poses=source / "poses_kitti.txt", progress=False)
    first = source / "scan_1.bin"
    rows = np.fromfile(first, dtype="<f4").reshape(-1, 4)
    rows[:, 0] += 3.0  # the same size, the points 3 m along x
    rows.tofile(first)
    with pytest.raises(
        SettingsMismatchError, match=r"other scans or settings \(scans: scan_1.bin: another file"
    ):
        import_scan_folder(source, out, poses=source / "poses_kitti.txt", progress=False)
