"""An Ouster .pcap (with its sensor metadata .json) as a recording (dfgat.data.recordings): KISS-ICP's
Ouster reader over the Ouster SDK, each scan's returned points with their reflectivity and stamp."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from dfgat.data.recordings import (
    OUSTER_INSTALL_HINT,
    RecordedScan,
    Recording,
    RecordingError,
    missing_package,
    start_reader_checked,
)


class _ScanKeepingSource:
    """Stands in for the ouster-sdk source inside KISS-ICP's Ouster reader and keeps the last scan it
    handed out: the reader returns the points alone, the stamp and reflectivity are read from that scan."""

    def __init__(self, source: Any) -> None:
        self.source = source
        self.last_scan: Any = None

    def __len__(self) -> int:
        return len(self.source)

    def __getitem__(self, index: int) -> Any:
        self.last_scan = self.source[index]
        return self.last_scan

    def __getattr__(self, name: str) -> Any:
        return getattr(self.source, name)


def _read_ouster_scan(reader: Any, index: int) -> RecordedScan:
    from ouster.sdk import client

    xyz, _ = reader[index]
    scan = reader._source.last_scan
    xyz = np.asarray(xyz, dtype=np.float32)
    finite = np.isfinite(xyz).all(axis=1)
    intensity = None
    if client.ChanField.REFLECTIVITY in list(scan.fields):
        # the points are the columns with a return (range != 0), in row-major order, as the reader keeps them
        returned = scan.field(client.ChanField.RANGE) != 0
        intensity = np.asarray(scan.field(client.ChanField.REFLECTIVITY)[returned], dtype=np.float32)[finite]
    return RecordedScan(
        xyz=np.ascontiguousarray(xyz[finite]), intensity=intensity, stamp_ns=int(scan.timestamp[0])
    )


def open_ouster(path: Path, meta: str | Path | None) -> Recording:
    try:
        from ouster.sdk import client, open_source  # noqa: F401  (KISS-ICP's reader needs both)
    except ImportError as error:
        raise missing_package(path, "ouster", error, OUSTER_INSTALL_HINT) from error
    from kiss_icp.datasets.ouster import OusterDataloader

    meta_path = Path(meta).expanduser() if meta else None
    if meta_path is not None and not meta_path.is_file():
        raise RecordingError(f"{meta_path}: no such sensor metadata file (data.meta, for {path})")

    def start_reader() -> Any:
        reader = OusterDataloader(str(path), meta=str(meta_path) if meta_path else None)
        reader._source = _ScanKeepingSource(reader._source)
        return reader

    errors = (RuntimeError, OSError, AssertionError)
    try:
        reader = start_reader_checked(path, "ouster", start_reader, errors)
    except RecordingError as error:
        raise RecordingError(
            f"{error} (with {meta_path or 'the .json the Ouster SDK found beside it'}; give the sensor "
            "metadata recorded with it: data.meta=<file>.json)"
        ) from error.__cause__
    files = [path] + ([meta_path] if meta_path else [])
    # random access by scan index: the one indexed reader serves every iteration
    return Recording(
        path, "ouster", None, len(reader), files, lambda: reader, _read_ouster_scan, (*errors, IndexError)
    )
