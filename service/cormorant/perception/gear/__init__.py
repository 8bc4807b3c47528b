"""Gear perception: the landing gear's two skids measured by stereo, among clutter.

``pipeline`` runs one pair end to end (depth, masks, fusion, outlier removal, the two-skid fit);
``fit`` holds the cylinder fits and their priors, ``kernels`` their compiled inner loops,
``clutter`` the obstructions in the jaws' sweep, ``clamp_map`` the clampable-angle map, and
``node`` the bus node that feeds the pipeline the newest pair."""
