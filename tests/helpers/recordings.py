"""Small LiDAR recordings for the tests: synthetic scans written as a ROS 2 bag, a ROS 1 bag and an
MCAP file, each a PointCloud2 of float32 fields x, y, z, intensity and t (per-point time), 20 bytes a
point, stamped with known sensor times (the bag receive times are different on purpose)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

POINT_STEP = 20  # x, y, z, intensity, t: five float32
FIELD_NAMES = ("x", "y", "z", "intensity", "t")
FLOAT32 = 7  # sensor_msgs/msg/PointField.FLOAT32
RECEIVE_DELAY_NS = 37_000_000  # a bag's receive time lags the sensor stamp


@dataclass
class SyntheticScan:
    """xyz: (N, 3) float32; intensity, t: (N,) float32; stamp_ns: the sensor stamp."""

    xyz: np.ndarray
    intensity: np.ndarray
    t: np.ndarray
    stamp_ns: int

    def data(self) -> np.ndarray:
        """The PointCloud2 payload: (N * 20,) uint8, little-endian float32 rows."""
        rows = np.column_stack([self.xyz, self.intensity, self.t]).astype("<f4")
        return np.frombuffer(rows.tobytes(), dtype=np.uint8)


def synthetic_scans(count: int = 4, points: int = 300, seed: int = 0) -> list[SyntheticScan]:
    """`count` scans of `points` random points each, 0.1 s apart (not a multiple of a second, so
    seconds and nanoseconds both count) from a stamp in 2024."""
    rng = np.random.default_rng(seed)
    start_ns = 1_718_000_000_123_456_789
    return [
        SyntheticScan(
            xyz=rng.uniform(-20.0, 20.0, (points, 3)).astype(np.float32),
            intensity=rng.uniform(0.0, 1.0, points).astype(np.float32),
            t=np.linspace(0.0, 0.1, points, endpoint=False, dtype=np.float32),
            stamp_ns=start_ns + index * 100_000_007,
        )
        for index in range(count)
    ]


def _declared_fields(intensity: bool) -> list[tuple[int, str]]:
    """(offset, name) of the fields a message declares; without intensity its 4 bytes are padding."""
    return [(4 * k, name) for k, name in enumerate(FIELD_NAMES) if intensity or name != "intensity"]


def _point_cloud2(typestore, scan: SyntheticScan, ros1: bool, intensity: bool):
    types = typestore.types
    stamp = types["builtin_interfaces/msg/Time"](sec=scan.stamp_ns // 10**9, nanosec=scan.stamp_ns % 10**9)
    header_fields = {"stamp": stamp, "frame_id": "lidar"}
    if ros1:
        header_fields["seq"] = 0
    fields = [
        types["sensor_msgs/msg/PointField"](name=name, offset=offset, datatype=FLOAT32, count=1)
        for offset, name in _declared_fields(intensity)
    ]
    return types["sensor_msgs/msg/PointCloud2"](
        header=types["std_msgs/msg/Header"](**header_fields),
        height=1,
        width=len(scan.xyz),
        fields=fields,
        is_bigendian=False,
        point_step=POINT_STEP,
        row_step=POINT_STEP * len(scan.xyz),
        data=scan.data(),
        is_dense=True,
    )


def write_rosbag2(
    path: Path,
    topics: dict[str, list[SyntheticScan]],
    strings: dict[str, list[str]] | None = None,
    intensity: bool = True,
) -> Path:
    """A ROS 2 bag folder (sqlite3) with one PointCloud2 topic per entry of `topics` (their clouds
    without an intensity field unless `intensity`) and, optionally, std_msgs/msg/String topics."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    typestore = get_typestore(Stores.ROS2_HUMBLE)
    with Writer(path, version=8) as writer:
        _write_all(writer, typestore, topics, strings or {}, ros1=False, intensity=intensity)
    return path


