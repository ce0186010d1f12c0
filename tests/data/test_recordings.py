"""Recordings as scan sources: ROS 1 / ROS 2 bags, MCAP files and (with a stand-in SDK) Ouster pcaps
read through KISS-ICP's readers give back every point in order with its intensity and the sensor
stamp, import as a KITTI sequence like a folder of scans, and every bad recording is one line that
names the file and what to do."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dfgat.data.recordings import RecordingError, open_recording, recording_kind
from dfgat.data.scan_import import ScanImportError, import_scan_folder
from dfgat.files.content_hash import content_digest
from helpers.configs import CONFIG_DIR
from helpers.recordings import (
    cut_in_half,
    fake_ouster_sdk,
    synthetic_scans,
    write_mcap,
    write_rosbag1,
    write_rosbag2,
)

WRITERS = {
    "rosbag2": lambda folder, topics, **kw: write_rosbag2(folder / "drive", topics, **kw),
    "rosbag1": lambda folder, topics, **kw: write_rosbag1(folder / "drive.bag", topics, **kw),
    "mcap": lambda folder, topics, **kw: write_mcap(folder / "drive.mcap", topics, **kw),
}


def _one_line_naming(error: pytest.ExceptionInfo, path: Path) -> str:
    message = str(error.value)
    assert "\n" not in message and str(path) in message, message
    return message


@pytest.fixture(scope="module")
def scans():
    """Five scans, two points of the second without coordinates (dropped on reading, order kept)."""
    written = synthetic_scans(count=5, points=240)
    written[1].xyz[[3, 100]] = np.nan
    return written


def _finite(scan) -> tuple[np.ndarray, np.ndarray]:
    keep = np.isfinite(scan.xyz).all(axis=1)
    return scan.xyz[keep], scan.intensity[keep]


def test_recordings_are_told_apart_by_name_and_layout(tmp_path):
    (tmp_path / "split").mkdir()
    (tmp_path / "split" / "run_0.bag").touch()
    (tmp_path / "ros2").mkdir()
    (tmp_path / "ros2" / "metadata.yaml").touch()
    (tmp_path / "scans").mkdir()
    (tmp_path / "scans" / "000000.bin").touch()
    kinds = {
        "run.bag": "rosbag1",
        "split": "rosbag1",
        "ros2": "rosbag2",
        "ros2/ros2_0.db3": "rosbag2",
        "run.MCAP": "mcap",
        "os1.pcap": "ouster",
        "scans": None,
        "scan.bin": None,
    }
    assert {name: recording_kind(tmp_path / name) for name in kinds} == kinds


@pytest.mark.parametrize("kind", sorted(WRITERS))
def test_a_recording_reads_back_every_point_with_its_intensity_and_stamp(kind, scans, tmp_path):
    path = WRITERS[kind](tmp_path, {"/points": scans})
    recording = open_recording(path)
    assert (recording.kind, recording.topic, len(recording)) == (kind, "/points", len(scans))
    files = sorted(p for p in path.iterdir()) if path.is_dir() else [path]
    assert recording.files() == files
    read = list(recording)
    assert len(read) == len(scans)
    for got, written in zip(read, scans):
        xyz, intensity = _finite(written)
        assert got.xyz.dtype == np.float32 and got.intensity.dtype == np.float32
        assert np.array_equal(got.xyz, xyz) and np.array_equal(got.intensity, intensity)
        assert got.stamp_ns == written.stamp_ns  # the sensor's stamp, not the bag's receive time
    assert len(read[1]) == 238
    assert [scan.stamp_ns for scan in recording] == [scan.stamp_ns for scan in scans]  # read again


def _identity_poses(path: Path, count: int) -> Path:
    poses = np.tile(np.eye(4)[:3].reshape(1, 12), (count, 1))
    poses[:, 3] = np.arange(count) * 0.5  # a drive forward in x, half a metre a scan
    np.savetxt(path, poses)
    return path


@pytest.mark.parametrize("kind", sorted(WRITERS))
def test_a_recording_imports_as_a_kitti_sequence_and_resumes(kind, scans, tmp_path):
    path = WRITERS[kind](tmp_path, {"/points": scans})
    poses = _identity_poses(tmp_path / "poses.txt", len(scans))
    out = tmp_path / "kitti"
    summary = import_scan_folder(path, out, poses=poses, progress=False)
    assert summary["scans"] == len(scans) and not summary["reused"]
    sequence = out / "sequences" / "00"

    def bins_as_written() -> None:
        for index, written in enumerate(scans):
            rows = np.fromfile(sequence / "velodyne" / f"{index:06d}.bin", dtype="<f4").reshape(-1, 4)
            xyz, intensity = _finite(written)
            assert np.array_equal(rows[:, :3], xyz) and np.array_equal(rows[:, 3], intensity)

    bins_as_written()
    stamps = [scan.stamp_ns for scan in scans]
    assert (sequence / "stamps.txt").read_text().split() == [str(stamp) for stamp in stamps]
    np.testing.assert_allclose(
        np.loadtxt(sequence / "times.txt"), (np.array(stamps) - stamps[0]) / 1e9, rtol=1e-6
    )
    settings = json.loads((out / "import.json").read_text())["settings"]
    assert settings["recording"] == {"kind": kind, "topic": "/points"}
    assert settings["scans"] == [
        [file.name, file.stat().st_size, content_digest(file)] for file in open_recording(path).files()
    ]

    # an import cut short: the scans written are kept (here one made unlike its source), the rest written
    manifest = json.loads((out / "import.json").read_text())
    (out / "import.json").write_text(json.dumps({**manifest, "complete": False}))
    kept = sequence / "velodyne" / "000000.bin"
    kept.write_bytes(np.zeros((3, 4), dtype="<f4").tobytes())
    (sequence / "velodyne" / "000003.bin").unlink()
    (sequence / "stamps.txt").unlink()
    assert not import_scan_folder(path, out, poses=poses, progress=False)["reused"]
    assert kept.stat().st_size == 3 * 16
    rows = np.fromfile(sequence / "velodyne" / "000003.bin", dtype="<f4").reshape(-1, 4)
    assert np.array_equal(rows[:, :3], scans[3].xyz)
    assert (sequence / "stamps.txt").read_text().split() == [str(stamp) for stamp in stamps]
    assert import_scan_folder(path, out, poses=poses, progress=False)["reused"]


def test_a_recording_without_intensity_imports_zeros_and_short_poses_are_refused(scans, tmp_path):
    path = write_rosbag2(tmp_path / "drive", {"/points": scans[:3]}, intensity=False)
    assert next(iter(open_recording(path))).intensity is None
    out = tmp_path / "kitti"
    with pytest.raises(ScanImportError, match=r"p4.txt: 4 poses for the 3 scans of .*drive"):
        import_scan_folder(path, out, poses=_identity_poses(tmp_path / "p4.txt", 4), progress=False)
    out = tmp_path / "kitti_3"
    import_scan_folder(path, out, poses=_identity_poses(tmp_path / "p3.txt", 3), progress=False)
    rows = np.fromfile(out / "sequences" / "00" / "velodyne" / "000002.bin", dtype="<f4").reshape(-1, 4)
    assert np.array_equal(rows[:, :3], scans[2].xyz) and not rows[:, 3].any()


@pytest.mark.parametrize("kind", ["rosbag2", "mcap"])
def test_several_point_cloud_topics_need_data_topic(kind, scans, tmp_path):
    path = WRITERS[kind](tmp_path, {"/front": scans[:2], "/rear": scans[2:]})
    with pytest.raises(RecordingError) as refused:
        open_recording(path)
    message = _one_line_naming(refused, path)
    assert "/front" in message and "/rear" in message and "data.topic=<one of them>" in message
    rear = open_recording(path, topic="/rear")
    assert rear.topic == "/rear" and len(rear) == 3
    assert [scan.stamp_ns for scan in rear] == [scan.stamp_ns for scan in scans[2:]]
    with pytest.raises(RecordingError) as wrong:
        open_recording(path, topic="/top")
    message = _one_line_naming(wrong, path)
    assert "no point-cloud topic /top (data.topic)" in message and "/front, /rear" in message


@pytest.mark.parametrize("kind", sorted(WRITERS))
def test_a_recording_without_point_clouds_is_refused_listing_its_topics(kind, tmp_path):
    path = WRITERS[kind](tmp_path, {}, strings={"/chatter": ["hello", "world"]})
    with pytest.raises(RecordingError) as refused:
        open_recording(path)
    message = _one_line_naming(refused, path)
    assert "no sensor_msgs/msg/PointCloud2 topic" in message
    assert "/chatter (std_msgs/msg/String)" in message


@pytest.mark.parametrize("kind", sorted(WRITERS))
def test_a_truncated_recording_is_refused_naming_the_file(kind, scans, tmp_path):
    path = WRITERS[kind](tmp_path, {"/points": scans})
    cut_in_half(path / "drive.db3" if path.is_dir() else path)
    with pytest.raises(RecordingError) as refused:
        list(open_recording(path))
    assert "truncated or corrupt" in _one_line_naming(refused, path)


def test_a_recording_cut_after_its_index_was_read_is_refused_by_scan(scans, tmp_path, monkeypatch):
    """The index says five messages, the data holds fewer: the scan that is missing is named."""
    path = write_rosbag1(tmp_path / "drive.bag", {"/points": scans})
    recording = open_recording(path)
    monkeypatch.setattr(recording, "_length", len(scans) + 1)
    with pytest.raises(RecordingError, match=r"drive.bag: scan 5 of topic /points cannot be read"):
        list(recording)


@pytest.mark.parametrize(
    ("kind", "module", "hint"),
    [
        ("rosbag1", "rosbags.highlevel", "pip install 'dfgat[recordings]'"),
        ("rosbag2", "rosbags.highlevel", "pip install 'dfgat[recordings]'"),
        ("mcap", "mcap_ros2.reader", "pip install 'dfgat[recordings]'"),
        ("ouster", "ouster.sdk", "pip install ouster-sdk"),
    ],
)
def test_a_missing_package_says_what_to_install(kind, module, hint, scans, tmp_path, monkeypatch):
    if kind == "ouster":
        path = tmp_path / "os1.pcap"
        path.write_bytes(b"\0" * 64)
    else:
        path = WRITERS[kind](tmp_path, {"/points": scans[:2]})
    monkeypatch.setitem(sys.modules, module, None)
    with pytest.raises(RecordingError) as refused:
        open_recording(path)
    assert hint in _one_line_naming(refused, path)


def test_a_kiss_icp_reader_that_exits_becomes_a_recording_error(scans, tmp_path, monkeypatch):
    from kiss_icp.datasets.rosbag import RosbagDataset

    path = write_rosbag2(tmp_path / "drive", {"/points": scans[:2]})

    def exits(self, *args, **kwargs):
        print("[ERROR] something KISS-ICP did not like")
        sys.exit(1)

    monkeypatch.setattr(RosbagDataset, "__init__", exits)
    with pytest.raises(RecordingError) as refused:
        list(open_recording(path))
    assert "stopped (exit status 1;" in _one_line_naming(refused, path)


def test_an_ouster_pcap_reads_through_kiss_icps_reader(scans, tmp_path, monkeypatch):
    clean = synthetic_scans(count=3, points=240, seed=1)
    for name, module in fake_ouster_sdk(clean).items():
        monkeypatch.setitem(sys.modules, name, module)
    pcap, meta = tmp_path / "os1.pcap", tmp_path / "os1.json"
    pcap.write_bytes(b"\0" * 64)
    meta.write_text("{}")
    recording = open_recording(pcap, meta=meta)
    assert (recording.kind, recording.topic, len(recording)) == ("ouster", None, 3)
    assert sys.modules["ouster.sdk"].opened == [(str(pcap), [str(meta)])]
    assert recording.files() == [pcap, meta]
    for got, written in zip(recording, clean):
        returned = np.arange(len(written.xyz)) % 7 != 0  # the stand-in's points with a return
        assert np.array_equal(got.xyz, written.xyz[returned])
        assert np.array_equal(got.intensity, written.intensity[returned])
        assert got.stamp_ns == written.stamp_ns
    with pytest.raises(RecordingError, match=r"nowhere.json: no such sensor metadata file \(data.meta"):
        open_recording(pcap, meta=tmp_path / "nowhere.json")


def test_stamps_that_do_not_increase_are_refused_by_scan(tmp_path):
    repeated = synthetic_scans(count=3, points=120)
    repeated[2].stamp_ns = repeated[1].stamp_ns
    path = write_mcap(tmp_path / "drive.mcap", {"/points": repeated})
    with pytest.raises(
        RecordingError, match=r"drive.mcap: scan 2 of topic /points is stamped .* must increase"
    ):
        import_scan_folder(
            path, tmp_path / "kitti", poses=_identity_poses(tmp_path / "p.txt", 3), progress=False
        )


@pytest.mark.parametrize(
    ("recording", "override", "expected"),
    [
        ("truncated", None, "truncated or corrupt"),
        ("two_topics", "data.topic=/top", "no point-cloud topic /top (data.topic)"),
        ("two_topics", None, "data.topic=<one of them>"),
        ("no_point_clouds", None, "no sensor_msgs/msg/PointCloud2 topic"),
        ("no_package", None, "pip install 'dfgat[recordings]'"),
    ],
)
def test_dfgat_pairs_refuses_a_bad_recording_in_one_line(recording, override, expected, scans, tmp_path):
    env = {**os.environ, "HYDRA_FULL_ERROR": "0", "DFGAT_CONFIG_DIR": CONFIG_DIR}
    if recording == "truncated":
        path = cut_in_half(write_mcap(tmp_path / "drive.mcap", {"/points": scans}))
    elif recording == "no_point_clouds":
        path = write_rosbag2(tmp_path / "drive", {}, strings={"/chatter": ["hello", "world"]})
    elif recording == "no_package":  # rosbags shadowed by a package that cannot be imported
        path = write_rosbag2(tmp_path / "drive", {"/points": scans})
        shadow = tmp_path / "shadow" / "rosbags"
        shadow.mkdir(parents=True)
        (shadow / "__init__.py").write_text(
            "raise ModuleNotFoundError(\"No module named 'rosbags'\", name='rosbags')\n"
        )
        env["PYTHONPATH"] = os.pathsep.join([str(tmp_path / "shadow"), env.get("PYTHONPATH", "")])
    else:
        path = write_rosbag2(tmp_path / "drive", {"/front": scans[:2], "/rear": scans[2:]})
    command = [
        sys.executable,
        "-m",
        "dfgat.cli.pairs",
        "data=own",
        f"data.scans={path}",
        "data.drive=x",
        f"paths.data_dir={tmp_path / 'data'}",
        f"hydra.run.dir={tmp_path / 'run'}",
        *([override] if override else []),
    ]
    refused = subprocess.run(command, capture_output=True, text=True, env=env, timeout=120, cwd=tmp_path)
    assert refused.returncode == 2, refused.stderr
    lines = refused.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("dfgat-pairs: error: "), refused.stderr
    assert str(path) in lines[0] and expected in lines[0]
    assert not (tmp_path / "data" / "own" / "x" / "import.json").exists()  # refused before any import


def _overwritten(path: Path, start: int, count: int, seed: int = 0) -> None:
    """`count` bytes of `path` from `start` replaced by random ones: a file damaged in place, its size kept."""
    data = bytearray(path.read_bytes())
    data[start : start + count] = (
        np.random.default_rng(seed).integers(0, 256, count, dtype=np.uint8).tobytes()
    )
    path.write_bytes(bytes(data))


def _compressible_scans() -> list:
    """Scans on a 10 cm grid, so the MCAP writer's zstd chunks compress them (random floats it stores raw)."""
    written = synthetic_scans(count=5, points=2000)
    for scan in written:
        scan.xyz[:] = np.round(scan.xyz, 1)
    return written


