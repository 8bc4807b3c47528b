"""Whole trials in one process: the simulated world, the driver twins, perception and the chart
wired together on a virtual clock (:mod:`cormorant.harness.trial`).

It sits above all the packages it joins, so that none of them imports another's internals to run
a trial; the station itself runs the same parts as separate processes over the bus.
"""
