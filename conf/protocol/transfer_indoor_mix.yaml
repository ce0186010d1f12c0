# `transfer` pairs on data=synthetic_indoor_mix: street drives 00-15 and indoor storeys 22-27 train,
# 16-18 and 28 validate, 19-21 and 29 test.
#   dfgat-pairs data=synthetic_indoor_mix protocol=transfer_indoor_mix
defaults:
  - transfer
  - _self_
name: transfer_indoor_mix
splits:
  train: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 22, 23, 24, 25, 26, 27]
  val: [16, 17, 18, 28]
  test: [19, 20, 21, 29]
