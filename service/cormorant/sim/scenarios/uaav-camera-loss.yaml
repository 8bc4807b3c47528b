# The nominal landing, but the stereo camera stops mid-trial (the runner applies the fault).
name: uaav-camera-loss
profile: uaav
description: nominal landing; the stereo camera stops at t = 6 s
duration_s: 45
uaav:
  offset_x_m: 0.03
  offset_y_m: 0.02
  angle_deg: 6
faults:
  - {t_s: 6.0, device: stereo, kind: stop}
expect: {outcome: emergency}
