# Seed 001 section 4.2: an external force pushes the AUV sideways and turns it mid-docking.
name: auv-push
profile: auv
description: an external push mid-docking, in a weak current
duration_s: 240
water:
  current_mps: [0.0, 0.01, 0.0]
auv:
  start_distance_m: 0.95
  dockings: 1
  push: {t_s: 14.0, duration_s: 1.5, force_n: [-20.0, 110.0, 0.0], torque_nm: 40.0}
expect: {outcome: docked}
