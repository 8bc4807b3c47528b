# Seed 001's lighting 3D marker: three 40 mm LED spheres (red, green, blue) on a 100 mm box.
# Marker frame: origin at the centre of the box face, x right, y down, z into the station (away
# from an AUV that faces it squarely), so the pose is the identity when the camera looks straight
# at it. Positions in metres. hue_deg: [min, max] degrees 0-360 (min > max wraps through 0); a
# mapping {left: [...], right: [...]} gives each camera its own range (Table 2 shows they differ).
# These ranges suit the simulator's renderer and ordinary RGB LEDs; calibrate a physical marker
# with `cormorant marker hue`.
name: seed001-rgb
# the box face (marker z = 0) carries the balls: the red and green ones are sunk into it to their
# centres, so the face (100 x 100 mm) hides the part of them behind it
face_z_m: 0.0
face_half_m: [0.05, 0.05]
spheres:
  - color: red
    hue_deg: {left: [340, 20], right: [338, 22]}
    radius_m: 0.02
    position_m: [-0.05, 0.035, 0.0]
  - color: green
    hue_deg: {left: [90, 150], right: [88, 152]}
    radius_m: 0.02
    position_m: [0.05, 0.035, 0.0]
  - color: blue
    hue_deg: {left: [200, 250], right: [198, 252]}
    radius_m: 0.02
    position_m: [0.0, -0.045, -0.05]
