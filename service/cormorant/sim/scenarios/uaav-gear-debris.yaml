# A live UAAV lands among pebbles and shells lying on the deck: between its skids and beyond
# their ends, none of them between a jaw and a skid. The gear is measured through them, their
# weight is part of the empty platform's tare, and nothing blocks the jaws: it docks and
# releases as the nominal landing does. Override clutter__in_sweep (e.g. [1, 2]) to put some
# between a jaw and a skid: then the chart refuses to close while they are there.
name: uaav-gear-debris
profile: uaav
description: landing among 3-12 pebbles and shells on the deck, none in the jaws' sweep
duration_s: 60
uaav:
  object: gear
  offset_x_m: 0.02
  offset_y_m: 0.01
  angle_deg: 8
clutter:
  count: [3, 12]
  in_sweep: [0, 0]
expect: {outcome: released}
