# Seed 001 section 4.1: the AUV starts about 0.95 m in front of the station's marker, facing it,
# and docks repeatedly (d_f = 220 mm; back to d_s = 600 mm between dockings).
name: auv-iterative
profile: auv
description: repeated dockings from 0.95 m in still water
duration_s: 600
auv:
  start_distance_m: 0.95
  start_lateral_m: 0.04
  start_vertical_m: -0.03
  start_yaw_deg: 4
  dockings: 10
expect: {outcome: docked, dockings: 10}
