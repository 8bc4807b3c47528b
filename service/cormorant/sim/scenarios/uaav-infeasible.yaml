# Outside the clampable region (Phi > 0 in eq 3 of seed 000): theta_max(0.12, 0.05) = 14 deg but
# the gear lands at 30 deg. Closing the jaws jams the gear; the service should not clamp.
name: uaav-infeasible
profile: uaav
description: landing angle beyond theta_max; clamping jams
duration_s: 45
uaav:
  object: gear
  offset_x_m: 0.12
  offset_y_m: 0.05
  angle_deg: 30
expect: {outcome: refused}
