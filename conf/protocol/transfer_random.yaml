# `transfer` pairs on the 22 drives of data=synthetic_random: 00-15 train, 16-18 val, 19-21 test.
#   dfgat-pairs data=synthetic_random protocol=transfer_random
defaults:
  - transfer
  - _self_
name: transfer_random
splits:
  train: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15]
  val: [16, 17, 18]
  test: [19, 20, 21]
