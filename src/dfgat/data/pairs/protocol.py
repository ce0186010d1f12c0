"""A pair protocol's settings (which scans to pair, how the ground truth is refined) and one pair."""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from dfgat.files.digests import json_sha1

log = logging.getLogger(__name__)


FORMAT_VERSION = 1
COLUMNS = ["sequence", "ref_frame", "src_frame", "distance", "overlap", "icp_fitness", "icp_rmse"] + [
    f"T{r}{c}" for r in range(3) for c in range(4)
]


class PairListError(ValueError):
    """A pair list that does not belong to the protocol asked for, or a malformed one."""


@dataclass(frozen=True)
class IcpSettings:
    enabled: bool = True
    max_correspondence_distance: float = 0.2
    max_iteration: int = 200
    voxel_size: float = 0.05
    method: str = "point_to_point"
    min_fitness: float = 0.0
    # a pair whose ICP moves its starting pose further than this is dropped: the start (odometry, GPS)
    # was off by more than ICP can be trusted to fix; None: no limit
    max_correction_m: float | None = None
    max_correction_deg: float | None = None


@dataclass(frozen=True)
class PairProtocol:
    """The rules of one pair protocol."""

    name: str
    splits: Mapping[str, Sequence[int]]
    partner: str = "last_within"  # last_within | first_beyond | random_within | overlap
    min_distance: float = 10.0
    max_distance: float | None = None
    lookahead: int = 100
    hop: bool = True  # after a pair (i, j), continue from j + 1 rather than i + 1
    frame_stride: int = 1
    exclude: Sequence[Sequence[int]] = ()  # (sequence, ref_frame, src_frame) triples to drop
    min_overlap: float = 0.0
    min_matching_voxels: int = 0
    overlap_voxel_size: float = 0.3
    icp: IcpSettings = field(default_factory=IcpSettings)
    seed: int = 0
    # split -> [start, end): the share of each sequence's frames (in time order) both frames of the
    # split's pairs lie in; a split not named here uses every frame
    time_split: Mapping[str, Sequence[float]] = field(default_factory=dict)
    # random_within only: more [min, max] distance bands (metres), each giving every frame one more
    # random partner (a dense protocol: partners at 0-11 m and 5-30 m from every frame)
    extra_bands: Sequence[Sequence[float]] = ()
    # overlap only (partners chosen by the overlap their scans are predicted to have, from the poses):
    # up to `partners_per_frame` partners per frame whose predicted shared-voxel share (voxels of
    # `predicted_overlap_voxel_size` m) lies in [min_predicted_overlap, max_predicted_overlap], spread
    # over the candidates' distances; with `distance_band_of_median_range` [low, high] the distance
    # band is that many times the drive's median point range instead of [min_distance, max_distance]
    partners_per_frame: int = 1
    min_predicted_overlap: float = 0.3
    max_predicted_overlap: float = 1.0
    predicted_overlap_voxel_size: float = 0.5
    distance_band_of_median_range: Sequence[float] | None = None

    PARTNERS = ("last_within", "first_beyond", "random_within", "overlap")
    # the overlap partner's settings: hashed only when set otherwise than their field defaults, so
    # the lists of the distance rules keep the fingerprints they were written with
    OVERLAP_SETTINGS = (
        "partners_per_frame",
        "min_predicted_overlap",
        "max_predicted_overlap",
        "predicted_overlap_voxel_size",
        "distance_band_of_median_range",
    )

    def _overlap_settings_changed(self) -> list[str]:
        """The overlap settings that differ from their field defaults."""
        fields = self.__dataclass_fields__
        return [key for key in self.OVERLAP_SETTINGS if getattr(self, key) != fields[key].default]

    def __post_init__(self) -> None:
        if self.partner not in self.PARTNERS:
            raise ValueError(
                f"protocol {self.name!r}: partner {self.partner!r} is not one of {self.PARTNERS}"
            )
        if self.max_distance is not None and self.max_distance < self.min_distance:
            raise ValueError(
                f"protocol {self.name!r}: max_distance {self.max_distance} < min_distance {self.min_distance}"
            )
        for band in self.extra_bands:
            if self.partner != "random_within" or self.hop:
                raise ValueError(
                    f"protocol {self.name!r}: extra_bands need partner 'random_within' and hop false "
                    f"(got partner {self.partner!r}, hop {self.hop})"
                )
            if len(band) != 2 or not 0.0 <= band[0] <= band[1]:
                raise ValueError(
                    f"protocol {self.name!r}: extra band {list(band)}; expected [min, max] metres with 0 <= min <= max"
                )
        self._check_overlap_settings()
        for split, share in self.time_split.items():
            if split not in self.splits:
                raise ValueError(
                    f"protocol {self.name!r}: time_split names split {split!r}; its splits are {sorted(self.splits)}"
                )
            if len(share) != 2 or not 0.0 <= share[0] < share[1] <= 1.0:
                raise ValueError(
                    f"protocol {self.name!r}: time_split.{split} = {list(share)}; expected [start, end) "
                    "with 0 <= start < end <= 1 (shares of the drive's frames)"
                )

    def _check_overlap_settings(self) -> None:
        changed = sorted(self._overlap_settings_changed())
        if changed and self.partner != "overlap":
            raise ValueError(
                f"protocol {self.name!r}: {', '.join(changed)} apply to partner 'overlap' only "
                f"(got partner {self.partner!r})"
            )
        if self.partners_per_frame < 1:
            raise ValueError(
                f"protocol {self.name!r}: partners_per_frame {self.partners_per_frame}; expected >= 1"
            )
        if not 0.0 <= self.min_predicted_overlap <= self.max_predicted_overlap <= 1.0:
            raise ValueError(
                f"protocol {self.name!r}: predicted overlap band [{self.min_predicted_overlap}, "
                f"{self.max_predicted_overlap}]; expected 0 <= min <= max <= 1"
            )
        if self.predicted_overlap_voxel_size <= 0:
            raise ValueError(
                f"protocol {self.name!r}: predicted_overlap_voxel_size {self.predicted_overlap_voxel_size}; "
                "expected > 0 metres"
            )
        band = self.distance_band_of_median_range
        if band is not None and (len(band) != 2 or not 0.0 <= band[0] <= band[1]):
            raise ValueError(
                f"protocol {self.name!r}: distance_band_of_median_range {list(band)}; expected "
                "[low, high] multiples of the drive's median point range, 0 <= low <= high"
            )

    @classmethod
    def from_config(cls, config: Mapping[str, Any]) -> PairProtocol:
        settings = dict(config)
        unknown = set(settings) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValueError(
                f"protocol {settings.get('name')!r}: unknown settings {sorted(unknown)}; "
                f"expected some of {sorted(cls.__dataclass_fields__)}"
            )
        settings["icp"] = IcpSettings(**dict(settings.get("icp") or {}))
        settings["splits"] = {
            split: [int(s) for s in seqs] for split, seqs in dict(settings["splits"]).items()
        }
        settings["exclude"] = tuple(tuple(int(v) for v in triple) for triple in settings.get("exclude") or ())
        settings["time_split"] = {
            split: [float(v) for v in share]
            for split, share in dict(settings.get("time_split") or {}).items()
        }
        settings["extra_bands"] = tuple(
            tuple(float(v) for v in band) for band in settings.get("extra_bands") or ()
        )
        if settings.get("distance_band_of_median_range") is not None:
            settings["distance_band_of_median_range"] = tuple(
                float(v) for v in settings["distance_band_of_median_range"]
            )
        return cls(**settings)

    def to_dict(self) -> dict[str, Any]:
        """Every setting as plain JSON values (what the fingerprint hashes)."""
        settings = asdict(self)
        # settings added later are hashed only when set, so lists built before them keep their fingerprint
        for key in ("max_correction_m", "max_correction_deg"):
            if settings["icp"].get(key) is None:
                settings["icp"].pop(key, None)
        settings["time_split"] = {split: list(share) for split, share in self.time_split.items()}
        if not settings["time_split"]:
            settings.pop("time_split")
        settings["extra_bands"] = [list(band) for band in self.extra_bands]
        if not settings["extra_bands"]:
            settings.pop("extra_bands")
        changed = self._overlap_settings_changed()
        for key in self.OVERLAP_SETTINGS:
            if key not in changed:
                settings.pop(key)
        if self.distance_band_of_median_range is not None:
            settings["distance_band_of_median_range"] = list(self.distance_band_of_median_range)
        settings["splits"] = {split: list(sequences) for split, sequences in self.splits.items()}
        settings["exclude"] = [list(triple) for triple in self.exclude]
        return settings

    @property
    def fingerprint(self) -> str:
        return json_sha1(self.to_dict(), 12)

    def frame_range(self, split: str, num_frames: int) -> tuple[int, int]:
        """The frames [first, stop) a split's pairs may use in a sequence of `num_frames` scans."""
        start, end = self.time_split.get(split, (0.0, 1.0))
        return int(round(start * num_frames)), int(round(end * num_frames))


