# Both at once in turbid water: a landing among pebbles and shells (some between a jaw and a
# skid) under a low drifting net (as uaav-gear-net), with the optics of uaav-turbid.
name: uaav-gear-clutter-turbid
profile: uaav
description: landing among pebbles and shells under a draped net, in turbid water
duration_s: 45
water:
  attenuation_per_m: [1.6, 1.4, 2.2]
  backscatter_bgr: [115, 110, 75]
  snow_per_m3: 2500
  noise_dn: 3.0
  blur_px: 0.7
uaav:
  object: gear
  offset_x_m: 0.03
  offset_y_m: -0.01
  angle_deg: 10
clutter:
  count: [3, 12]
  in_sweep: [0, 2]
net:
  enabled: true
  drape: true
  height_m: 0.055
  wave_m: 0.03
  mesh_m: 0.07
  size_m: [0.55, 0.50]
  start_m: [0.01, 0.0]
  drift_mps: [0.002, 0.001]
expect: {held: false, outcome: refused}
