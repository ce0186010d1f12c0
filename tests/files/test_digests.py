"""The digests fingerprints are made of: a file's SHA-1 whatever its size, and a value's SHA-1 that
does not depend on the order its keys were given in."""

from __future__ import annotations

import hashlib

from dfgat.files.digests import file_sha1, json_sha1


def test_a_file_digest_reads_every_block(tmp_path):
    path = tmp_path / "weights.pt"
    data = bytes(range(256)) * 9000  # 2.3 MB: three reads of 1 MiB
    path.write_bytes(data)
    assert file_sha1(path) == hashlib.sha1(data).hexdigest()
    path.write_bytes(data[:-1] + b"\0")
    assert file_sha1(path) != hashlib.sha1(data).hexdigest()


def test_a_value_digest_ignores_key_order_and_sees_every_value():
    first = json_sha1({"splits": {"train": [0, 1]}, "distance": 10.0}, 12)
    assert first == json_sha1({"distance": 10.0, "splits": {"train": [0, 1]}}, 12)
    assert len(first) == 12 and first != json_sha1({"splits": {"train": [0, 2]}, "distance": 10.0}, 12)
