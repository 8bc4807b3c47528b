# Seed 001 as published: the same geometry with Table 2's hue ranges of the authors' cameras
# (their hue scale is camera-specific; these do not suit our simulator). Kept for comparison and
# as an example of per-camera ranges.
name: seed001-table2
spheres:
  - color: red
    hue_deg: {left: [160, 200], right: [160, 200]}
    radius_m: 0.02
    position_m: [-0.05, 0.035, 0.0]
  - color: green
    hue_deg: {left: [250, 340], right: [260, 320]}
    radius_m: 0.02
    position_m: [0.05, 0.035, 0.0]
  - color: blue
    hue_deg: {left: [20, 70], right: [0, 60]}
    radius_m: 0.02
    position_m: [0.0, -0.045, -0.05]
