# The campaign's training sensors (recipe=campaign): streets scanned by the spinning presets of
# `mixed` and by the rosette sensor (narrow field, forward-looking), indoor storeys by the solid-state
# wide-field grid, the rosette and the wide-field OS0 heads; each sequence's sensor then randomised
# (as `randomized`, without beam_stride: a rosette steers one beam, there are no lasers to thin; the
# presets already span 16 to 128 beams). No drive of the new-sensor issue's test drives (their
# generator seeds 11-13) is scanned here: the campaign's data has a seed of its own.
#   dfgat-synth data=synthetic_campaign sensor=campaign
name: campaign
choices: [hdl64, hdl32, vlp16, os1_64, pandar128, livox_avia, livox_avia]
indoor_choices: [solid_state_wide, solid_state_wide, livox_avia, livox_avia, os0_64, os1_64]
randomize:
  mount_height: [0.6, 2.0]
  tilt_deg: 4.0
  fov_scale: [0.85, 1.2]
  azimuth_step_scale: [0.7, 1.5]
  range_noise_std: [0.01, 0.04]
  dropout: [0.0, 0.15]
# each sensor as often as it should be, not as a draw falls: the 14 train streets are 4 rosette,
# 3 HDL-64E, 2 each of HDL-32E, OS1-64 and Pandar128, 1 VLP-16; the 8 train storeys 3 solid-state,
# 2 rosette, 2 OS0-64, 1 OS1-64; validation and test each hold a rosette and a spinning street, a
# solid-state and a rosette storey
by_sequence:
  0: livox_avia
  1: hdl64
  2: livox_avia
  3: hdl32
  4: os1_64
  5: pandar128
  6: livox_avia
  7: hdl64
  8: vlp16
  9: livox_avia
  10: hdl32
  11: os1_64
  12: pandar128
  13: hdl64
  14: livox_avia
  15: vlp16
  16: livox_avia
  17: hdl64
  18: solid_state_wide
  19: livox_avia
  20: os0_64
  21: solid_state_wide
  22: os1_64
  23: livox_avia
  24: os0_64
  25: solid_state_wide
  26: solid_state_wide
  27: livox_avia
  28: solid_state_wide
  29: livox_avia
