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
    """The bundle with one entry (`inference.num_keypoints` names one inside a mapping) replaced."""
    if "." in entry:
        outer, inner = entry.split(".")
        return {**bundle, outer: {**bundle[outer], inner: value}}
    return {**bundle, entry: value}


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
    ],
)
def test_every_bundle_entry_is_checked_on_load_by_name(entry, value, expected, tmp_path):
    """Before: a TypeError traceback, a RuntimeError after the backbone had run, "attempt to get argmax
    of an empty sequence", "invalid literal for int()", an AttributeError, a message naming no file."""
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
