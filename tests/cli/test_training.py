"""The fit-then-test loop's checks before any work."""

from __future__ import annotations

import pytest

from dfgat.checkpoints import CheckpointError
from dfgat.workflow.training import check_checkpoint


def test_training_refuses_a_corrupt_checkpoint_before_any_work(tmp_path):
    (tmp_path / "last.ckpt").write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(CheckpointError, match=r"ckpt_path=.*last\.ckpt: not a readable checkpoint"):
        check_checkpoint(str(tmp_path / "last.ckpt"))
    with pytest.raises(CheckpointError, match=r"ckpt_path=.*gone\.ckpt: no such checkpoint"):
        check_checkpoint(str(tmp_path / "gone.ckpt"))
    assert check_checkpoint(None) is None
