# A solid-state wide-field sensor for robots indoors (RoboSense E1R class, Ouster flash class): a fixed
# array of 192 x 144 rays over about 120 x 90 degrees (horizontal x vertical, 0.625 degrees apart),
# looking forward along x, read out column by column over each 0.1 s frame: 27,648 rays, so 10-30k
# points a scan, dense in the near field. Range about 30 m, about 3 cm noise, returns from 0.1 m.
# Mounted at 0.6 m: on the front of a small service robot or AGV, the class's usual place; its
# 45 degrees below the axis meet the floor 0.6 m ahead and 45 degrees above still reach the ceiling.
name: solid_state_wide
pattern: grid
horizontal_fov_deg: 120.0
vertical_fov_deg: 90.0
grid_columns: 192
grid_rows: 144
max_range: 30.0
min_range: 0.1
range_noise_std: 0.03
dropout: 0.02
mount_height: 0.6
