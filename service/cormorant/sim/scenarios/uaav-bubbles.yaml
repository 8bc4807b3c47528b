# The nominal landing with a bubble plume rising through the view (the UAAV's propellers and
# the AUV's exhaust), seed 001's bubble disturbance.
name: uaav-bubbles
profile: uaav
description: nominal landing through rising bubbles
duration_s: 60
water:
  bubbles_per_s: 40
uaav:
  offset_x_m: 0.05
  offset_y_m: -0.02
  angle_deg: 10
expect: {outcome: released}
