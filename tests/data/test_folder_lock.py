"""One writer per folder: a second synth, pairs or eval run into a folder in use fails fast by name."""

import os

import pytest

from dfgat.data.folder_lock import FolderInUseError, folder_lock
from dfgat.data.pairs import PairProtocol, build_pair_lists
from dfgat.data.synthetic.generate import generate_dataset
from dfgat.data.synthetic.sensors import HDL64_CONFIG


def test_a_second_writer_is_refused_with_the_holder_named_and_the_lock_goes_with_the_run(tmp_path):
    with folder_lock(tmp_path / "run", "dfgat-eval"):
        with pytest.raises(FolderInUseError, match=rf"run: in use by dfgat-eval \(pid {os.getpid()}"):
            with folder_lock(tmp_path / "run", "dfgat-eval"):
                pass
    # released at the end of the block, also after an error inside it
    with pytest.raises(RuntimeError, match="the run failed"):
        with folder_lock(tmp_path / "run", "first"):
            raise RuntimeError("the run failed")
    with folder_lock(tmp_path / "run", "second"):
        pass


def test_synth_and_pairs_refuse_a_folder_another_run_writes(tmp_path):
    with folder_lock(tmp_path / "data", "dfgat-synth"):
        with pytest.raises(FolderInUseError, match="data: in use by dfgat-synth"):
            generate_dataset(tmp_path / "data", [0], 2, seed=0, sensor_cfg=HDL64_CONFIG, progress=False)
    assert not (tmp_path / "data" / "sequences").exists()  # nothing written by the refused run
    protocol = PairProtocol(name="standard", splits={"test": [0]})
    with folder_lock(tmp_path / "pairs", "dfgat-pairs"):
        with pytest.raises(FolderInUseError, match="pairs: in use by dfgat-pairs"):
            build_pair_lists(tmp_path / "data", protocol, tmp_path / "pairs", progress=False)


def test_extract_refuses_a_cache_folder_another_extraction_writes(tmp_path):
    from dfgat.models.backbone import KPConvBackbone
    from dfgat.pipelines.training_cache import ExtractionSettings, build_cache

    checkpoint = tmp_path / "backbone.pt"
    checkpoint.write_bytes(b"not read: the lock is taken first")
    with folder_lock(tmp_path / "cache", "dfgat-extract"):
        with pytest.raises(FolderInUseError, match="cache: in use by dfgat-extract"):
            build_cache(
                dataset_root=tmp_path / "data",
                pair_lists={},
                backbone=KPConvBackbone(num_levels=2),
                checkpoint_path=checkpoint,
                cache_dir=tmp_path / "cache",
                settings=ExtractionSettings(),
                headings={"train": 1},
                protocol_fingerprint="x",
                progress=False,
            )
    assert sorted(p.name for p in (tmp_path / "cache").iterdir()) == [".dfgat.lock"]  # nothing written
