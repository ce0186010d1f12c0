# Livox Avia (Mid-70 class): a non-repetitive rosette. One beam steered by two counter-rotating Risley
# prisms over about 70.4 x 77.2 degrees (horizontal x vertical), looking forward along x; 240k points/s,
# so a 0.1 s frame holds 24,000 points laid along petals, and the coverage grows with the integration
# time (1 s is nearly uniform): `integration_s` is the frame's time and sets the points per frame.
# Consecutive frames trace different petals (the pattern goes on from each frame's time). Range 190 m
# (the public 190-450 m; indoors it never matters), about 2 cm noise, returns from 1 m. The prism rates
# are not a public figure: two rates of no simple ratio, about 200 petals a second.
# Mounted at 1.2 m: carried by hand or on a robot's mast at chest height, so that the forward-looking
# field of view (38.6 degrees below the axis) meets the floor 1.5 m ahead and still sees the ceiling.
name: livox_avia
pattern: rosette
horizontal_fov_deg: 70.4
vertical_fov_deg: 77.2
points_per_second: 240000
integration_s: 0.1
prism_rates_hz: [121.57, 77.73]
max_range: 190.0
min_range: 1.0
range_noise_std: 0.02
dropout: 0.02
mount_height: 1.2
