"""Keypoint and descriptor encoders: what the graph network starts from.

Every encoder is called the same way, `encoder(cloud) -> (B, K, width)`, on one cloud's padded,
channels-last keypoint tensors (a mapping, as `KeypointPairDataModule` serves them):

    xyz: (B, K, 3), scores: (B, K), descriptors: (B, K, D), fpfh: (B, K, 33), patches: (B, K, P, 3),
    global_feature: (B, G), mask: (B, K) bool (True = real keypoint)

and reads only the keys it needs. All of them add the keypoint encoding
pos_i = MLP_pos([x_i, y_i, z_i, s_i]) (eq. 2) to a per-keypoint feature embedding:

    dfgat     D3Feat descriptor F_i (eq. 4)              -> the paper's encoder
    pointnet  a small PointNet over the keypoint's raw neighbours (its patch)
    global    dfgat, with the cloud's max-pooled global feature joined to F_i at the input
              ("Global Desc." of the paper's ablation)
    mdgat     33-d FPFH (MDGAT's input)

`combine` chooses how the two embeddings meet: `sum` (default, MDGAT's choice: d_i = MLP(F_i) + pos_i)
or `concat` (d_i = MLP([F_i, pos_i]), one MLP over both).

Input scaling, so that every first layer sees values of order one:
- xyz is divided by `xyz_scale` (50 m: a KITTI keypoint lies within about 50 m of its sensor);
- patch offsets by `patch_scale` (1 m: a 32-point neighbourhood of a raw scan spans well under 1 m);
- FPFH by its own sum (Open3D's 33 bins sum to 600 on the cache, 200 per 11-bin histogram; other
  tools use 300 or 1: dividing by the total is the same whatever the convention, and a point with an
  empty histogram stays 0);
- the global feature by its L2 norm (its magnitude depends on the backbone and the scan size, its
  direction is what describes the place).
Scores and D3Feat descriptors (already L2-normalised) are used as they are.

Point-wise layers only (Linear, LayerNorm, ReLU): a keypoint's output never depends on another
keypoint of the cloud (except through the shared global feature), so padding cannot leak in.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch
from torch import Tensor, nn

COMBINES = ("sum", "concat")


def mlp(channels: Sequence[int]) -> nn.Sequential:
    """Channels-last MLP: Linear -> LayerNorm -> ReLU between layers, a plain Linear last.

    channels: [in, hidden..., out]; works on any (..., in) tensor. LayerNorm rather than BatchNorm:
    it normalises each point on its own, so padded points do not enter any statistics.
    """
    if len(channels) < 2:
        raise ValueError(f"an MLP needs at least input and output sizes, got {list(channels)}")
    layers: list[nn.Module] = []
    for index in range(1, len(channels)):
        layers.append(nn.Linear(channels[index - 1], channels[index]))
        if index < len(channels) - 1:
            layers += [nn.LayerNorm(channels[index]), nn.ReLU()]
    return nn.Sequential(*layers)


class KeypointEncoder(nn.Module):
    """pos_i = MLP_pos([x_i, y_i, z_i, s_i]) (eq. 2), xyz divided by `xyz_scale` metres.

    xyz: (B, K, 3), scores: (B, K) -> (B, K, width).
    """

    def __init__(self, width: int = 128, hidden: Sequence[int] = (32, 64, 128), xyz_scale: float = 50.0):
        super().__init__()
        if xyz_scale <= 0:
            raise ValueError(f"xyz_scale must be positive, got {xyz_scale}")
        self.xyz_scale = float(xyz_scale)
        self.layers = mlp([4, *hidden, width])
        # zero last bias (SuperGlue's choice): the position term starts centred on zero, so it shifts
        # the descriptor embedding rather than biasing every keypoint the same way
        nn.init.zeros_(self.layers[-1].bias)

    def forward(self, xyz: Tensor, scores: Tensor) -> Tensor:
        inputs = torch.cat([xyz / self.xyz_scale, scores[..., None].to(xyz.dtype)], dim=-1)
        return self.layers(inputs)


class _EncoderBase(nn.Module):
    """A feature embedding combined with the keypoint encoding; subclasses define `_features`.

    `config` records the constructor's arguments (under `name`) so a checkpoint rebuilds the encoder;
    `input_dims` says which cache arrays the encoder reads and the widths it was built for.
    """

    name: str = ""

    def __init__(
        self,
        width: int,
        feature_dim: int,
        hidden: Sequence[int],
        combine: str,
        keypoint_hidden: Sequence[int],
        xyz_scale: float,
        config: Mapping[str, Any],
    ):
        super().__init__()
        if combine not in COMBINES:
            raise ValueError(f"combine must be one of {COMBINES}, got {combine!r}")
        self.width = width
        self.combine = combine
        self.keypoints = KeypointEncoder(width, keypoint_hidden, xyz_scale)
        # concat: one MLP over [feature, pos]; sum: the feature alone, then + pos
        in_dim = feature_dim + (width if combine == "concat" else 0)
        self.descriptor_mlp = mlp([in_dim, *hidden, width])
        self.config = {"name": self.name, **plain_config(config)}

    @property
    def input_dims(self) -> dict[str, int]:
        return {}

    def _features(self, cloud: Mapping[str, Tensor]) -> Tensor:
        """cloud -> (B, K, feature_dim)."""
        raise NotImplementedError

    def forward(self, cloud: Mapping[str, Tensor]) -> Tensor:
        """cloud: mapping of padded (B, K, ...) tensors (see the module docstring) -> (B, K, width)."""
        pos = self.keypoints(cloud["xyz"], cloud["scores"])
        features = self._features(cloud)
        if self.combine == "sum":
            return self.descriptor_mlp(features) + pos
        return self.descriptor_mlp(torch.cat([features, pos.to(features.dtype)], dim=-1))


class DescriptorEncoder(_EncoderBase):
    """`dfgat`: d_i = MLP_desc(F_i) + pos_i (sum, default) or MLP_desc([F_i, pos_i]) (concat)."""

    name = "dfgat"

    def __init__(
        self,
        width: int = 128,
        descriptor_dim: int = 32,
        hidden: Sequence[int] = (64, 128),
        combine: str = "sum",
        keypoint_hidden: Sequence[int] = (32, 64, 128),
        xyz_scale: float = 50.0,
    ):
        config = dict(
            width=width,
            descriptor_dim=descriptor_dim,
            hidden=hidden,
            combine=combine,
            keypoint_hidden=keypoint_hidden,
            xyz_scale=xyz_scale,
        )
        super().__init__(width, descriptor_dim, hidden, combine, keypoint_hidden, xyz_scale, config)
        self.descriptor_dim = descriptor_dim

    @property
    def input_dims(self) -> dict[str, int]:
        return {"descriptors": self.descriptor_dim}

    def _features(self, cloud: Mapping[str, Tensor]) -> Tensor:
        return cloud["descriptors"]


class GlobalDescriptorEncoder(_EncoderBase):
    """`global`: the dfgat encoder with the cloud's global feature joined early.

    MLP_desc([F_i, g / ||g||]) (+ pos_i), g: (B, G) broadcast to every keypoint. The first layer of a
    concatenation is W_F F_i + W_g g, and W_g g is the same for every keypoint of a cloud: it is
    computed once per cloud and added, which equals the concatenation without a (B, K, D + G) copy.
    """

    name = "global"

    def __init__(
        self,
        width: int = 128,
        descriptor_dim: int = 32,
        global_dim: int = 512,
        hidden: Sequence[int] = (64, 128),
        combine: str = "sum",
        keypoint_hidden: Sequence[int] = (32, 64, 128),
        xyz_scale: float = 50.0,
    ):
        if not hidden:
            raise ValueError("the global encoder needs at least one hidden layer to join the global feature")
        config = dict(
            width=width,
            descriptor_dim=descriptor_dim,
            global_dim=global_dim,
            hidden=hidden,
            combine=combine,
            keypoint_hidden=keypoint_hidden,
            xyz_scale=xyz_scale,
        )
        super().__init__(width, descriptor_dim, hidden, combine, keypoint_hidden, xyz_scale, config)
        self.descriptor_dim = descriptor_dim
        self.global_dim = global_dim
        # the global half of the first layer (no bias: descriptor_mlp's first layer has it)
        self.global_proj = nn.Linear(global_dim, hidden[0], bias=False)

    @property
    def input_dims(self) -> dict[str, int]:
        return {"descriptors": self.descriptor_dim, "global_feature": self.global_dim}

    def forward(self, cloud: Mapping[str, Tensor]) -> Tensor:
        pos = self.keypoints(cloud["xyz"], cloud["scores"])
        features = cloud["descriptors"]
        if self.combine == "concat":
            features = torch.cat([features, pos.to(features.dtype)], dim=-1)
        global_feature = nn.functional.normalize(cloud["global_feature"].float(), dim=-1)
        first, rest = self.descriptor_mlp[0], self.descriptor_mlp[1:]
        hidden = first(features) + self.global_proj(global_feature.to(features.dtype))[:, None, :]
        out = rest(hidden)
        return out + pos if self.combine == "sum" else out


class PatchPointNetEncoder(_EncoderBase):
    """`pointnet`: a small PointNet over each keypoint's patch, + pos_i.

    patches: (B, K, P, 3) offsets from the keypoint, divided by `patch_scale` metres -> shared MLP
    `point_hidden` per point -> max over the P points -> MLP_desc (+ pos_i).
    """

    name = "pointnet"

    def __init__(
        self,
        width: int = 128,
        point_hidden: Sequence[int] = (32, 64, 128),
        hidden: Sequence[int] = (128,),
        combine: str = "sum",
        keypoint_hidden: Sequence[int] = (32, 64, 128),
        xyz_scale: float = 50.0,
        patch_scale: float = 1.0,
    ):
        if not point_hidden:
            raise ValueError("point_hidden needs at least one layer")
        if patch_scale <= 0:
            raise ValueError(f"patch_scale must be positive, got {patch_scale}")
        config = dict(
            width=width,
            point_hidden=point_hidden,
            hidden=hidden,
            combine=combine,
            keypoint_hidden=keypoint_hidden,
            xyz_scale=xyz_scale,
            patch_scale=patch_scale,
        )
        super().__init__(width, point_hidden[-1], hidden, combine, keypoint_hidden, xyz_scale, config)
        self.patch_scale = float(patch_scale)
        # every layer of the shared point MLP is followed by a non-linearity before the max-pool
        self.point_mlp = nn.Sequential(mlp([3, *point_hidden]), nn.LayerNorm(point_hidden[-1]), nn.ReLU())

    def _features(self, cloud: Mapping[str, Tensor]) -> Tensor:
        per_point = self.point_mlp(cloud["patches"] / self.patch_scale)  # (B, K, P, C)
        return per_point.amax(dim=2)


class FPFHEncoder(_EncoderBase):
    """`mdgat`: the 33-d FPFH divided by its sum, through MLP_desc, + pos_i (MDGAT's encoder)."""

    name = "mdgat"
    FPFH_DIM = 33

    def __init__(
        self,
        width: int = 128,
        hidden: Sequence[int] = (64, 128),
        combine: str = "sum",
        keypoint_hidden: Sequence[int] = (32, 64, 128),
        xyz_scale: float = 50.0,
    ):
        config = dict(
            width=width, hidden=hidden, combine=combine, keypoint_hidden=keypoint_hidden, xyz_scale=xyz_scale
        )
        super().__init__(width, self.FPFH_DIM, hidden, combine, keypoint_hidden, xyz_scale, config)

    @property
    def input_dims(self) -> dict[str, int]:
        return {"fpfh": self.FPFH_DIM}

    def _features(self, cloud: Mapping[str, Tensor]) -> Tensor:
        fpfh = cloud["fpfh"]
        return fpfh / fpfh.sum(dim=-1, keepdim=True).clamp(min=1e-6)


ENCODERS: dict[str, type[_EncoderBase]] = {
    cls.name: cls for cls in (DescriptorEncoder, GlobalDescriptorEncoder, PatchPointNetEncoder, FPFHEncoder)
}


def build_encoder(config: Mapping[str, Any]) -> nn.Module:
    """An encoder's recorded `config` (with its `name`) -> a fresh encoder of that kind."""
    settings = dict(config)
    name = settings.pop("name")
    if name not in ENCODERS:
        raise ValueError(f"unknown encoder {name!r}; expected one of {sorted(ENCODERS)}")
    return ENCODERS[name](**settings)


def plain_config(value: Any) -> Any:
    """Config values (tuples, OmegaConf lists) -> plain lists/dicts that torch's safe unpickler accepts."""
    if isinstance(value, Mapping):
        return {str(k): plain_config(v) for k, v in value.items()}
    if isinstance(value, Sequence) and not isinstance(value, str):
        return [plain_config(v) for v in value]
    return value
