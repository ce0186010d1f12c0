"""LiDAR recordings as scan sources, read through KISS-ICP's dataset readers (pip install
'dfgat[recordings]'; Ouster needs ouster-sdk as well): one RecordedScan per message of one
point-cloud topic, in message order, with its intensity and its sensor stamp.

    rosbag1   a ROS 1 .bag file, or a folder of .bag files (a split bag)
    rosbag2   a ROS 2 bag folder (the one holding metadata.yaml), or its .db3 file
    mcap      an .mcap file of ROS 2 messages
    ouster    an Ouster .pcap, with the sensor metadata .json recorded beside it (`meta`)

KISS-ICP's readers keep x, y, z only and time a scan by the bag's receive time; each reader's
`read_point_cloud` is therefore replaced by `scan_from_point_cloud2`, which keeps the intensity and
the message's header stamp, so no bag format is parsed here.
"""

from __future__ import annotations

import sqlite3
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from dfgat.data.io import ScanImportError

POINT_CLOUD2 = "sensor_msgs/msg/PointCloud2"
INSTALL_HINT = "pip install 'dfgat[recordings]'"
OUSTER_INSTALL_HINT = "pip install ouster-sdk (a release KISS-ICP's Ouster reader supports)"
KIND_BY_SUFFIX = {".bag": "rosbag1", ".db3": "rosbag2", ".mcap": "mcap", ".pcap": "ouster"}
KIND_LABELS = {
    "rosbag1": "a ROS 1 bag",
    "rosbag2": "a ROS 2 bag",
    "mcap": "an MCAP file",
    "ouster": "an Ouster pcap",
}
# the first of these fields a cloud has is its intensity (Ouster's ROS driver sends both of the first two)
INTENSITY_FIELDS = ("intensity", "reflectivity", "reflectance")
# sensor_msgs/msg/PointField's datatype constants
POINT_FIELD_DATATYPES = {
    "INT8": 1,
    "UINT8": 2,
    "INT16": 3,
    "UINT16": 4,
    "INT32": 5,
    "UINT32": 6,
    "FLOAT32": 7,
    "FLOAT64": 8,
}
# what a damaged message or file raises on the way through a reader, besides the reader's own errors
DAMAGED_DATA_ERRORS: tuple[type[BaseException], ...] = (ValueError, struct.error, EOFError, StopIteration)


def _decoder_errors() -> tuple[type[BaseException], ...]:
    """The errors of the libraries under the readers that meet damaged bytes first: zstandard (a
    corrupt MCAP chunk) and apsw (rosbags reads a ROS 2 .db3 through it, not through sqlite3)."""
    found: list[type[BaseException]] = [sqlite3.DatabaseError]
    try:
        import zstandard

        found.append(zstandard.ZstdError)
    except ImportError:
        pass
    try:
        import apsw

        found.append(apsw.Error)
    except ImportError:
        pass
    return tuple(found)


class RecordingError(ScanImportError):
    """A recording that cannot be read as scans, with the file and what to do."""


def recording_kind(path: str | Path) -> str | None:
    """The kind of recording at `path` (module docstring), or None for anything else (an ordinary
    folder of scans). A file is judged by its extension, so a missing .bag is still a rosbag1."""
    path = Path(path).expanduser()
    if path.is_dir():
        if (path / "metadata.yaml").is_file():
            return "rosbag2"
        if any(child.suffix.lower() == ".bag" and child.is_file() for child in path.iterdir()):
            return "rosbag1"
        return None
    return KIND_BY_SUFFIX.get(path.suffix.lower())


@dataclass
class RecordedScan:
    """One scan of a recording. xyz: (N, 3) float32 in the sensor frame; intensity: (N,) float32, or
    None when the cloud has no intensity field; stamp_ns: the message's header stamp in nanoseconds
    (for an Ouster pcap, the scan's first column timestamp)."""

    xyz: np.ndarray
    intensity: np.ndarray | None
    stamp_ns: int

    def __len__(self) -> int:
        return len(self.xyz)


def _with_typed_fields(msg: Any) -> SimpleNamespace:
    """The PointCloud2 `msg` as KISS-ICP's read_points wants it: that function finds a field's type
    by the PointField constants among the field's instance attributes, and the messages that
    mcap-ros2-support decodes keep those constants on their class, so each field is given them."""
    fields = [
        SimpleNamespace(
            name=field.name,
            offset=field.offset,
            datatype=field.datatype,
            count=field.count,
            **POINT_FIELD_DATATYPES,
        )
        for field in msg.fields
    ]
    return SimpleNamespace(
        fields=fields,
        width=msg.width,
        height=msg.height,
        point_step=msg.point_step,
        is_bigendian=msg.is_bigendian,
        data=msg.data,
    )


