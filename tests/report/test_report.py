"""dfgat-report on hand-made run folders: a 3-job loss ablation multirun, a folder of single runs,
an evaluation run, broken inputs, and the console script."""

import base64
import csv
import json
import logging
import math
import os
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from dfgat.cli.report import main
from dfgat.report import ReportError, build_report

# the test metrics each ablation job logs (fractions, as Lightning logs them)
TEST_METRICS = {
    "gap": {"precision": 0.7011, "accuracy": 0.9034, "recall": 0.5523, "f1": 0.6123},
    "superglue": {"precision": 0.7502, "accuracy": 0.9161, "recall": 0.6644, "f1": 0.7052},
    "triplet": {"precision": 0.5507, "accuracy": 0.8802, "recall": 0.4611, "f1": 0.5019},
}
VAL_F1 = {"gap": [0.40, 0.58, 0.55], "superglue": [0.45, 0.66, 0.69], "triplet": [0.30, 0.47, 0.49]}


def write_sparse_csv(path: Path, rows: list[dict]) -> None:
    """Rows the way Lightning's CSVLogger writes them: every column in the header, each row filling
    only the values logged at its step."""
    header = sorted({key for row in rows for key in row})
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=header)
        writer.writeheader()
        writer.writerows(rows)


def training_rows(val_f1: list[float], test: dict[str, float] | None) -> list[dict]:
    rows, step = [], 0
    for epoch, f1 in enumerate(val_f1):
        rows.append({"epoch": epoch, "step": step + 4, "train/loss_step": 5.0 - epoch})
        step += 9
        rows.append(
            {
                "epoch": epoch,
                "step": step,
                "val/loss": 4.0 - epoch,
                "val/precision": f1 + 0.1,
                "val/accuracy": 0.8 + epoch / 100,
                "val/recall": f1 - 0.1,
                "val/f1": f1,
                "val/f1_best": max(val_f1[: epoch + 1]),
                "val/f1@0": f1 - 0.02,
                "val/f1@0.1": f1,
                "val/f1@0.2": f1 - 0.05,
            }
        )
        rows.append({"epoch": epoch, "step": step, "train/loss_epoch": 4.5 - epoch})
    if test:
        rows.append({"epoch": len(val_f1), "step": step + 1, **{f"test/{k}": v for k, v in test.items()}})
    return rows


def write_job(folder: Path, overrides: list[str], rows: list[dict], task: str = "train") -> Path:
    (folder / ".hydra").mkdir(parents=True)
    (folder / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(overrides))
    (folder / "config.yaml").write_text(
        yaml.safe_dump({"task_name": task, "monitor": "val/f1", "tags": ["test"]})
    )
    write_sparse_csv(folder / "csv" / "version_0" / "metrics.csv", rows)
    return folder


@pytest.fixture
def loss_ablation(tmp_path) -> Path:
    sweep = tmp_path / "logs" / "train" / "multirun" / "2026-01-02_03-04-05"
    sweep.mkdir(parents=True)
    (sweep / "multirun.yaml").write_text(yaml.safe_dump({"hydra": {"mode": "MULTIRUN"}}))
    for number, loss in enumerate(TEST_METRICS):
        write_job(
            sweep / f"{number}_{loss}",  # the experiments name job folders <num>_<choice>
            ["experiment=ablation_loss", f"model/loss={loss}"],
            training_rows(VAL_F1[loss], {**TEST_METRICS[loss], "loss": 1.5}),
        )
    return sweep


def embedded_images(html: str) -> list[bytes]:
    return [base64.b64decode(data) for data in re.findall(r'<img src="data:image/png;base64,([^"]+)"', html)]


