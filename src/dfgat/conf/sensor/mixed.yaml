# One sensor per sequence, drawn from `choices` with the dataset seed (the same seed, the same draw).
# `presets` carries each choice's parameters; a choice missing here falls back to the built-in preset.
name: mixed
choices: [hdl64, hdl32, vlp16, os1_64, pandar128]
presets:
  hdl64:
    blocks:
      - {top: 2.0, bottom: -8.33, count: 32}
      - {top: -8.87, bottom: -24.9, count: 32}
    azimuth_step_deg: 0.176
    max_range: 120.0
    min_range: 2.0
    range_noise_std: 0.02
    dropout: 0.02
    mount_height: 1.73
  hdl32:
    blocks:
      - {top: 10.67, bottom: -30.67, count: 32}
    azimuth_step_deg: 0.16
    max_range: 100.0
    min_range: 1.0
    range_noise_std: 0.02
    dropout: 0.02
    mount_height: 1.73
  vlp16:
    blocks:
      - {top: 15.0, bottom: -15.0, count: 16}
    azimuth_step_deg: 0.2
    max_range: 100.0
    min_range: 0.9
    range_noise_std: 0.03
    dropout: 0.02
    mount_height: 1.73
  os1_64:
    blocks:
      - {top: 22.5, bottom: -22.5, count: 64}
    azimuth_step_deg: 0.3515625
    max_range: 120.0
    min_range: 0.8
    range_noise_std: 0.03
    dropout: 0.02
    mount_height: 1.73
  pandar128:
    blocks:
      - {top: 15.0, bottom: 3.0, count: 13}
      - {top: 2.0, bottom: -6.0, count: 64}
      - {top: -6.37, bottom: -25.0, count: 51}
    azimuth_step_deg: 0.2
    max_range: 200.0
    min_range: 0.5
    range_noise_std: 0.02
    dropout: 0.02
    mount_height: 1.73
