# A live UAAV lands with a small offset, sits hovering (hydrodynamic fluctuation), then signals
# take-off by pressing down and lifts off once the jaws open (seed 000, Fig. 6).
name: uaav-nominal
profile: uaav
description: nominal landing, hold, take-off intent by pressing down, lift-off after release
duration_s: 60
uaav:
  object: gear
  offset_x_m: 0.03
  offset_y_m: 0.02
  angle_deg: 6
expect: {outcome: released}
