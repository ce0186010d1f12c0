"""A drive in the KITTI layout written as a recording: a ROS 2 bag folder, a ROS 1 .bag or an .mcap
file with one sensor_msgs/PointCloud2 message per scan (float32 x, y, z, intensity; the header
stamped with the scan's time). For trying the recording route of `data=own` and `dfgat-register
--drive` on a drive whose poses are known, and for handing a synthetic drive to ROS tools.

    python -m dfgat.data.recording_export data/synthetic_mini/sequences/00 drive_bag --every 3
    python -m dfgat.data.recording_export SEQUENCE_DIR drive.mcap --kind mcap --topic /ouster/points

Needs the recordings extra (pip install 'dfgat[recordings]').
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from dfgat.data.kitti import KittiSequence

EXPORT_KINDS = ("rosbag2", "rosbag1", "mcap")
FIELDS = ("x", "y", "z", "intensity")
FLOAT32 = 7  # sensor_msgs/PointField.FLOAT32
POINT_STEP = 4 * len(FIELDS)
# the scans' KITTI times (seconds from the drive's start) are placed after this epoch (2026-01-01)
START_NS = 1_767_225_600 * 10**9

# the ROS 2 definitions an MCAP ros2msg schema concatenates: the type, then each type it uses
_MCAP_SCHEMA = "\n".join(
    [
        "std_msgs/Header header\nuint32 height\nuint32 width\nPointField[] fields\nbool is_bigendian",
        "uint32 point_step\nuint32 row_step\nuint8[] data\nbool is_dense",
        "=" * 80,
        "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id",
        "=" * 80,
        "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec",
        "=" * 80,
        "MSG: sensor_msgs/PointField\nuint8 FLOAT32 = 7\nstring name\nuint32 offset\nuint8 datatype\nuint32 count",
    ]
)


def _payload(xyz: np.ndarray, intensity: np.ndarray | None) -> bytes:
    values = np.zeros(len(xyz)) if intensity is None else intensity
    return np.column_stack([xyz, values]).astype("<f4").tobytes()


def export_drive(
    sequence_dir: str | Path,
    out: str | Path,
    kind: str = "rosbag2",
    topic: str = "/points",
    every: int = 1,
    frame_id: str = "lidar",
) -> dict:
    """Write every `every`-th scan of the KITTI sequence at `sequence_dir` to the recording `out` of
    `kind` (EXPORT_KINDS) on `topic`, stamped START_NS + its KITTI time (0.1 s apart without
    times.txt). -> {"path", "kind", "topic", "scans", "frames": the sequence's frame numbers}."""
    if kind not in EXPORT_KINDS:
        raise ValueError(f"kind={kind!r}: expected one of {', '.join(EXPORT_KINDS)}")
    if every < 1:
        raise ValueError(f"every={every}: expected a whole number >= 1")
    sequence = KittiSequence(Path(sequence_dir))
    out = Path(out)
    if out.exists():
        raise FileExistsError(f"{out}: exists; the export writes a new recording")
    times = sequence.times if len(sequence.times) else np.arange(len(sequence)) * 0.1
    frames = list(range(0, len(sequence), every))
    messages = []
    for frame in frames:
        cloud = sequence.read_scan(frame)
        stamp = START_NS + int(round(float(times[frame]) * 1e9))
        messages.append((stamp, cloud.xyz, cloud.intensity))
    try:
        if kind == "mcap":
            _write_mcap(out, topic, frame_id, messages)
        else:
            _write_bag(out, topic, frame_id, messages, ros1=kind == "rosbag1")
    except ImportError as error:
        raise ValueError(
            f"{out}: writing a {kind} needs pip install 'dfgat[recordings]' ({error})"
        ) from error
    return {"path": str(out), "kind": kind, "topic": topic, "scans": len(frames), "frames": frames}


def _write_bag(out: Path, topic: str, frame_id: str, messages: list, ros1: bool) -> None:
    from rosbags.typesys import Stores, get_typestore

    if ros1:
        from rosbags.rosbag1 import Writer

        typestore = get_typestore(Stores.ROS1_NOETIC)
        writer, serialize = Writer(out), typestore.serialize_ros1
    else:
        from rosbags.rosbag2 import Writer

        typestore = get_typestore(Stores.ROS2_HUMBLE)
        writer, serialize = Writer(out, version=8), typestore.serialize_cdr
    types = typestore.types
    fields = [
        types["sensor_msgs/msg/PointField"](name=name, offset=4 * k, datatype=FLOAT32, count=1)
        for k, name in enumerate(FIELDS)
    ]
    with writer:
        connection = writer.add_connection(topic, "sensor_msgs/msg/PointCloud2", typestore=typestore)
        for sequence_number, (stamp, xyz, intensity) in enumerate(messages):
            header = {
                "stamp": types["builtin_interfaces/msg/Time"](sec=stamp // 10**9, nanosec=stamp % 10**9)
            }
            header["frame_id"] = frame_id
            if ros1:
                header["seq"] = sequence_number
            message = types["sensor_msgs/msg/PointCloud2"](
                header=types["std_msgs/msg/Header"](**header),
                height=1,
                width=len(xyz),
                fields=fields,
                is_bigendian=False,
                point_step=POINT_STEP,
                row_step=POINT_STEP * len(xyz),
                data=np.frombuffer(_payload(xyz, intensity), dtype=np.uint8),
                is_dense=True,
            )
            writer.write(connection, stamp, serialize(message, message.__msgtype__))


def _write_mcap(out: Path, topic: str, frame_id: str, messages: list) -> None:
    from mcap_ros2.writer import Writer

    with open(out, "wb") as stream:
        writer = Writer(stream)
        schema = writer.register_msgdef("sensor_msgs/msg/PointCloud2", _MCAP_SCHEMA)
        for stamp, xyz, intensity in messages:
            message = {
                "header": {"stamp": {"sec": stamp // 10**9, "nanosec": stamp % 10**9}, "frame_id": frame_id},
                "height": 1,
                "width": len(xyz),
                "fields": [
                    {"name": name, "offset": 4 * k, "datatype": FLOAT32, "count": 1}
                    for k, name in enumerate(FIELDS)
                ],
                "is_bigendian": False,
                "point_step": POINT_STEP,
                "row_step": POINT_STEP * len(xyz),
                "data": _payload(xyz, intensity),
                "is_dense": True,
            }
            writer.write_message(topic, schema, message, log_time=stamp, publish_time=stamp)
        writer.finish()


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m dfgat.data.recording_export", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument("sequence", help="a KITTI sequence folder (velodyne/, times.txt)")
    parser.add_argument("out", help="the recording to write (a ROS 2 bag folder, a .bag, an .mcap)")
    parser.add_argument("--kind", choices=EXPORT_KINDS, default=None, help="default: from OUT's name")
    parser.add_argument("--topic", default="/points")
    parser.add_argument("--every", type=int, default=1, help="every n-th scan (keyframes)")
    args = parser.parse_args(argv)
    kind = args.kind or {".bag": "rosbag1", ".mcap": "mcap"}.get(Path(args.out).suffix, "rosbag2")
    try:
        written = export_drive(args.sequence, args.out, kind, args.topic, args.every)
    except (ValueError, OSError) as error:
        print(f"recording_export: error: {error}", file=sys.stderr)
        return 2
    print(
        f"wrote {written['scans']} scans to {written['path']} ({written['kind']}, topic {written['topic']})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
