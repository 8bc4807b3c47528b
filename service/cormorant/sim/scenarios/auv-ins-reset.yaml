# Seed 001 section 4.3: INS/DVL dead reckoning drifts during the approach; the station's vision
# docks the vehicle and the service resets the INS error (nav_reset) at docking.
name: auv-ins-reset
profile: auv
description: INS drift accumulates; the service resets it at docking
duration_s: 300
auv:
  start_distance_m: 1.6
  start_lateral_m: 0.12
  start_yaw_deg: 8
  ins_bias_mps: [0.012, -0.008, 0.002]
  ins_bias_walk: 0.002
  ins_yaw_drift_radps: 0.001
  dockings: 2
expect: {outcome: docked, ins_reset: true}
