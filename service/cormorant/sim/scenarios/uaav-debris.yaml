# A static block sinks and settles on the platform: a load without the fluctuation of a live
# vehicle, and not two skids. Nothing may be clamped (or an emergency release if it was).
name: uaav-debris
profile: uaav
description: static debris settles on the platform
duration_s: 30
uaav:
  object: debris
  offset_x_m: 0.02
  offset_y_m: 0.03
  angle_deg: 20
  descent_speed_mps: 0.08
expect: {held: false}  # no clamp, or an emergency release of a static load