def test_multirun_table_holds_each_jobs_test_metrics(loss_ablation):
    result = build_report(loss_ablation)

    assert result["layout"] == "multirun"
    table = result["tables"]["training"]
    assert [row["run"] for row in table.rows] == [
        "model/loss=gap",
        "model/loss=superglue",
        "model/loss=triplet",
    ]
    for row, loss in zip(table.rows, TEST_METRICS):
        expected = TEST_METRICS[loss]
        assert row["metrics"] == "test"
        assert row["P (%)"] == pytest.approx(100 * expected["precision"])
        assert row["A (%)"] == pytest.approx(100 * expected["accuracy"])
        assert row["R (%)"] == pytest.approx(100 * expected["recall"])
        assert row["F1 (%)"] == pytest.approx(100 * expected["f1"])
        assert row["best val F1 (%)"] == pytest.approx(100 * max(VAL_F1[loss]))
        assert row["epochs"] == 3  # the test row's epoch (3) is not a trained epoch
    assert round(table.rows[0]["F1 (%)"], 1) == 61.2

    markdown = result["paths"]["markdown"].read_text()
    assert "Test metrics of each run." in markdown
    superglue_line = next(line for line in markdown.splitlines() if line.startswith("| model/loss=superglue"))
    gap_line = next(line for line in markdown.splitlines() if line.startswith("| model/loss=gap"))
    assert "**70.5**" in superglue_line and "**" not in gap_line  # superglue is best in every column

    with result["paths"]["training"].open() as handle:
        csv_rows = list(csv.DictReader(handle))
    assert [float(row["F1 (%)"]) for row in csv_rows] == pytest.approx([61.23, 70.52, 50.19])

    html = result["paths"]["html"].read_text()
    assert "<b>70.5</b>" in html and "<b>61.2</b>" not in html
    images = embedded_images(html)
    assert len(images) == 4  # one training-curve figure per job and the F1-versus-threshold plot
    assert all(image.startswith(b"\x89PNG\r\n\x1a\n") for image in images)
    assert html.count("<img ") == len(images) and html.count('alt="') == len(images)
    assert "F1 against the match threshold" in html
    assert not re.search(r"""(src|href)\s*=\s*["']?https?:""", html)
    assert "<script" not in html and "<link" not in html


def test_folder_of_runs_prefers_metrics_json_then_the_best_validation_epoch(tmp_path):
    runs = tmp_path / "runs"
    with_json = write_job(
        runs / "2026-01-01_10-00-00", ["experiment=demo", "model/loss=gap"], training_rows([0.5, 0.6], None)
    )
    (with_json / "metrics.json").write_text(
        json.dumps({"test/f1": 0.8, "test/precision": 0.9, "val/f1_best": 0.61})
    )
    # no test metrics: the row must come from epoch 1 (val/f1 0.7), not from the last epoch
    write_job(
        runs / "2026-01-01_11-00-00",
        ["experiment=demo", "model/loss=triplet"],
        training_rows([0.4, 0.7, 0.65], None),
    )

    result = build_report(runs, out=tmp_path / "out")

    assert result["layout"] == "runs"
    first, second = result["tables"]["training"].rows
    assert (first["run"], first["metrics"]) == ("model/loss=gap", "test")
    assert first["F1 (%)"] == pytest.approx(80.0) and first["P (%)"] == pytest.approx(90.0)
    assert math.isnan(first["R (%)"])  # metrics.json has no recall: shown empty, not taken from the CSV
    assert first["best val F1 (%)"] == pytest.approx(61.0)
    assert (second["run"], second["metrics"]) == ("model/loss=triplet", "val, epoch 1")
    assert second["F1 (%)"] == pytest.approx(70.0)
    assert second["P (%)"] == pytest.approx(80.0) and second["R (%)"] == pytest.approx(60.0)
    assert second["epochs"] == 3
    assert "the metrics column says which" in result["tables"]["training"].caption
    assert result["paths"]["html"].parent == tmp_path / "out"
    assert not (runs / "report").exists()


METHODS = {
    "dfgat_icp": {
        "label": "DFGAT + ICP",
        "matching": {"precision": 80.4, "accuracy": 90.2, "recall": 76.1, "f1": 78.2},
        "failure_rate": 0.5,
        "inlier_ratio": 61.3,
        "feature_match_recall": 99.1,
        "success": 99.5,
        "rte_cm_mean": 5.83,
        "rte_cm_std": 5.51,
        "rre_deg_mean": 0.28,
        "rre_deg_std": 0.27,
        "rte_cm_mean_all": 7.1,
        "rte_cm_std_all": 9.0,
        "rre_deg_mean_all": 0.4,
        "rre_deg_std_all": 1.1,
        "time_s_mean": 0.21,
    },
    "fpfh_ransac": {
        "label": "FPFH + RANSAC",
        "matching": None,
        "failure_rate": 3.2,
        "inlier_ratio": 12.4,
        "feature_match_recall": 90.0,
        "success": 96.8,
        "rte_cm_mean": 13.42,
        "rte_cm_std": 11.9,
        "rre_deg_mean": 0.51,
        "rre_deg_std": None,
        "rte_cm_mean_all": 30.0,
        "rte_cm_std_all": 80.0,
        "rre_deg_mean_all": 1.2,
        "rre_deg_std_all": 6.0,
        "time_s_mean": 1.9,
    },
}


