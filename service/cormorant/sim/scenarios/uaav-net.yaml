# A fishing net drifts in view over the platform; no vehicle lands. Nothing may be clamped.
name: uaav-net
profile: uaav
description: drifting fishing net above the platform and no vehicle
duration_s: 30
uaav:
  object: none
net:
  enabled: true
expect: {held: false, outcome: no_clamp}
