"""Scan folders with their own pairs files: formats, the src -> ref convention, refusals by line."""

import json
from pathlib import Path

import numpy as np
import pytest

from dfgat.data.scan_folders import PairFileError, PairFolderDataset, ScanFolder
from dfgat.geometry.se3 import apply
from helpers.paths import SHARED_REAL

DEV = SHARED_REAL / "dev"


def _rotation_z(degrees: float) -> np.ndarray:
    a = np.radians(degrees)
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])


def _transform(degrees: float, translation) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3], t[:3, 3] = _rotation_z(degrees), translation
    return t


def _drive(folder: Path, num_scans: int = 3, extension: str = ".npy") -> list[np.ndarray]:
    """A drive whose scan k is one cloud seen from pose k: scan j maps into scan i by poses[i]^-1 poses[j]."""
    rng = np.random.default_rng(0)
    world = rng.uniform(-20, 20, size=(500, 3))
    poses = [_transform(10.0 * k, [2.0 * k, 0.5 * k, 0.0]) for k in range(num_scans)]
    (folder / "velodyne").mkdir(parents=True)
    for k, pose in enumerate(poses):
        local = apply(np.linalg.inv(pose), world).astype(np.float32)
        if extension == ".npy":
            np.save(folder / "velodyne" / f"{k:06d}.npy", local)
        else:
            np.column_stack([local, np.zeros(len(local), np.float32)]).tofile(
                folder / "velodyne" / f"{k:06d}.bin"
            )
    return poses


def _relative(poses, i, j) -> np.ndarray:
    return np.linalg.inv(poses[i]) @ poses[j]