def test_an_mcap_damaged_in_place_is_refused_naming_the_scan(tmp_path):
    """Same size, bytes changed inside a zstd chunk: the decompressor's error becomes a RecordingError."""
    path = write_mcap(tmp_path / "drive.mcap", {"/points": _compressible_scans()})
    _overwritten(path, path.stat().st_size // 2, 2000)
    with pytest.raises(RecordingError) as refused:
        list(open_recording(path))
    message = _one_line_naming(refused, path)
    assert "scan 0 of topic /points cannot be read (ZstdError" in message


def test_a_ros2_bag_damaged_in_place_reads_or_is_refused_naming_the_bag(tmp_path):
    """Each 4 KiB page of the .db3 zeroed in turn: every damage either still reads or is one
    RecordingError naming the bag (rosbags reads through apsw, whose errors are not sqlite3's)."""
    path = write_rosbag2(tmp_path / "drive", {"/points": _compressible_scans()})
    database = path / "drive.db3"
    intact = database.read_bytes()
    refused_while_reading = 0
    for start in range(4096, len(intact), 4096):
        database.write_bytes(intact[:start] + bytes(4096) + intact[start + 4096 :])
        try:
            list(open_recording(path))
        except RecordingError as error:
            assert str(path) in str(error) and "\n" not in str(error)
            refused_while_reading += "cannot be read (CorruptError" in str(error)
    assert refused_while_reading > 0  # some pages are met only while the scans are read


def test_a_cloud_whose_data_is_shorter_than_its_width_says_so(tmp_path):
    class Short(type(synthetic_scans(count=1)[0])):
        def data(self):
            return super().data()[:-7]

    written = [Short(**vars(scan)) for scan in synthetic_scans(count=2, points=100)]
    path = write_mcap(tmp_path / "drive.mcap", {"/points": written})
    with pytest.raises(RecordingError) as refused:
        list(open_recording(path))
    message = _one_line_naming(refused, path)
    assert "scan 0 of topic /points cannot be read" in message
    assert "shorter than its width x height x point_step (100 x 1 x 20 = 2000 bytes)" in message


@pytest.mark.parametrize(
    "damage", ["stamps going backwards", "a scan without points", "a point at 3e38", "missing"]
)
def test_a_refused_recording_import_writes_nothing(damage, tmp_path):
    written = synthetic_scans(count=4, points=120)
    if damage == "stamps going backwards":
        written[2].stamp_ns = written[0].stamp_ns
    elif damage == "a scan without points":
        written[3].xyz[:] = np.nan
    elif damage == "a point at 3e38":
        written[2].xyz[5, 0] = 3e38
    path = write_mcap(tmp_path / "drive.mcap", {"/points": written})
    if damage == "missing":
        path.unlink()
    out = tmp_path / "kitti"
    with pytest.raises(RecordingError) as refused:
        import_scan_folder(path, out, poses=_identity_poses(tmp_path / "p.txt", 4), progress=False)
    assert "\n" not in str(refused.value) and "drive.mcap" in str(refused.value)
    assert not out.exists()  # no manifest, no scans, no lock


def test_a_point_with_one_coordinate_missing_or_infinite_is_dropped_on_reading(tmp_path):
    """A driver may leave one axis of a point without a return NaN (z alone) or write an infinite
    coordinate: neither is a point, so each is dropped like the returns that are NaN in every axis,
    and the other points are kept in order with their intensities."""
    written = synthetic_scans(count=1, points=50)
    scan = written[0]
    scan.xyz[5, 2] = np.nan
    scan.xyz[17, 0] = np.inf
    scan.xyz[30, 1] = -np.inf
    got = next(iter(open_recording(write_mcap(tmp_path / "drive.mcap", {"/points": written}))))
    kept = np.setdiff1d(np.arange(50), [5, 17, 30])
    assert np.array_equal(got.xyz, scan.xyz[kept]) and np.array_equal(got.intensity, scan.intensity[kept])
