# Dockings in turbid water (seed 001 refs 15-16: visibility against turbidity and distance): the
# LEDs fade and the veiling light rises with range; the marker is first seen nearer.
name: auv-turbid
profile: auv
description: dockings in turbid water
duration_s: 300
water:
  attenuation_per_m: [0.9, 0.8, 1.3]
  backscatter_bgr: [110, 105, 70]
  snow_per_m3: 1500
  noise_dn: 3.0
  blur_px: 0.6
auv:
  start_distance_m: 0.95
  dockings: 3
expect: {outcome: docked}
