"""Networks built from files: a backbone from a checkpoint, a weights file or a bundle, each refusal
naming the file."""

from __future__ import annotations

import pytest
import torch

from dfgat.checkpoints import CheckpointError
from dfgat.models.backbone import KPConvBackbone
from dfgat.weights import DEFAULT_WEIGHTS, load_backbone, load_weights

TINY = {"base_channels": 8, "num_levels": 3, "descriptor_dim": 16, "max_neighbors": 24}


def test_corrupt_or_foreign_checkpoint(tmp_path):
    (tmp_path / "broken.ckpt").write_bytes(b"\x80\x04garbage")
    with pytest.raises(CheckpointError, match=r"broken\.ckpt: not a readable checkpoint"):
        load_backbone(tmp_path / "broken.ckpt")
    torch.save({"weights": 1}, tmp_path / "foreign.pt")
    with pytest.raises(CheckpointError, match=r"foreign\.pt: no 'state_dict' inside"):
        load_backbone(tmp_path / "foreign.pt")
    with pytest.raises(CheckpointError, match=r"missing\.ckpt: no such checkpoint"):
        load_backbone(tmp_path / "missing.ckpt")
    torch.save({"state_dict": KPConvBackbone(**TINY).state_dict()}, tmp_path / "bare.pt")
    with pytest.raises(CheckpointError, match=r"bare\.pt: records no backbone_config"):
        load_backbone(tmp_path / "bare.pt")
    with pytest.raises(CheckpointError, match=r"bare\.pt: entry state_dict has the shapes .* for "):
        load_backbone(tmp_path / "bare.pt", config={**TINY, "base_channels": 16})


def test_the_shipped_weights_file_gives_its_backbone():
    """extract.yaml's ckpt_path takes a weights bundle too: its backbone, in float32."""
    backbone, shipped = load_backbone(DEFAULT_WEIGHTS), load_weights().backbone
    assert backbone.config == shipped.config
    for name, tensor in shipped.state_dict().items():
        assert torch.equal(backbone.state_dict()[name], tensor)


def shipped_bundle() -> dict:
    return torch.load(DEFAULT_WEIGHTS, weights_only=True)


def replaced(bundle: dict, entry: str, value) -> dict:
    """The bundle with one entry (`inference.num_keypoints` names one inside a mapping, at any depth)
    replaced or added."""
    outer, _, inner = entry.partition(".")
    return {**bundle, outer: replaced(bundle[outer], inner, value) if inner else value}


@pytest.mark.parametrize(
    ("entry", "value", "expected"),
    [
        ("inference", "abc", "entry inference='abc': expected a mapping"),
        ("inference.num_keypoints", -5, "entry inference.num_keypoints=-5: expected whole number >= 1"),
        ("inference.num_keypoints", 0, "entry inference.num_keypoints=0: expected whole number >= 1"),
        ("inference.num_keypoints", "many", "entry inference.num_keypoints='many': expected a whole number"),
        ("inference.num_keypoints", True, "entry inference.num_keypoints=True: expected a whole number"),
        (
            "inference.match_threshold",
            1.5,
            "entry inference.match_threshold=1.5: expected number >= 0 and <= 1",
        ),
        ("inference.patch_size", float("nan"), "entry inference.patch_size=nan: expected a whole number"),
        ("inference.num_keypoint", 128, "entry inference.num_keypoint: not one dfgat knows"),
        ("backbone_state", [1, 2], "entry backbone_state=[1, 2]: expected a state_dict"),
        ("metadata", "abc", "entry metadata='abc': expected a mapping"),
        ("format", "dfgat-weights/2", "not a dfgat weights bundle (format 'dfgat-weights/2'"),
        # issue 34, item 4: the schema is closed and every size bounded (before: accepted, loaded)
        ("extra", 1, "entry extra: not one dfgat knows (expected format, backbone_config, matcher_config"),
        ("metadata.x", torch.zeros(1), "entry metadata: item 'x' holds a Tensor; expected text, a number"),
        (
            "backbone_config.first_voxel_size",
            -0.5,
            "entry backbone_config.first_voxel_size=-0.5: expected number >= 0.01 and <= 10",
        ),
        (
            "inference.num_keypoints",
            10**9,
            "entry inference.num_keypoints=1000000000: expected whole number >= 1 and <= 4096",
        ),
        (
            "inference.patch_size",
            10**7,
            "entry inference.patch_size=10000000: expected whole number >= 1 and <=",
        ),
        (
            "matcher_config.sinkhorn_iterations",
            10**9,
            "entry matcher_config.sinkhorn_iterations=1000000000: expected whole number >= 1 and <= 500",
        ),
        # out of bounds, yet small enough to be built without the bound (a 200,000 width asked 160 GB)
        (
            "matcher_config.width",
            1024,
            "entry matcher_config.width=1024: expected whole number >= 1 and <= 512",
        ),
        (
            "backbone_config.base_channels",
            512,
            "entry backbone_config.base_channels=512 doubled over 5 levels gives 8192 channels at the "
            "coarsest; expected at most 4096",
        ),
        (
            "matcher_config.self_k",
            [None, None, None, 128, 0],
            "entry matcher_config.self_k=[None, None, None, 128, 0]: item 4=0: expected null or whole number >= 1",
        ),
        (
            "matcher_config.encoder.name",
            "resnet",
            "entry matcher_config.encoder.name='resnet': expected one of dfgat, global, mdgat, pointnet",
        ),
        ("matcher_config.encoder.depth", 3, "entry matcher_config.encoder.depth: not one dfgat knows"),
    ],
)
def test_every_bundle_entry_is_checked_on_load_by_name(entry, value, expected, tmp_path):
    """Before: a TypeError traceback, a RuntimeError after the backbone had run, "attempt to get argmax
    of an empty sequence", "invalid literal for int()", an AttributeError, a message naming no file;
    and for the entries of issue 34 item 4, nothing: an extra entry, a negative voxel or a billion
    keypoints were loaded."""
    torch.save(replaced(shipped_bundle(), entry, value), tmp_path / "bundle.pt")
    with pytest.raises(CheckpointError) as refused:
        load_weights(tmp_path / "bundle.pt")
    message = str(refused.value)
    assert message.startswith(f"{tmp_path / 'bundle.pt'}: ") and expected in message and "\n" not in message


