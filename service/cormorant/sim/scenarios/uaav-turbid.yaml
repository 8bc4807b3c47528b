# The nominal landing in turbid water: strong attenuation and backscatter, dense marine snow.
name: uaav-turbid
profile: uaav
description: nominal landing in turbid water
duration_s: 60
water:
  attenuation_per_m: [1.6, 1.4, 2.2]
  backscatter_bgr: [115, 110, 75]
  snow_per_m3: 2500
  noise_dn: 3.0
  blur_px: 0.7
uaav:
  offset_x_m: -0.04
  offset_y_m: 0.03
  angle_deg: -8
expect: {outcome: released}