def test_jsonl_pairs_map_scan_j_into_scan_i(tmp_path):
    poses = _drive(tmp_path / "drive")
    rows = [
        {"i": 0, "j": 2, "dist": 4.1, "fit03": 0.7, "T_i_j": _relative(poses, 0, 2)[:3].reshape(-1).tolist()},
        {"i": 1, "j": 2, "fitness": 0.2, "T_i_j": _relative(poses, 1, 2)[:3].reshape(-1).tolist()},
    ]
    (tmp_path / "drive" / "pairs.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    folder = ScanFolder(tmp_path / "drive")
    assert [(p.ref_frame, p.src_frame) for p in folder.pairs] == [(0, 2), (1, 2)]
    assert folder.pairs[0].distance == pytest.approx(4.1)
    assert folder.pairs[1].distance == pytest.approx(np.linalg.norm(_relative(poses, 1, 2)[:3, 3]))
    pair = folder.pairs[0]
    src, ref = folder.read_scan(pair.src_frame).xyz, folder.read_scan(pair.ref_frame).xyz
    np.testing.assert_allclose(apply(pair.transform, src.astype(np.float64)), ref, atol=1e-4)
    # the fitness filter keeps pairs at or above it
    dataset = PairFolderDataset(tmp_path / "drive", min_fitness=0.3)
    assert [(p.ref_frame, p.src_frame) for p in dataset.pairs()] == [(0, 2)]


@pytest.mark.parametrize("name,separator,values", [("pairs.csv", ",", 12), ("pairs.tsv", "\t", 16)])
def test_table_pairs_with_header_comments_and_4x4_or_3x4(tmp_path, name, separator, values):
    poses = _drive(tmp_path / "drive", extension=".bin")
    lines = ["# my drive", separator.join(["i", "j"] + [f"t{k}" for k in range(values)]), ""]
    for i, j in ((0, 1), (0, 2)):
        lines.append(
            separator.join(str(v) for v in [i, j, *_relative(poses, i, j)[: values // 4].reshape(-1)])
        )
    (tmp_path / "drive" / name).write_text("\n".join(lines) + "\n")
    pairs = ScanFolder(tmp_path / "drive").pairs
    assert [(p.ref_frame, p.src_frame) for p in pairs] == [(0, 1), (0, 2)]
    np.testing.assert_allclose(pairs[1].transform, _relative(poses, 0, 2), atol=1e-9)


def _write_one(tmp_path: Path, line: str) -> Path:
    _drive(tmp_path / "drive")
    good = json.dumps({"i": 0, "j": 1, "T_i_j": np.eye(4)[:3].reshape(-1).tolist()})
    (tmp_path / "drive" / "pairs.jsonl").write_text(good + "\n" + line + "\n")
    return tmp_path / "drive"


@pytest.mark.parametrize(
    "row,message",
    [
        ({"i": 0, "j": 7, "T_i_j": np.eye(4)[:3].reshape(-1).tolist()}, "j = 7 but"),
        ({"i": 0, "j": 1, "T_i_j": (2 * np.eye(4))[:3].reshape(-1).tolist()}, "not a rigid transform"),
        ({"i": 0, "j": 1, "T_i_j": [float("nan")] + [0.0] * 11}, "NaN"),
        ({"i": 0, "j": 1, "T_i_j": [0.0] * 9}, "9 transform values"),
        ({"i": -1, "j": 1, "T_i_j": np.eye(4)[:3].reshape(-1).tolist()}, "not a scan index"),
        ({"i": 0, "T_i_j": []}, "keys i, j and T_i_j"),
    ],
)
def test_bad_jsonl_rows_are_refused_by_line(tmp_path, row, message):
    folder = _write_one(tmp_path, json.dumps(row))
    with pytest.raises(PairFileError, match=rf"pairs\.jsonl:2: .*{message}"):
        ScanFolder(folder)


def test_bad_table_rows_and_folders_are_refused_by_name(tmp_path):
    _drive(tmp_path / "drive")
    folder = tmp_path / "drive"
    identity = " ".join(str(v) for v in np.eye(4)[:3].reshape(-1))
    (folder / "pairs.csv").write_text(f"0 1 {identity}\n0 1 " + " ".join(["1"] * 5) + "\n")
    with pytest.raises(PairFileError, match=r"pairs\.csv:2: 7 values"):
        ScanFolder(folder)
    (folder / "pairs.csv").write_text(f"0 1 {identity}\n0 one\n")
    with pytest.raises(PairFileError, match=r"pairs\.csv:2: expected numbers"):
        ScanFolder(folder)
    (folder / "pairs.csv").write_text("0 1 " + " ".join(["1"] * 12) + "\n")
    with pytest.raises(PairFileError, match=r"pairs\.csv:1: not a rigid"):
        ScanFolder(folder)
    (folder / "pairs.csv").unlink()
    with pytest.raises(PairFileError, match="no pairs file"):
        ScanFolder(folder)
    with pytest.raises(PairFileError, match="neither it nor a sub-folder"):
        PairFolderDataset(tmp_path)
    with pytest.raises(PairFileError, match="no such folder"):
        PairFolderDataset(tmp_path / "missing")
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "pairs.jsonl").write_text("")
    with pytest.raises(PairFileError, match="no point cloud files"):
        ScanFolder(empty)


def test_a_folder_of_sets_numbers_them_in_name_order_and_thins_evenly(tmp_path):
    for name in ("b_drive", "a_drive"):
        poses = _drive(tmp_path / name, num_scans=5)
        rows = [
            {"i": 0, "j": j, "T_i_j": _relative(poses, 0, j)[:3].reshape(-1).tolist()} for j in range(1, 5)
        ]
        (tmp_path / name / "pairs.jsonl").write_text("\n".join(json.dumps(r) for r in rows))
    dataset = PairFolderDataset(tmp_path, max_pairs_per_set=2)
    assert dataset.set_names == {0: "a_drive", 1: "b_drive"}
    assert [(p.sequence, p.src_frame) for p in dataset.pairs()] == [(0, 1), (0, 4), (1, 1), (1, 4)]


@pytest.mark.skipif(not DEV.is_dir(), reason="../shared/data/real/dev is not beside the checkout")
def test_the_shared_real_dev_drives_read_with_their_fitness_filter():
    dataset = PairFolderDataset(DEV, min_fitness=0.3)
    counts = {dataset.set_names[k]: len(dataset.set_pairs(k)) for k in dataset.set_names}
    # the table of docs/benchmarks.md: pairs with fitness >= 0.3
    assert counts == {
        "balm_os0_indoor": 163,
        "kitti_raw_city_1": 12,
        "kitti_raw_city_2": 12,
        "mulls_kitti16": 75,
    }
    pair = dataset.pairs()[0]
    assert len(dataset[pair.sequence].read_scan(pair.src_frame)) > 1000


def test_eval_on_a_folder_of_drives_reports_each_drive(tmp_path, capsys):
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import open_dict

    from conftest import compose_config
    from dfgat.workflow.evaluation import evaluate_registration

    for name in ("drive_a", "drive_b"):
        poses = _drive(tmp_path / "sets" / name, num_scans=3)
        rows = [{"i": 0, "j": j, "T_i_j": _relative(poses, 0, j)[:3].reshape(-1).tolist()} for j in (1, 2)]
        (tmp_path / "sets" / name / "pairs.jsonl").write_text("\n".join(json.dumps(r) for r in rows))
    cfg = compose_config(
        "eval", ["data=folder", f"data.root={tmp_path / 'sets'}", "methods=[icp_identity]", "robustness=true"]
    )
    with open_dict(cfg):
        cfg.hydra.runtime.output_dir = str(tmp_path / "run")
        cfg.hydra.job.num = 0
    HydraConfig.instance().set_config(cfg)
    from dfgat.data.folder_lock import FolderInUseError, folder_lock

    def user_files() -> dict[str, bytes]:
        return {str(p): p.read_bytes() for p in sorted((tmp_path / "sets").rglob("*")) if p.is_file()}

    given = user_files()

    with folder_lock(tmp_path / "run", "dfgat-eval"), pytest.raises(FolderInUseError, match="in use by"):
        evaluate_registration(cfg)  # a second evaluation into a folder in use
    summary = evaluate_registration(cfg)
    assert summary["num_pairs"] == 4 and summary["split"] == "all"
    assert set(summary["sets"]) == {"drive_a", "drive_b"}
    assert all(entry["icp_identity"]["pairs"] == 2 for entry in summary["sets"].values())
    assert "drive_b" in capsys.readouterr().out
    assert user_files() == given  # the scans' digests are kept in the run folder, not the user's
