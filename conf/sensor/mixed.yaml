# One sensor per sequence, drawn from `choices` with the dataset seed (the same seed, the same draw).
# Each choice is a preset of conf/sensor/ (its one copy); `presets: {name: {...}}` here would override one.
name: mixed
choices: [hdl64, hdl32, vlp16, os1_64, pandar128]