@dataclass
class Pair:
    """One registration pair: the source scan `src_frame` and the reference scan `ref_frame` of a
    sequence, and T mapping source points into the reference frame (src first, as everywhere in
    dfgat; the pair-list rows and the protocols' exclude triples keep KITTI's (sequence, i, j) order,
    i the reference)."""

    sequence: int
    src_frame: int
    ref_frame: int
    distance: float
    transform: np.ndarray  # (4, 4) src -> ref, ICP-refined when the protocol refines
    overlap: float = float("nan")
    icp_fitness: float = float("nan")
    icp_rmse: float = float("nan")

    @property
    def key(self) -> tuple[int, int, int]:
        """(sequence, ref_frame, src_frame): the order of the pair-list rows and the exclude triples."""
        return (self.sequence, self.ref_frame, self.src_frame)

    def to_row(self) -> list[str]:
        values = [str(self.sequence), str(self.ref_frame), str(self.src_frame)]
        values += [f"{v:.6f}" for v in (self.distance, self.overlap, self.icp_fitness, self.icp_rmse)]
        values += [f"{v:.10e}" for v in self.transform[:3, :4].reshape(-1)]
        return values

    @classmethod
    def from_row(cls, values: Sequence[str]) -> Pair:
        transform = np.eye(4)
        transform[:3, :4] = np.array(values[7:19], dtype=np.float64).reshape(3, 4)
        return cls(
            sequence=int(values[0]),
            ref_frame=int(values[1]),
            src_frame=int(values[2]),
            distance=float(values[3]),
            overlap=float(values[4]),
            icp_fitness=float(values[5]),
            icp_rmse=float(values[6]),
            transform=transform,
        )