def write_rosbag1(
    path: Path,
    topics: dict[str, list[SyntheticScan]],
    strings: dict[str, list[str]] | None = None,
    intensity: bool = True,
) -> Path:
    """A ROS 1 .bag file, like write_rosbag2."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    typestore = get_typestore(Stores.ROS1_NOETIC)
    with Writer(path) as writer:
        _write_all(writer, typestore, topics, strings or {}, ros1=True, intensity=intensity)
    return path


def _write_all(writer, typestore, topics, strings, ros1: bool, intensity: bool) -> None:
    serialize = typestore.serialize_ros1 if ros1 else typestore.serialize_cdr
    for topic, scans in topics.items():
        connection = writer.add_connection(topic, "sensor_msgs/msg/PointCloud2", typestore=typestore)
        for scan in scans:
            message = _point_cloud2(typestore, scan, ros1=ros1, intensity=intensity)
            writer.write(
                connection, scan.stamp_ns + RECEIVE_DELAY_NS, serialize(message, message.__msgtype__)
            )
    for topic, texts in strings.items():
        connection = writer.add_connection(topic, "std_msgs/msg/String", typestore=typestore)
        for k, text in enumerate(texts):
            message = typestore.types["std_msgs/msg/String"](data=text)
            writer.write(connection, 1_000 + k, serialize(message, message.__msgtype__))


# the ROS 2 message definitions MCAP's ros2msg schema concatenates (the type, then each dependency)
POINT_CLOUD2_SCHEMA = """std_msgs/Header header
uint32 height
uint32 width
PointField[] fields
bool is_bigendian
uint32 point_step
uint32 row_step
uint8[] data
bool is_dense
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
================================================================================
MSG: sensor_msgs/PointField
uint8 INT8    = 1
uint8 UINT8   = 2
uint8 INT16   = 3
uint8 UINT16  = 4
uint8 INT32   = 5
uint8 UINT32  = 6
uint8 FLOAT32 = 7
uint8 FLOAT64 = 8
string name
uint32 offset
uint8  datatype
uint32 count
"""
STRING_SCHEMA = "string data\n"


def write_mcap(
    path: Path,
    topics: dict[str, list[SyntheticScan]],
    strings: dict[str, list[str]] | None = None,
    intensity: bool = True,
) -> Path:
    """An MCAP file (ROS 2 profile, cdr), like write_rosbag2."""
    from mcap_ros2.writer import Writer

    with open(path, "wb") as stream:
        writer = Writer(stream)
        cloud_schema = writer.register_msgdef("sensor_msgs/msg/PointCloud2", POINT_CLOUD2_SCHEMA)
        for topic, scans in topics.items():
            for scan in scans:
                message = {
                    "header": {
                        "stamp": {"sec": scan.stamp_ns // 10**9, "nanosec": scan.stamp_ns % 10**9},
                        "frame_id": "lidar",
                    },
                    "height": 1,
                    "width": len(scan.xyz),
                    "fields": [
                        {"name": name, "offset": offset, "datatype": FLOAT32, "count": 1}
                        for offset, name in _declared_fields(intensity)
                    ],
                    "is_bigendian": False,
                    "point_step": POINT_STEP,
                    "row_step": POINT_STEP * len(scan.xyz),
                    "data": scan.data().tobytes(),
                    "is_dense": True,
                }
                writer.write_message(topic, cloud_schema, message, log_time=scan.stamp_ns + RECEIVE_DELAY_NS)
        if strings:
            string_schema = writer.register_msgdef("std_msgs/msg/String", STRING_SCHEMA)
            for topic, texts in strings.items():
                for k, text in enumerate(texts):
                    writer.write_message(topic, string_schema, {"data": text}, log_time=1_000 + k)
        writer.finish()
    return path


def cut_in_half(path: Path) -> Path:
    """A recording file truncated to its first half, as a copy that stopped mid-way leaves it."""
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    return path


class _FakeOusterScan:
    """What KISS-ICP's Ouster reader and dfgat use of an ouster-sdk LidarScan: h x w columns, a
    RANGE field (0: no return), REFLECTIVITY and per-column timestamps (ns)."""

    def __init__(self, xyz: np.ndarray, reflectivity: np.ndarray, ranges: np.ndarray, stamp_ns: int):
        self.h, self.w = ranges.shape
        self.xyz, self._fields = xyz, {"RANGE": ranges, "REFLECTIVITY": reflectivity}
        self.timestamp = stamp_ns + np.arange(self.w, dtype=np.int64) * 1_000
        self.fields = list(self._fields)

    def field(self, name: str) -> np.ndarray:
        return self._fields[name]


def fake_ouster_sdk(scans: list[SyntheticScan], rows: int = 4) -> dict[str, object]:
    """A stand-in for the ouster-sdk modules (not installable beside dfgat's numpy), to put in
    sys.modules as "ouster" and "ouster.sdk": every scan of `scans` as `rows` x N/rows columns, one in
    seven without a return (RANGE 0), XYZLut giving back the scan's points; `opened` records the
    calls to open_source."""
    from types import ModuleType, SimpleNamespace

    lidar_scans = []
    for scan in scans:
        ranges = np.ones(len(scan.xyz), dtype=np.uint32)
        ranges[::7] = 0
        lidar_scans.append(
            _FakeOusterScan(
                scan.xyz.reshape(rows, -1, 3),
                scan.intensity.reshape(rows, -1),
                ranges.reshape(rows, -1),
                scan.stamp_ns,
            )
        )
    opened: list[tuple[str, list[str]]] = []

    class Source(list):
        metadata = "sensor metadata"

    def open_source(path: str, meta: list[str], index: bool = False) -> Source:
        opened.append((path, list(meta)))
        return Source(lidar_scans)

    client = SimpleNamespace(
        ChanField=SimpleNamespace(RANGE="RANGE", REFLECTIVITY="REFLECTIVITY"),
        XYZLut=lambda metadata: lambda scan: scan.xyz,
    )
    sdk = ModuleType("ouster.sdk")
    sdk.client, sdk.open_source, sdk.opened = client, open_source, opened
    package = ModuleType("ouster")
    package.sdk = sdk
    return {"ouster": package, "ouster.sdk": sdk}
