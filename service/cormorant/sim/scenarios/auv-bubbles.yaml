# Seed 001's bubble disturbance: a bubble curtain rises between the AUV and the station while it
# docks (the marker's spheres are partly hidden by bright rings now and then).
name: auv-bubbles
profile: auv
description: dockings through a rising bubble curtain
duration_s: 300
water:
  bubbles_per_s: 60
auv:
  start_distance_m: 0.95
  dockings: 3
expect: {outcome: docked}
