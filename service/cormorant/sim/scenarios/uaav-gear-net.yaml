# A live UAAV lands under a fishing net drifting a few centimetres above the platform. The net
# undulates; where it comes down it lies on what is beneath it (the skids, the jaws, the deck),
# so its strands cross the skids and some hang between a skid and a jaw. The gear is measured
# between the strands; the chart refuses to close while a strand is in the jaws' sweep (the jaws
# would trap the net), so this trial never clamps.
name: uaav-gear-net
profile: uaav
description: landing under a low drifting net, strands across the skids and in the sweep
duration_s: 45
uaav:
  object: gear
  offset_x_m: -0.02
  offset_y_m: 0.02
  angle_deg: -6
net:
  enabled: true
  drape: true
  height_m: 0.055
  wave_m: 0.03
  mesh_m: 0.07
  size_m: [0.55, 0.50]
  start_m: [0.0, 0.02]
  drift_mps: [0.002, 0.001]
expect: {held: false, outcome: refused}