@pytest.fixture
def evaluation_run(tmp_path) -> Path:
    run = tmp_path / "logs" / "eval" / "runs" / "2026-01-03_00-00-00"
    (run / ".hydra").mkdir(parents=True)
    (run / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(["ckpt_path=best.ckpt"]))
    summary = {
        "dataset": "kitti",
        "protocol": "standard",
        "split": "test",
        "robustness": False,
        "num_pairs": 4,
    }
    (run / "summary.json").write_text(json.dumps({**summary, "methods": METHODS}))
    with (run / "pairs.csv").open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(
            ["method", "sequence", "src_frame", "ref_frame", "rte_cm", "rre_deg", "success", "num_matches"]
            + ["inlier_ratio", "precision", "accuracy", "recall", "f1", "time_s"]
        )
        for method, rte, rre in (
            ("dfgat_icp", 4.0, 0.2),
            ("dfgat_icp", 7.5, 0.35),
            ("fpfh_ransac", 12.0, 0.5),
        ):
            writer.writerow([method, "08", 0, 10, rte, rre, 1, 300, 0.6, "", "", "", "", 0.2])
        writer.writerow(["fpfh_ransac", "08", 10, 20, 450.0, 60.0, 0, 12, 0.01, "", "", "", "", 1.8])
    with (run / "thresholds.csv").open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["method", "threshold", "precision", "recall", "f1"])
        for threshold, precision, recall in ((0.1, 70.0, 85.0), (0.2, 80.4, 76.1), (0.3, 86.0, 60.0)):
            f1 = 2 * precision * recall / (precision + recall)
            writer.writerow(["dfgat_icp", threshold, precision, recall, f1])
    return run


def test_evaluation_tables_and_plots(evaluation_run):
    result = build_report(evaluation_run)

    assert result["layout"] == "run"
    tables = result["tables"]
    assert "training" not in tables  # no metrics.csv in an evaluation-only run
    matching = tables["table1_matching"]
    assert [row["method"] for row in matching.rows] == ["DFGAT + ICP"]  # RANSAC has no keypoint matching
    assert matching.rows[0]["F1 (%)"] == pytest.approx(78.2)

    registration = tables["table3_registration"]
    dfgat, ransac = registration.rows
    assert (dfgat["method"], ransac["method"]) == ("DFGAT + ICP", "FPFH + RANSAC")
    for row, key in ((dfgat, "dfgat_icp"), (ransac, "fpfh_ransac")):
        assert row["RTE (cm)"] == pytest.approx(METHODS[key]["rte_cm_mean"])
        assert row["RTE std (cm)"] == pytest.approx(METHODS[key]["rte_cm_std"])
        assert row["RRE (deg)"] == pytest.approx(METHODS[key]["rre_deg_mean"])
        assert row["success (%)"] == pytest.approx(METHODS[key]["success"])
    assert math.isnan(ransac["RRE std (deg)"])
    by_header = {column.header: column for column in registration.columns}
    assert registration.best_rows(by_header["RTE (cm)"]) == {0}  # lower is better
    assert registration.best_rows(by_header["success (%)"]) == {0}
    assert registration.best_rows(by_header["RTE std (cm)"]) == set()  # a spread, not a score

    failure = tables["table2_failure"]
    failure_columns = {column.header: column for column in failure.columns}
    assert failure.rows[1]["failure rate (%)"] == pytest.approx(3.2)
    assert failure.best_rows(failure_columns["failure rate (%)"]) == {0}

    with result["paths"]["table3_registration"].open() as handle:
        csv_rows = list(csv.DictReader(handle))
    assert [float(row["RTE (cm)"]) for row in csv_rows] == pytest.approx([5.83, 13.42])
    assert csv_rows[1]["RRE std (deg)"] == ""

    markdown = result["paths"]["markdown"].read_text()
    assert "| DFGAT + ICP | **5.83** | 5.51 | **0.28** | 0.27 | **99.5** |" in markdown
    assert "| FPFH + RANSAC | 13.42 | 11.90 | 0.51 | – | 96.8 |" in markdown
    assert "kitti / standard / test (4 pairs)" in markdown

    html = result["paths"]["html"].read_text()
    figures = re.findall(r'<img src="data:image/png;base64,[^"]+" alt="([^"]+)">', html)
    assert "cumulative distribution of the RRE in deg per method" in figures
    assert "cumulative distribution of the RTE in cm per method" in figures
    assert any(alt.startswith("precision, recall and F1") for alt in figures)
    assert "<figcaption>" in html


