"""The weights that ship with dfgat, the bundle format (one file holding a backbone and a matcher
with the configs that rebuild them and the inference settings they were trained with), and the
networks built from a file: a bundle, a backbone checkpoint, a matcher checkpoint.

Every file here is read once, by `dfgat.checkpoints.read_checkpoint`; what it held is handed to the
parsers that take a record already read (`backbone_from_state`, `matcher_from_state`,
`weights_from_bundle`: the file formats are parsed here only), so models/ reads no file and takes
plain state dicts (`backbone_from_record`, `matcher_from_record`).

Float tensors are stored in float16 (half the size; the networks run in float32 after loading).
A bundle loads with torch's weights-only unpickler, so a downloaded one cannot run code, and its
schema is closed (`check_bundle`, which every reader of a bundle and `export_weights` go through,
before any network is built): the entries of BUNDLE_SCHEMA and nothing else, every tensor a finite
float16/32/64 weight (BatchNorm's batch counts excepted), every setting of the inference, backbone and
matcher configs of its type and inside the bounds below (MAX_*: what a bundle may ask of memory and
time), and the file's zip entries no larger than dfgat.checkpoints.MAX_INFLATED_BYTES once inflated,
checked from the zip directory before torch.load inflates any.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from dfgat.checkpoints import (
    CheckpointError,
    Entry,
    build_recorded,
    check_entries,
    check_state_dict,
    read_checkpoint,
    require_keys,
)
from dfgat.files.atomic import atomic_output
from dfgat.files.digests import file_sha1
from dfgat.models.backbone import KPConvBackbone, backbone_from_record
from dfgat.models.encoders import COMBINES, ENCODERS
from dfgat.models.matcher import DFGATMatcher, build_matcher, matcher_from_record

FORMAT = "dfgat-weights/1"
BUNDLE_KEYS = ("backbone_config", "matcher_config", "backbone_state", "matcher_state")
WEIGHTS_DIR = Path(__file__).resolve().parent
DEFAULT_WEIGHTS = WEIGHTS_DIR / "dfgat_synthetic.pt"
# the bundles that ship, by the names `weights=` and `--weights` take (MODEL_CARD.md: what each is for)
SHIPPED_BUNDLES = {
    "shipped": DEFAULT_WEIGHTS,
    # recipe=campaign's bundle: better zero-shot on solid-state and rosette sensors, not the default
    "multisensor": WEIGHTS_DIR / "dfgat_multisensor.pt",
}
MODEL_CARD = WEIGHTS_DIR / "MODEL_CARD.md"
# what the matcher was trained on: keypoints per cloud, the non-maximum suppression radius of their
# selection, the raw points per patch (PointNet encoder) and the confidence a match needs
DEFAULT_INFERENCE = {"num_keypoints": 256, "keypoint_radius": 0.9, "patch_size": 32, "match_threshold": 0.0}

# Bounds of a bundle's sizes, each well above every config in conf/ and the shipped bundle (the
# figures in brackets), low enough that no bundle asks for more than a few GB or minutes a pair
# (unbounded, num_keypoints=1e9 ran 107 s at 4.4 GB, a matcher width of 200,000 asked for 160 GB,
# sinkhorn_iterations=1e9 never ended). The largest networks they allow (about 300 M backbone and
# 150 M matcher parameters) fit a float16 bundle under dfgat.checkpoints.MAX_INFLATED_BYTES.
MAX_KEYPOINTS = 4096  # per scan (256; 512 in recipe=campaign): attention and Sinkhorn grow with its square
MAX_KEYPOINT_RADIUS = 10.0  # m, the keypoints' suppression radius (0.9, 1.5): its neighbours are searched
MAX_PATCH_POINTS = 128  # raw points per keypoint patch (32): the PointNet encoder runs on K x P points
VOXEL_RANGE = (0.01, 10.0)  # m, the first voxel (0.3, 0.5): below 1 cm is finer than any LiDAR's noise
MAX_LEVELS = 8  # backbone levels (5)
MAX_BACKBONE_CHANNELS = 4096  # at the coarsest level, base_channels x 2^(levels-1) (512; 2048 backbone_kitti)
MAX_KERNEL_POINTS = 32  # per KPConv (15)
MAX_BLOCKS_PER_LEVEL = 4  # (2)
MAX_NEIGHBORS = 256  # per point and level (40)
MAX_WIDTH = 512  # the matcher's (64; 128 in model/matcher)
MAX_HEADS = 64  # (4)
MAX_LAYERS = 24  # graph attention layers (5; 9 in the schedules)
MAX_MLP_WIDTH = 1024  # an encoder's hidden layers, and a descriptor's dimension (128; 32)
MAX_MLP_LAYERS = 8  # (3)
MAX_SINKHORN_ITERATIONS = 500  # (20; SuperGlue's 100)

# What a bundle holds, closed: an entry none of these schemas names is refused by name, and every
# entry is checked (`check_bundle`) before any network is built.
BUNDLE_SCHEMA = {
    "format": Entry("text"),
    "backbone_config": Entry("mapping"),
    "matcher_config": Entry("mapping"),
    "backbone_state": Entry("state"),
    "matcher_state": Entry("state"),
    "inference": Entry("mapping"),
    "metadata": Entry("record"),
}
INFERENCE_SCHEMA = {
    "num_keypoints": Entry("whole", low=1, high=MAX_KEYPOINTS),
    "keypoint_radius": Entry("number", low=0.0, high=MAX_KEYPOINT_RADIUS),
    "patch_size": Entry("whole", low=1, high=MAX_PATCH_POINTS),
    "match_threshold": Entry("number", low=0.0, high=1.0),  # a match's confidence
}
# KPConvBackbone's arguments; its radius and sigma (ratios to a level's voxel) a few times either
# side of KPConv's 2.5 and 1.2
BACKBONE_SCHEMA = {
    "in_channels": Entry("whole", low=1, high=16),  # features per input point (1: a constant)
    "base_channels": Entry("whole", low=1, high=MAX_BACKBONE_CHANNELS),
    "num_levels": Entry("whole", low=1, high=MAX_LEVELS),
    "descriptor_dim": Entry("whole", low=1, high=MAX_MLP_WIDTH),
    "first_voxel_size": Entry("number", low=VOXEL_RANGE[0], high=VOXEL_RANGE[1]),
    "radius_factor": Entry("number", low=0.5, high=10.0),
    "sigma_factor": Entry("number", low=0.1, high=10.0),
    "kernel_size": Entry("whole", low=1, high=MAX_KERNEL_POINTS),
    "blocks_per_level": Entry("whole", low=1, high=MAX_BLOCKS_PER_LEVEL),
    "max_neighbors": Entry("wholes", low=1, high=MAX_NEIGHBORS, longest=MAX_LEVELS, single=True),
    "bn_momentum": Entry("number", low=0.0, high=1.0),
}
# DFGATMatcher.config; top-k None is full attention, a k above the keypoint count the same
MATCHER_SCHEMA = {
    "width": Entry("whole", low=1, high=MAX_WIDTH),
    "heads": Entry("whole", low=1, high=MAX_HEADS),
    "self_k": Entry("wholes", low=1, high=MAX_KEYPOINTS, longest=MAX_LAYERS, gaps=True),
    "cross_k": Entry("wholes", low=1, high=MAX_KEYPOINTS, longest=MAX_LAYERS, gaps=True),
    "sinkhorn_iterations": Entry("whole", low=1, high=MAX_SINKHORN_ITERATIONS),
    "encoder": Entry("mapping"),
}
# every encoder's arguments (models.encoders.ENCODERS); one an encoder does not take is refused when
# it is built, by name too
ENCODER_SCHEMA = {
    "name": Entry("text", choices=tuple(sorted(ENCODERS))),
    "width": Entry("whole", low=1, high=MAX_WIDTH),
    "descriptor_dim": Entry("whole", low=1, high=MAX_MLP_WIDTH),
    "global_dim": Entry("whole", low=1, high=MAX_BACKBONE_CHANNELS),  # the backbone's coarsest width
    "hidden": Entry("wholes", low=1, high=MAX_MLP_WIDTH, longest=MAX_MLP_LAYERS),
    "point_hidden": Entry("wholes", low=1, high=MAX_MLP_WIDTH, longest=MAX_MLP_LAYERS),
    "keypoint_hidden": Entry("wholes", low=1, high=MAX_MLP_WIDTH, longest=MAX_MLP_LAYERS),
    "combine": Entry("text", choices=COMBINES),
    "xyz_scale": Entry("number", low=0.01, high=1e4),  # m
    "patch_scale": Entry("number", low=0.01, high=100.0),  # m
}


def check_backbone_config(path: str | Path, config: Mapping[str, Any]) -> None:
    """CheckpointError naming the file and the first setting of a recorded backbone config outside
    BACKBONE_SCHEMA, or whose coarsest level (the channels double per level) is wider than
    MAX_BACKBONE_CHANNELS."""
    check_entries(path, config, BACKBONE_SCHEMA, where="backbone_config.", closed=True)
    base, levels = config.get("base_channels"), config.get("num_levels")
    if base is not None and levels is not None and base * 2 ** (levels - 1) > MAX_BACKBONE_CHANNELS:
        raise CheckpointError(
            f"{path}: entry backbone_config.base_channels={base} doubled over {levels} levels gives "
            f"{base * 2 ** (levels - 1)} channels at the coarsest; expected at most {MAX_BACKBONE_CHANNELS}"
        )


def check_matcher_config(path: str | Path, config: Mapping[str, Any]) -> None:
    """CheckpointError naming the file and the first setting of a recorded matcher config (its
    encoder's too) outside MATCHER_SCHEMA and ENCODER_SCHEMA."""
    check_entries(path, config, MATCHER_SCHEMA, where="matcher_config.", closed=True)
    encoder = config.get("encoder", {})
    check_entries(path, encoder, ENCODER_SCHEMA, where="matcher_config.encoder.", closed=True)


def check_bundle(path: str | Path, bundle: Any) -> None:
    """The one check of a bundle, before any network is built: CheckpointError naming the file, the
    entry and what was expected for an entry no schema names, a missing one, a tensor that is no
    finite weight, or a setting outside its bounds."""
    if not isinstance(bundle, dict) or bundle.get("format") != FORMAT:
        found = bundle.get("format") if isinstance(bundle, dict) else type(bundle).__name__
        raise CheckpointError(
            f"{path}: not a dfgat weights bundle (format {found!r}, expected {FORMAT!r}); "
            "build one with `python -m dfgat.weights export --backbone CKPT --matcher CKPT --out FILE`"
        )
    require_keys(path, bundle, BUNDLE_KEYS, "dfgat weights bundle")
    check_entries(path, bundle, BUNDLE_SCHEMA, closed=True)
    check_entries(path, bundle.get("inference", {}), INFERENCE_SCHEMA, where="inference.", closed=True)
    check_backbone_config(path, bundle["backbone_config"])
    check_matcher_config(path, bundle["matcher_config"])


# The file formats a network is read from, parsed here only (models/ takes plain state dicts):
#   a bundle       {"format", "backbone_config", "backbone_state", "matcher_config", "matcher_state", ...}
#   a Lightning checkpoint of BackboneModule / MatcherModule: "state_dict" with "backbone." / "matcher."
#                  prefixed keys, and "backbone_config" / "matcher_config" (on_save_checkpoint)
#   a backbone weights file {"backbone_config", "state_dict"} with the network's own keys
def _without_prefix(state: Mapping[str, Any], prefix: str) -> dict[str, Any]:
    return {key[len(prefix) :]: value for key, value in state.items() if key.startswith(prefix)}


def backbone_from_state(
    checkpoint: Any, source: str | Path, config: Mapping[str, Any] | None = None
) -> KPConvBackbone:
    """A trained backbone, in eval mode, from what a file held: a BackboneModule checkpoint, a backbone
    weights file or a bundle (its backbone). `config` (KPConvBackbone's arguments) is needed only when
    the file does not record its own; `source` names the file in CheckpointError."""
    if isinstance(checkpoint, dict) and "backbone_state" in checkpoint:  # a dfgat weights bundle
        check_bundle(source, checkpoint)
        state = {
            k: v.float() if v.is_floating_point() else v for k, v in checkpoint["backbone_state"].items()
        }
        checkpoint = {"backbone_config": checkpoint.get("backbone_config"), "state_dict": state}
    if not isinstance(checkpoint, dict) or "state_dict" not in checkpoint:
        raise CheckpointError(f"{source}: no 'state_dict' inside; expected a dfgat backbone checkpoint")
    config = checkpoint.get("backbone_config") or config
    if config is None:
        raise CheckpointError(
            f"{source}: records no backbone_config; pass the backbone's config (model/backbone=...)"
        )
    check_entries(source, checkpoint, {"state_dict": Entry("state"), "backbone_config": Entry("mapping")})
    if checkpoint.get("backbone_config"):  # recorded, so as bounded as a bundle's
        check_backbone_config(source, checkpoint["backbone_config"])
    state = checkpoint["state_dict"]
    if any(key.startswith("backbone.") for key in state):  # a Lightning checkpoint
        state = _without_prefix(state, "backbone.")
    return backbone_from_record(config, state, source)


def matcher_from_state(checkpoint: Any, source: str | Path) -> DFGATMatcher:
    """A trained matcher, in eval mode, from what a MatcherModule checkpoint (dfgat-train) held;
    `source` names the file in CheckpointError."""
    if not isinstance(checkpoint, dict) or "matcher_config" not in checkpoint:
        raise CheckpointError(
            f"{source}: records no matcher_config; expected a checkpoint written by dfgat-train (MatcherModule)"
        )
    require_keys(source, checkpoint, ("matcher_config", "state_dict"), "matcher checkpoint")
    check_entries(source, checkpoint, {"state_dict": Entry("state"), "matcher_config": Entry("mapping")})
    check_matcher_config(source, checkpoint["matcher_config"])
    return matcher_from_record(
        checkpoint["matcher_config"], _without_prefix(checkpoint["state_dict"], "matcher."), source
    )


@dataclass
class Weights:
    """A loaded bundle: the two networks in eval mode, the inference settings and the metadata."""

    backbone: KPConvBackbone
    matcher: DFGATMatcher
    inference: dict[str, Any] = field(default_factory=lambda: dict(DEFAULT_INFERENCE))
    metadata: dict[str, Any] = field(default_factory=dict)
    path: Path | None = None


def _half(state: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return {k: v.half() if v.is_floating_point() else v for k, v in state.items()}


def _float(state: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return {k: v.float() if v.is_floating_point() else v for k, v in state.items()}


def load_backbone(
    path: str | Path, config: Mapping[str, Any] | None = None, map_location: str = "cpu"
) -> KPConvBackbone:
    """A trained backbone in eval mode from a file: a BackboneModule checkpoint (dfgat-train-backbone),
    a weights file holding {"backbone_config", "state_dict"}, or a weights bundle (its backbone).
    `config` (KPConvBackbone's arguments) is needed only when the file does not record its own."""
    path = Path(path).expanduser()
    return backbone_from_state(read_checkpoint(path, "checkpoint", map_location), path, config)


def matcher_from_checkpoint(path: str | Path) -> tuple[DFGATMatcher, dict[str, Any]]:
    """A MatcherModule checkpoint (dfgat-train) -> (matcher in eval mode, its hyper-parameters)."""
    path = Path(path).expanduser()
    checkpoint = read_checkpoint(path, "matcher checkpoint")
    return matcher_from_state(checkpoint, path), dict(checkpoint.get("hyper_parameters", {}))


def training_progress(checkpoint: Any) -> dict[str, int]:
    """A Lightning checkpoint already read -> {"epoch": last epoch index, "global_step": optimiser
    steps}; {} for a weights file that records neither."""
    if not isinstance(checkpoint, dict):
        return {}
    return {key: int(checkpoint[key]) for key in ("epoch", "global_step") if key in checkpoint}


def _backbone_record(source: Any, path: Path) -> dict[str, Any]:
    """The bundle metadata that says which backbone checkpoint it holds (`source`: what the file at
    `path` held): its file name, SHA-1 and training progress; for an earlier bundle (a new matcher on
    its backbone), that bundle's own record of the checkpoint the backbone was trained as, plus the
    bundle's SHA-1."""
    sha1 = file_sha1(path)
    if isinstance(source, dict) and source.get("format") == FORMAT:
        metadata = source.get("metadata", {})
        return {
            **{key: value for key, value in metadata.items() if key.startswith("backbone_")},
            "backbone_bundle_sha1": sha1,
        }
    progress = {f"backbone_{key}": value for key, value in training_progress(source).items()}
    return {"backbone_checkpoint": path.name, "backbone_sha1": sha1, **progress}


def export_weights(
    backbone_path: str | Path,
    matcher_path: str | Path,
    out: str | Path,
    inference: Mapping[str, Any] | None = None,
    metadata: Mapping[str, Any] | None = None,
) -> Path:
    """A backbone checkpoint (or an earlier bundle, whose backbone is taken) and a matcher checkpoint
    (or an earlier bundle, whose matcher and inference settings are taken: a fine-tuned backbone
    under the matcher it started with) -> one bundle at `out` (float16 weights)."""
    backbone_path, matcher_path, out = Path(backbone_path), Path(matcher_path), Path(out)
    backbone_source = read_checkpoint(backbone_path, "checkpoint")
    backbone = backbone_from_state(backbone_source, backbone_path)
    matcher_source = read_checkpoint(matcher_path, "matcher checkpoint")
    settings = dict(DEFAULT_INFERENCE)
    if isinstance(matcher_source, dict) and matcher_source.get("format") == FORMAT:
        earlier = weights_from_bundle(matcher_source, matcher_path)
        matcher, hparams = earlier.matcher, {}
        settings.update(earlier.inference)
    else:
        matcher = matcher_from_state(matcher_source, matcher_path)
        hparams = dict(matcher_source.get("hyper_parameters", {}))
    settings.update(dict(inference or {}))
    if "match_threshold" in hparams and not (inference and "match_threshold" in inference):
        settings["match_threshold"] = float(hparams["match_threshold"])
    bundle = {
        "format": FORMAT,
        "backbone_config": backbone.config,
        "backbone_state": _half(backbone.state_dict()),
        "matcher_config": matcher.config,
        "matcher_state": _half(matcher.state_dict()),
        "inference": settings,
        # no date: the same checkpoints and settings give the same file byte for byte, whenever it is
        # exported (a recipe reproduces a shipped bundle); the checkpoints' SHA-1 say what it holds
        "metadata": {
            **_backbone_record(backbone_source, backbone_path),
            "matcher_checkpoint": matcher_path.name,
            "matcher_sha1": file_sha1(matcher_path),
            # how far the matcher was trained: Lightning checkpoints record it
            **{f"matcher_{key}": int(value) for key, value in training_progress(matcher_source).items()},
            **dict(metadata or {}),
        },
    }
    check_bundle(out, bundle)  # what it would write loads: a setting out of bounds is refused now
    out.parent.mkdir(parents=True, exist_ok=True)
    # whole or not at all (synced, the temporary removed on any error): an earlier bundle at `out`
    # survives a full disk or a kill
    with atomic_output(out, "wb") as handle:
        torch.save(bundle, handle)
    return out


def starting_network(path: str | Path, network: str) -> torch.nn.Module:
    """The network a fine-tuning run starts from (`init_weights=`): `network` "backbone" or "matcher"
    of a weights bundle (a name of SHIPPED_BUNDLES or a path), or of a checkpoint of the command that
    trains it (dfgat-train-backbone, dfgat-train). In eval mode, float32, on the CPU."""
    path = weights_path(path)
    if network not in ("backbone", "matcher"):
        raise ValueError(f"network={network!r}: expected 'backbone' or 'matcher'")
    record = read_checkpoint(path, "weights bundle or checkpoint")
    if isinstance(record, dict) and record.get("format") == FORMAT:
        return getattr(weights_from_bundle(record, path), network)
    if network == "backbone":
        return backbone_from_state(record, path)
    return matcher_from_state(record, path)


def weights_path(name_or_path: str | Path | None) -> Path:
    """A bundle's path from what a user gives: None or "shipped" (the default bundle), another name of
    SHIPPED_BUNDLES ("multisensor"), or a path (a file of that name in the working directory wins)."""
    if name_or_path is None:
        return DEFAULT_WEIGHTS
    path = Path(name_or_path).expanduser()
    if str(name_or_path) in SHIPPED_BUNDLES and not path.is_file():
        return SHIPPED_BUNDLES[str(name_or_path)]
    return path


def load_weights(path: str | Path | None = None, device: torch.device | str = "cpu") -> Weights:
    """A bundle (default: the shipped one; a name of SHIPPED_BUNDLES or a path) -> Weights, networks
    in float32 eval mode on `device`."""
    path = weights_path(path)
    if not path.is_file() and path in SHIPPED_BUNDLES.values():
        raise CheckpointError(
            f"{path}: no such weights file (a bundle dfgat ships is missing: reinstall dfgat)"
        )
    return weights_from_bundle(read_checkpoint(path, "dfgat weights file"), path, device)


def weights_from_bundle(bundle: Any, path: Path, device: torch.device | str = "cpu") -> Weights:
    """What a bundle file at `path` held -> Weights, networks in float32 eval mode on `device`."""
    check_bundle(path, bundle)
    backbone = build_recorded(path, KPConvBackbone, bundle["backbone_config"], "backbone_config")
    matcher = build_recorded(
        path, lambda **config: build_matcher(config), bundle["matcher_config"], "matcher_config"
    )
    for entry, model in (("backbone_state", backbone), ("matcher_state", matcher)):
        check_state_dict(path, entry, bundle[entry], model)
    try:
        backbone.load_state_dict(_float(bundle["backbone_state"]))
        matcher.load_state_dict(_float(bundle["matcher_state"]))
    except RuntimeError as error:
        raise CheckpointError(f"{path}: weights do not fit the configs they record ({error})") from error
    return Weights(
        backbone.to(device).eval(),
        matcher.to(device).eval(),
        {**DEFAULT_INFERENCE, **bundle.get("inference", {})},
        dict(bundle.get("metadata", {})),
        path,
    )
