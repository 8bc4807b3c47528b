# Seed 002: a BlueROV2 (11.5 kg; damping after published BlueROV2 identifications) docks on the
# seed 002 marker with the seed 002 tolerance (+-40 mm / +-5 deg). The station is the same as in
# the seed 001 scenarios (d_f = 220 mm, what the service's docking control expects by default;
# seed 002's own rig stopped at 350 mm: set d_f_m and the service's final distance together).
name: auv-bluerov
profile: auv
description: BlueROV2 dockings on the seed 002 marker
duration_s: 400
auv:
  marker: seed002
  start_distance_m: 0.8
  start_lateral_m: 0.03
  start_yaw_deg: 3
  mass_kg: 11.5
  added_mass_frac: [0.48, 0.6, 1.0, 0.8]
  inertia_z_kgm2: 0.16
  damping_lin: [4.0, 6.2, 5.2, 0.07]
  damping_quad: [18.2, 21.7, 37.0, 1.55]
  force_max: [30.0, 25.0, 25.0, 4.0]
  velocity_gain_per_s: 2.0
  thruster_tau_s: 0.12
  sway_yaw_coupling_m: 0.01
  dockings: 3
expect: {outcome: docked}