def scan_from_point_cloud2(msg: Any) -> RecordedScan:
    """A deserialised sensor_msgs/msg/PointCloud2 -> RecordedScan: x, y, z and the intensity field
    when there is one, points with a non-finite coordinate dropped (the order otherwise kept), the
    header stamp. Raises ValueError when the cloud has no x, y or z field."""
    from kiss_icp.tools.point_cloud2 import read_points

    names = [field.name for field in msg.fields]
    missing = [axis for axis in ("x", "y", "z") if axis not in names]
    if missing:
        raise ValueError(f"the cloud has no {', '.join(missing)} field (its fields: {', '.join(names)})")
    points_needed = int(msg.width) * int(msg.height)
    if len(msg.data) < points_needed * int(msg.point_step):
        raise ValueError(
            f"the cloud's data is {len(msg.data)} bytes, shorter than its width x height x point_step "
            f"({msg.width} x {msg.height} x {msg.point_step} = {points_needed * int(msg.point_step)} bytes)"
        )
    intensity_name = next((name for name in INTENSITY_FIELDS if name in names), None)
    points = read_points(
        _with_typed_fields(msg), field_names=["x", "y", "z", *([intensity_name] if intensity_name else [])]
    )
    xyz = np.column_stack([points["x"], points["y"], points["z"]]).astype(np.float32)
    # organised clouds mark missing returns with NaN in every scan: dropped silently, as KISS-ICP does
    finite = np.isfinite(xyz).all(axis=1)
    intensity = points[intensity_name][finite].astype(np.float32) if intensity_name else None
    stamp = msg.header.stamp
    return RecordedScan(
        xyz=np.ascontiguousarray(xyz[finite]),
        intensity=intensity,
        stamp_ns=int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec),
    )


class Recording:
    """One point-cloud topic of a recording (open_recording): len() scans, iterated in message order
    as RecordedScan; each iteration reads the recording from its start."""

    def __init__(
        self,
        path: Path,
        kind: str,
        topic: str | None,
        length: int,
        files: list[Path],
        start_reader: Callable[[], Any],
        read_scan: Callable[[Any, int], RecordedScan],
        reader_errors: tuple[type[BaseException], ...],
    ) -> None:
        self.path, self.kind, self.topic = path, kind, topic
        self._length, self._files = length, files
        self._start_reader, self._read_scan = start_reader, read_scan
        self._reader_errors = (*reader_errors, *DAMAGED_DATA_ERRORS, *_decoder_errors())

    def __len__(self) -> int:
        return self._length

    def __repr__(self) -> str:
        return (
            f"Recording({str(self.path)!r}, kind={self.kind!r}, topic={self.topic!r}, scans={self._length})"
        )

    def files(self) -> list[Path]:
        """The recording's files (the bag or MCAP file, a split bag's parts, a ROS 2 bag's folder
        files, an Ouster pcap and its metadata): what an import's manifest fingerprints."""
        return list(self._files)

    def _where(self, index: int) -> str:
        return f"{self.path}: scan {index}" + (f" of topic {self.topic}" if self.topic else "")

    def __iter__(self) -> Iterator[RecordedScan]:
        reader = start_reader_checked(self.path, self.kind, self._start_reader, self._reader_errors)
        for index in range(self._length):
            try:
                scan = self._read_scan(reader, index)
            except self._reader_errors as error:
                raise RecordingError(
                    f"{self._where(index)} cannot be read ({_one_line(error)}); is the recording "
                    "truncated or corrupt?"
                ) from error
            yield scan


def _one_line(error: BaseException) -> str:
    text = " ".join(str(error).split())
    return f"{type(error).__name__}: {text}" if text else type(error).__name__


def start_reader_checked(
    path: Path, kind: str, start_reader: Callable[[], Any], errors: tuple[type[BaseException], ...]
) -> Any:
    """KISS-ICP's reader for `path`; its exit on a problem it finds itself (it prints the problem
    and calls sys.exit) becomes a RecordingError."""
    try:
        return start_reader()
    except SystemExit as stopped:
        raise RecordingError(
            f"{path}: KISS-ICP's reader of {KIND_LABELS[kind]} stopped (exit status {stopped.code}; "
            "its message is printed above)"
        ) from None
    except errors as error:
        raise RecordingError(
            f"{path}: cannot be read as {KIND_LABELS[kind]} ({_one_line(error)}); is it truncated or corrupt?"
        ) from error


def missing_package(path: Path, kind: str, error: ImportError, hint: str = INSTALL_HINT) -> RecordingError:
    return RecordingError(
        f"{path}: reading {KIND_LABELS[kind]} needs {error.name or 'a package'} ({_one_line(error)}): {hint}"
    )


def choose_topic(path: Path, topics: dict[str, str], topic: str | None) -> str:
    """The point-cloud topic to read among `topics` ({name: message type}): `topic` when given and
    there, else the only one; every other case refused naming the topics to choose from."""
    clouds = sorted(name for name, msgtype in topics.items() if msgtype == POINT_CLOUD2)
    if not clouds:
        listed = ", ".join(f"{name} ({msgtype})" for name, msgtype in sorted(topics.items())) or "none"
        raise RecordingError(f"{path}: no {POINT_CLOUD2} topic to read scans from (its topics: {listed})")
    if topic is not None and topic not in clouds:
        raise RecordingError(
            f"{path}: no point-cloud topic {topic} (data.topic); its point-cloud topics: {', '.join(clouds)}"
        )
    if topic is None and len(clouds) > 1:
        raise RecordingError(
            f"{path}: {len(clouds)} point-cloud topics ({', '.join(clouds)}); choose one with "
            "data.topic=<one of them>"
        )
    return topic or clouds[0]


