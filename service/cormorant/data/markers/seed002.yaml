# Seed 002's variant for the BlueROV2 docking: red, green and blue 40 mm spheres set as a
# triangle on a 100 x 100 x 100 mm waterproof box, the blue one on a standoff for depth.
name: seed002-rgb
# the box face (marker z = 0) carries the balls: the red and green ones are sunk into it to their
# centres, so the face (100 x 100 mm) hides the part of them behind it
face_z_m: 0.0
face_half_m: [0.05, 0.05]
spheres:
  - color: red
    hue_deg: {left: [340, 20], right: [340, 20]}
    radius_m: 0.02
    position_m: [-0.06, 0.0, 0.0]
  - color: green
    hue_deg: {left: [90, 150], right: [90, 150]}
    radius_m: 0.02
    position_m: [0.06, 0.0, 0.0]
  - color: blue
    hue_deg: {left: [200, 250], right: [200, 250]}
    radius_m: 0.02
    position_m: [0.0, -0.07, -0.04]
