"""Running the station as one OS process per node: the supervisor, the station's plan, the nodes.

- :mod:`.process`: a small supervisor (spawn, prefix logs, restart with backoff, stop in order);
- :mod:`.plan`: which processes a station runs, in which order, at which priority;
- :mod:`.nodes`: what ``cormorant node NAME`` builds in its process;
- :mod:`.station`: the supervisor of a station, reporting its processes on the bus.
"""