def test_state_dicts_are_checked_against_the_model_their_config_builds(tmp_path):
    bundle = shipped_bundle()
    name = next(iter(bundle["matcher_state"]))
    cases = {
        "misshapen": replaced(bundle, "matcher_state", {**bundle["matcher_state"], name: torch.zeros(3)}),
        "lacking": replaced(bundle, "backbone_state", dict(list(bundle["backbone_state"].items())[1:])),
        "extra": replaced(bundle, "matcher_state", {**bundle["matcher_state"], "head.extra": torch.zeros(1)}),
    }
    expected = {
        "misshapen": f"entry matcher_state has the shapes {name} (3,) for (",
        "lacking": "entry backbone_state lacks " + next(iter(bundle["backbone_state"])),
        "extra": "entry matcher_state has parameters its config does not head.extra",
    }
    for case, corrupted in cases.items():
        torch.save(corrupted, tmp_path / f"{case}.pt")
        with pytest.raises(CheckpointError, match=f"{case}.pt: ") as refused:
            load_weights(tmp_path / f"{case}.pt")
        assert expected[case] in str(refused.value)
    assert load_weights().inference == bundle["inference"]  # the shipped one passes


@pytest.mark.parametrize(
    ("case", "spoil", "expected"),
    [
        ("int64", lambda weight: weight.long(), "is torch.int64; expected dense float16, float32 or float64"),
        ("bool", lambda weight: weight > 0, "is torch.bool; expected dense float16, float32 or float64"),
        ("complex", lambda weight: weight.to(torch.complex64), "is torch.complex64; expected dense float16"),
        ("all inf", lambda weight: torch.full_like(weight, float("inf")), "holds NaN or infinite values"),
        ("one NaN", lambda weight: weight.index_fill(0, torch.tensor([0]), float("nan")), "holds NaN or"),
    ],
)
def test_every_tensor_of_a_bundle_is_a_finite_float_weight(case, spoil, expected, tmp_path):
    """Before: an integer, bool or complex tensor was cast into the network, a NaN or infinite one
    loaded, and the command ended with exit 3 or a "registered" pose the matcher never computed."""
    bundle = shipped_bundle()
    name = next(name for name, tensor in bundle["matcher_state"].items() if tensor.dim() == 2)
    state = {**bundle["matcher_state"], name: spoil(bundle["matcher_state"][name].float())}
    torch.save(replaced(bundle, "matcher_state", state), tmp_path / "spoiled.pt")
    with pytest.raises(CheckpointError) as refused:
        load_weights(tmp_path / "spoiled.pt")
    message = str(refused.value)
    assert message.startswith(f"{tmp_path / 'spoiled.pt'}: entry matcher_state: tensor {name} ")
    assert expected in message and "\n" not in message


def test_a_file_that_inflates_past_the_cap_is_refused_before_any_entry_is_inflated(tmp_path, monkeypatch):
    """A zip bomb: the shipped bundle with one weight a view into 16 MiB of zeros (torch.save stores
    the whole storage), every record deflated. Before: torch.load inflated it whole before anything was
    checked (a 1.9 MB bundle of 2 GB asked 2.5 GB). The cap is lowered here to keep the file small;
    bench/refusals.py tries a 2 GB one against the real cap."""
    import zipfile

    from dfgat import checkpoints

    bundle = shipped_bundle()
    name, weight = next((n, t) for n, t in bundle["matcher_state"].items() if t.dim() == 2)
    zeros = torch.zeros(8 << 20, dtype=weight.dtype)
    zeros[: weight.numel()] = weight.flatten()
    state = {**bundle["matcher_state"], name: zeros[: weight.numel()].view(weight.shape)}
    torch.save(replaced(bundle, "matcher_state", state), tmp_path / "stored.pt")
    with (
        zipfile.ZipFile(tmp_path / "stored.pt") as stored,
        zipfile.ZipFile(tmp_path / "bomb.pt", "w") as bomb,
    ):
        for record in stored.infolist():
            bomb.writestr(record.filename, stored.read(record), compress_type=zipfile.ZIP_DEFLATED)
    assert (tmp_path / "bomb.pt").stat().st_size < DEFAULT_WEIGHTS.stat().st_size
    assert load_weights(tmp_path / "bomb.pt").inference  # a real bundle, under the real cap

    monkeypatch.setattr(checkpoints, "MAX_INFLATED_BYTES", 16 << 20)
    monkeypatch.setattr(torch, "load", lambda *args, **kwargs: pytest.fail("torch.load was called"))
    with pytest.raises(
        CheckpointError, match=r"bomb\.pt: refused: its zip entries inflate to 2\d MiB, more than the 16 MiB"
    ):
        load_weights(tmp_path / "bomb.pt")


