# Seed 001 as published: the same geometry with Table 2's hue ranges of the authors' cameras
# (their hue scale is camera-specific; these do not suit our simulator). Kept for comparison and
# as an example of per-camera ranges.
name: seed001-table2
# the box face (marker z = 0) carries the balls: the red and green ones are sunk into it to their
# centres, so the face (100 x 100 mm) hides the part of them behind it
face_z_m: 0.0
face_half_m: [0.05, 0.05]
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
