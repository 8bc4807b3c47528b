"""Control laws and decisions in plain Python: visual servo (eqs 2-5 of seed 001), docking
conditions (eq 6, the 165 ms hold, the advance), and the clamp decisions of seed 000."""
