"""Pair protocols: which scans to pair, ICP-refined ground truth, and the resumable pair-list files.

A pair (sequence, ref_frame i, src_frame j) carries T_ij, the transform that maps the source scan j
into the reference scan i's LiDAR frame, refined by ICP from the raw poses when the protocol asks.

Partners are chosen from the poses by the protocol's rule (a distance rule, or `overlap`: partners
whose scans, placed by the poses, share enough voxels), or, for a drive whose ground-truth pairs
the user gave (a pairs file in its sequence folder, `dfgat.data.ground_truth_pairs`), are those pairs. A
protocol's `time_split` cuts one drive into splits by time: a split keeps the pairs whose two frames
both lie in its share of the drive (e.g. train on the first 65 %, test on the last 25 %).

A pair list is a tab-separated file per split with a commented header naming the protocol and a
fingerprint of its settings, so a list written under other settings is never silently reused, and the
content hash of every scan its pairs use, so a scan rewritten since (same name, same size, other
points) refuses the list by name instead of being evaluated against a stale ground truth.
"""

from dfgat.data.pairs.build import build_pair_lists, icp_drop_reason
from dfgat.data.pairs.lists import (
    data_fingerprint,
    pair_list_path,
    read_pair_list,
    scan_digests,
    scans_fingerprint,
    write_pair_list,
)
from dfgat.data.pairs.protocol import COLUMNS, FORMAT_VERSION, IcpSettings, Pair, PairListError, PairProtocol
from dfgat.data.pairs.selection import (
    overlap_distance_band,
    select_frame_pairs,
    select_overlap_pairs,
    shared_voxel_share,
    world_voxel_keys,
)

__all__ = [
    "COLUMNS",
    "FORMAT_VERSION",
    "IcpSettings",
    "Pair",
    "PairListError",
    "PairProtocol",
    "build_pair_lists",
    "data_fingerprint",
    "icp_drop_reason",
    "overlap_distance_band",
    "pair_list_path",
    "read_pair_list",
    "scan_digests",
    "scans_fingerprint",
    "select_frame_pairs",
    "select_overlap_pairs",
    "shared_voxel_share",
    "world_voxel_keys",
    "write_pair_list",
]
