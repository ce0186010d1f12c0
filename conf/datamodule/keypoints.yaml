# Pairs for the matcher: both frames of each pair read from the keypoint cache (dfgat-extract),
# padded to K keypoints with masks. src = source, ref = reference; the transform maps src into ref.
_target_: dfgat.lit.keypoint_datamodule.KeypointPairDataModule
_convert_: all
cache_dir: ${cache_dir}
pairs_dir: ${paths.pairs_dir}
protocol: ${protocol}
splits: {train: train, val: val, test: test}  # role -> pair-list split
batch_size: 8
num_workers: 2
num_keypoints: 256          # the paper's K; clouds with fewer keypoints are padded
train_random_headings: true # each side of a training pair at a random cached heading
eval_src_heading: 0         # e.g. 1: every val/test source turned (the robustness setting)