def test_the_weights_command_refuses_a_file_in_one_line(tmp_path, capsys):
    """`python -m dfgat.weights show|export` on a refused file: one error line and exit 2 (before: a
    CheckpointError traceback)."""
    from dfgat.weights.__main__ import main

    torch.save({"weights": 1}, tmp_path / "foreign.pt")
    for argv in (
        ["show", str(tmp_path / "foreign.pt")],
        [
            "export",
            "--backbone",
            str(tmp_path / "foreign.pt"),
            "--matcher",
            str(DEFAULT_WEIGHTS),
            "--out",
            str(tmp_path / "out.pt"),
        ],
    ):
        with pytest.raises(SystemExit) as exited:
            main(argv)
        said = capsys.readouterr()
        assert exited.value.code == 2 and said.out == "", argv
        assert said.err.startswith(f"python -m dfgat.weights: error: {tmp_path / 'foreign.pt'}: "), argv
        assert said.err.count("\n") == 1, argv
    assert not (tmp_path / "out.pt").exists()


def test_an_export_out_of_bounds_is_refused_before_it_writes(tmp_path):
    """export_weights checks the bundle it would write with the same schema (before: a keypoint radius
    of -1 was written, and only the commands that loaded the bundle refused it, or not)."""
    from dfgat.weights import export_weights

    with pytest.raises(
        CheckpointError, match=r"out\.pt: entry inference\.keypoint_radius=-1\.0: expected number"
    ):
        export_weights(
            DEFAULT_WEIGHTS, DEFAULT_WEIGHTS, tmp_path / "out.pt", inference={"keypoint_radius": -1.0}
        )
    assert not (tmp_path / "out.pt").exists()


def test_a_matcher_checkpoint_has_the_bundles_bounds(tmp_path):
    """A dfgat-train checkpoint's matcher_config is bounded as a bundle's is (before: loaded, and
    Sinkhorn ran a billion iterations a pair)."""
    from dfgat.weights import matcher_from_checkpoint

    matcher = load_weights().matcher
    state = {f"matcher.{name}": tensor for name, tensor in matcher.state_dict().items()}
    config = {**matcher.config, "sinkhorn_iterations": 10**9}
    torch.save({"matcher_config": config, "state_dict": state}, tmp_path / "epoch_001.ckpt")
    with pytest.raises(CheckpointError, match=r"epoch_001\.ckpt: entry matcher_config\.sinkhorn_iterations="):
        matcher_from_checkpoint(tmp_path / "epoch_001.ckpt")


def test_a_bundle_that_would_run_code_is_refused_in_one_line(tmp_path):
    import os

    class RunsCode:
        def __reduce__(self):
            return (os.system, ("touch ran",))

    torch.save({**shipped_bundle(), "metadata": {"x": RunsCode()}}, tmp_path / "code.pt")
    with pytest.raises(CheckpointError) as refused:
        load_weights(tmp_path / "code.pt")
    message = str(refused.value)
    assert "code.pt: refused: it holds a pickled Python object" in message and "system" in message
    assert "\n" not in message and not (tmp_path / "ran").exists()


def test_an_export_repeats_byte_for_byte_whenever_it_runs(tmp_path, monkeypatch):
    """A recipe that made a shipped bundle makes it again: the same checkpoints and settings give the
    same file on another day (the bundle records no date), and another setting gives another file."""
    import datetime

    from dfgat.weights import DEFAULT_WEIGHTS, export_weights

    first = export_weights(
        DEFAULT_WEIGHTS, DEFAULT_WEIGHTS, tmp_path / "a.pt", inference={"keypoint_radius": 1.5}
    )

    class Tomorrow(datetime.date):
        @classmethod
        def today(cls):
            return datetime.date(2027, 1, 1)

    monkeypatch.setattr(datetime, "date", Tomorrow)
    again = export_weights(
        DEFAULT_WEIGHTS, DEFAULT_WEIGHTS, tmp_path / "b.pt", inference={"keypoint_radius": 1.5}
    )
    assert first.read_bytes() == again.read_bytes()
    other = export_weights(
        DEFAULT_WEIGHTS, DEFAULT_WEIGHTS, tmp_path / "c.pt", inference={"keypoint_radius": 0.9}
    )
    assert other.read_bytes() != first.read_bytes()