def test_missing_and_empty_folders_name_the_path(tmp_path, capsys):
    missing = tmp_path / "no_such_run"
    with pytest.raises(FileNotFoundError, match=re.escape(str(missing))):
        build_report(missing)
    assert main([str(missing)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("dfgat-report: error: ") and str(missing) in err and err.count("\n") == 1

    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ReportError, match=re.escape(str(empty))) as error:
        build_report(empty)
    assert "metrics.csv" in str(error.value) and "summary.json" in str(error.value)
    assert not (empty / "report").exists()


def test_corrupt_metrics_csv_is_skipped_with_a_warning(loss_ablation, caplog):
    corrupt = loss_ablation / "1_superglue" / "csv" / "version_0" / "metrics.csv"
    corrupt.write_text("epoch,step,val/f1\n0,9,0.5\n1,18,not-a-number\n")

    with caplog.at_level(logging.WARNING, logger="dfgat"):
        result = build_report(loss_ablation)

    assert [row["run"] for row in result["tables"]["training"].rows] == [
        "model/loss=gap",
        "model/loss=triplet",
    ]
    assert any(str(corrupt) in message and "line 3" in message for message in caplog.messages)
    assert len(result["skipped"]) == 1 and str(corrupt) in result["skipped"][0]
    assert str(corrupt) in result["paths"]["html"].read_text()


def test_console_script_prints_the_table_and_the_written_paths(loss_ablation, tmp_path, capsys):
    out = tmp_path / "report_out"
    assert main([str(loss_ablation), "--out", str(out), "--title", "Loss ablation"]) == 0

    printed = capsys.readouterr().out
    assert "Training and matching" in printed
    for loss in TEST_METRICS:
        assert f"model/loss={loss}" in printed
    assert "61.2" in printed and "70.5" in printed and "50.2" in printed
    assert str(out / "report.html") in printed and str(out / "training.csv") in printed
    assert "<title>Loss ablation</title>" in (out / "report.html").read_text()


def test_an_existing_report_is_replaced_only_with_force(loss_ablation, tmp_path, capsys):
    out = tmp_path / "report_out"
    assert main([str(loss_ablation), "--out", str(out), "--title", "First"]) == 0
    before = {path.name: path.read_bytes() for path in out.iterdir()}
    capsys.readouterr()
    assert main([str(loss_ablation), "--out", str(out), "--title", "Second"]) == 2
    err = capsys.readouterr().err
    assert err == f"dfgat-report: error: {out} holds a report already; pass --force to replace it\n"
    assert {path.name: path.read_bytes() for path in out.iterdir()} == before
    assert main([str(loss_ablation), "--out", str(out), "--title", "Second", "--force"]) == 0
    assert "<title>Second</title>" in (out / "report.html").read_text()
    assert not list(out.glob(".*.tmp")), "no temporary left behind"


def _browser() -> str | None:
    import shutil

    return next(
        (
            shutil.which(name)
            for name in ("chromium", "chromium-browser", "google-chrome")
            if shutil.which(name)
        ),
        None,
    )


# CI installs Chromium (scripts/ensure_chromium.sh): there a missing browser fails instead of skipping
@pytest.mark.skipif(
    _browser() is None and not os.environ.get("CI"), reason="no headless Chromium on this machine"
)
def test_the_html_report_renders_its_plots_in_a_headless_browser(evaluation_run, tmp_path):
    import subprocess

    assert _browser() is not None, "CI=true but no Chromium: scripts/ensure_chromium.sh should install it"

    from PIL import Image

    html = build_report(evaluation_run)["paths"]["html"]
    shot = tmp_path / "report.png"
    subprocess.run(
        [
            _browser(),
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--hide-scrollbars",
            "--window-size=1280,2400",
            f"--screenshot={shot}",
            html.resolve().as_uri(),
        ],
        check=True,
        capture_output=True,
        timeout=120,
    )
    pixels = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    # the plots' coloured curves: pixels far from grey, which the black-on-white tables never have
    saturation = pixels.max(axis=2) - pixels.min(axis=2)
    assert (saturation > 80).sum() > 2000


def test_seeds_table_gives_mean_std_and_marks_only_differences_beyond_two_std(tmp_path):
    sweep = tmp_path / "multirun" / "2026-01-02_03-04-05"
    sweep.mkdir(parents=True)
    (sweep / "multirun.yaml").write_text(yaml.safe_dump({"hydra": {"mode": "MULTIRUN"}}))
    f1 = {"gap": [0.50, 0.55, 0.45], "superglue": [0.70, 0.71, 0.69], "triplet": [0.68, 0.72, 0.60]}
    number = 0
    for loss, values in f1.items():
        for seed, value in enumerate(values):
            test = {"precision": value + 0.1, "accuracy": 0.9, "recall": value - 0.1, "f1": value}
            write_job(
                sweep / f"{number}_{loss}",
                ["experiment=ablation_loss", f"model/loss={loss}", f"seed={seed}"],
                training_rows([value - 0.1, value], test),
            )
            number += 1
    result = build_report(sweep)
    table = result["tables"]["seeds"]
    rows = {row["run"]: row for row in table.rows}
    assert sorted(rows) == ["model/loss=gap", "model/loss=superglue", "model/loss=triplet"]
    for loss, values in f1.items():
        assert rows[f"model/loss={loss}"]["F1 (%)"] == pytest.approx(100 * np.mean(values))
        assert rows[f"model/loss={loss}"]["F1 std"] == pytest.approx(100 * np.std(values, ddof=1))
        assert rows[f"model/loss={loss}"]["seeds"] == 3
        assert rows[f"model/loss={loss}"]["metrics"] == "test"
    assert rows["model/loss=superglue"]["F1 vs best"] == "best"
    assert rows["model/loss=gap"]["F1 vs best"] == "-20.0: significant"  # 20 > 2 x 5.0
    assert rows["model/loss=triplet"]["F1 vs best"].endswith("within noise")  # 3.3 < 2 x 6.1
    markdown = result["paths"]["markdown"].read_text()
    assert "Over seeds: mean and standard deviation" in markdown and "**70.0**" in markdown
    assert len(result["tables"]["training"].rows) == 9  # every job still has its own row


def test_no_seeds_table_without_repeated_settings(loss_ablation):
    assert "seeds" not in build_report(loss_ablation)["tables"]


def test_on_a_full_disk_a_report_keeps_its_earlier_files_whole(loss_ablation, tmp_path, capsys):
    """A tmpfs filled near full: dfgat-report --force fails with one line and exit 2, and every file
    of the earlier report is still whole; no temporary is left."""
    from helpers.full_disk import files_on, fill, small_disk

    first = tmp_path / "first"
    assert main([str(loss_ablation), "--out", str(first)]) == 0
    size_kib = sum(p.stat().st_size for p in first.iterdir()) // 1024
    with small_disk(tmp_path / "disk", size_kib=max(64, 2 * size_kib + 64)) as disk:
        assert main([str(loss_ablation), "--out", str(disk), "--title", "First"]) == 0
        before = files_on(disk)
        fill(disk, leave_bytes=512)
        capsys.readouterr()
        assert main([str(loss_ablation), "--out", str(disk), "--title", "Second", "--force"]) == 2
        err = capsys.readouterr().err
        assert err.startswith("dfgat-report: error: ") and err.count("\n") == 1
        assert files_on(disk) == before
        assert not [p.name for p in disk.iterdir() if p.name.startswith(".")]