def open_recording(path: str | Path, topic: str | None = None, meta: str | Path | None = None) -> Recording:
    """The recording at `path` (module docstring), its topics checked before KISS-ICP's reader is
    made: `topic` picks the point-cloud topic when there are several; `meta` is an Ouster pcap's
    sensor metadata .json (ignored for the other kinds)."""
    path = Path(path).expanduser()
    kind = recording_kind(path)
    if kind is None:
        raise RecordingError(
            f"{path}: not a recording; expected a ROS 1 .bag (or a folder of them), a ROS 2 bag folder "
            "(or its .db3), an .mcap or an Ouster .pcap"
        )
    if not path.exists():
        raise RecordingError(f"{path}: no such recording")
    if kind == "mcap":
        return _open_mcap(path, topic)
    if kind == "ouster":
        from dfgat.data.ouster_pcap import open_ouster  # here: it reads this module's types

        return open_ouster(path, meta)
    return _open_rosbag(path, kind, topic)


def _read_message_scan(reader: Any, index: int) -> RecordedScan:
    return reader[index]  # scan_from_point_cloud2 in place of the reader's read_point_cloud


def _open_rosbag(path: Path, kind: str, topic: str | None) -> Recording:
    try:
        from rosbags.highlevel import AnyReader, AnyReaderError
        from rosbags.rosbag1 import ReaderError as Rosbag1ReaderError
        from rosbags.rosbag2 import ReaderError as Rosbag2ReaderError
        from rosbags.serde import SerdeError
    except ImportError as error:
        raise missing_package(path, kind, error) from error
    try:
        from kiss_icp.datasets.rosbag import RosbagDataset
    except ImportError as error:
        raise missing_package(path, kind, error) from error
    errors = (AnyReaderError, Rosbag1ReaderError, Rosbag2ReaderError, SerdeError, *_decoder_errors())
    # the files KISS-ICP's reader opens: the file itself, else a folder's .bag files, else the ROS 2 folder
    if path.is_file():
        bag_paths, files = [path], [path]
    elif kind == "rosbag1":
        bag_paths = sorted(child for child in path.iterdir() if child.suffix.lower() == ".bag")
        files = bag_paths
    else:
        bag_paths, files = [path], sorted(child for child in path.iterdir() if child.is_file())
    try:
        with AnyReader(bag_paths) as bag:
            infos = bag.topics
            topics = {name: info.msgtype for name, info in infos.items()}
            counts = {name: int(info.msgcount) for name, info in infos.items()}
    except errors as error:
        raise RecordingError(
            f"{path}: cannot be read as {KIND_LABELS[kind]} ({_one_line(error)}); is it truncated or corrupt?"
        ) from error
    chosen = choose_topic(path, topics, topic)

    def start_reader() -> Any:
        reader = RosbagDataset(path, chosen)
        reader.read_point_cloud = scan_from_point_cloud2
        return reader

    return Recording(path, kind, chosen, counts[chosen], files, start_reader, _read_message_scan, errors)


def _open_mcap(path: Path, topic: str | None) -> Recording:
    try:
        import mcap_ros2.reader  # noqa: F401  (KISS-ICP's reader decodes with it)
        from mcap.exceptions import McapError
        from mcap.reader import make_reader
    except ImportError as error:
        raise missing_package(path, "mcap", error) from error
    try:
        from kiss_icp.datasets.mcap import McapDataloader
    except ImportError as error:
        raise missing_package(path, "mcap", error) from error
    errors = (McapError, *_decoder_errors())
    try:
        with path.open("rb") as stream:
            summary = make_reader(stream).get_summary()
    except (*errors, *DAMAGED_DATA_ERRORS) as error:
        raise RecordingError(
            f"{path}: cannot be read as an MCAP file ({_one_line(error)}); is it truncated or corrupt?"
        ) from error
    if summary is None or summary.statistics is None:
        raise RecordingError(
            f"{path}: no summary section with message counts (the file is truncated, or its writer "
            "left the summary out; `mcap recover` rewrites it whole)"
        )
    topics: dict[str, str] = {}
    counts: dict[str, int] = {}
    for channel_id, channel in summary.channels.items():
        schema = summary.schemas.get(channel.schema_id)
        topics[channel.topic] = schema.name if schema is not None else "no schema"
        counts[channel.topic] = counts.get(channel.topic, 0) + int(
            summary.statistics.channel_message_counts.get(channel_id, 0)
        )
    chosen = choose_topic(path, topics, topic)

    def start_reader() -> Any:
        reader = McapDataloader(str(path), chosen)
        reader.read_point_cloud = scan_from_point_cloud2
        return reader

    return Recording(path, "mcap", chosen, counts[chosen], [path], start_reader, _read_message_scan, errors)
