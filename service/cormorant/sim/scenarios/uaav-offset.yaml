# Landing near the edge of the shovel chamfer's feasible region (eqs 1-3 of seed 000 with the
# default clamp: theta_max(0.12, 0) = 30.4 deg, so 30 deg is just feasible). Override
# offset_x_m / offset_y_m / angle_deg to explore the map.
name: uaav-offset
profile: uaav
description: landing with a large offset and angle, still inside the clampable region
duration_s: 60
uaav:
  object: gear
  offset_x_m: 0.12
  offset_y_m: 0.0
  angle_deg: 30
expect: {outcome: released}
