# `randomized`, and indoor sequences (data.generator.indoor_sequences) scanned by one of the sensors
# carried through buildings: the 90-degree OS0 most often, also 64-, 32- and 16-beam heads.
#   dfgat-synth data=synthetic_indoor_mix sensor=randomized_indoor
defaults:
  - randomized
  - _self_
name: randomized_indoor
indoor_choices: [os0_64, os0_64, os1_64, hdl32, vlp16]
