# The nominal landing, but the stereo camera stops mid-trial (the runner applies the fault), once
# the vehicle is locked: the station holds it (a stopped camera is no reason to open the clamp),
# raises the alarm, and releases it on the vehicle's own release intent.
name: uaav-camera-loss
profile: uaav
description: nominal landing; the stereo camera stops at t = 6 s, while locked
duration_s: 45
uaav:
  offset_x_m: 0.03
  offset_y_m: 0.02
  angle_deg: 6
faults:
  - {t_s: 6.0, device: stereo, kind: stop}
expect: {outcome: released}
