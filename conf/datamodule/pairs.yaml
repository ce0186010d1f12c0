_target_: dfgat.lit.datamodules.KittiPairDataModule
_convert_: all
root: ${data.root}
pairs_dir: ${paths.pairs_dir}
protocol: ${protocol}
voxel_size: 0.3
batch_size: 1
num_workers: 2
augmentation:
  yaw_range_deg: 180.0
  roll_pitch_range_deg: 2.0
  jitter_std: 0.01
  jitter_clip: 0.05
  rotate_src: true
  rotate_ref: true
# applied to validation and test pairs, with a fixed seed; e.g. the robustness setting
# `+datamodule.eval_augmentation={yaw_range_deg:180,roll_pitch_range_deg:0,jitter_std:0,rotate_ref:false}`
eval_augmentation: null
eval_seed: 0
max_eval_pairs: null  # e.g. 60: a long val list thinned to 60 pairs, evenly spaced over its drives
epoch_seed: null      # e.g. ${seed}: each epoch's order and augmentation from [seed, epoch], so a resumed run repeats
