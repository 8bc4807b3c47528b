"""Marker perception: the docking marker's pose from the stereo pair (RM-GA and its refinement).

``fitness`` scores a pose against the images, ``rmga`` searches for it, ``refine`` polishes the
best, ``pose`` holds the pose maths, ``baseline`` the method it is compared with, ``synth`` the
synthetic views the tests use, and ``node`` the bus node."""
