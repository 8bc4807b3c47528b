"""Trials as Foxglove shows them: well-known ``foxglove.*`` messages beside Cormorant's own.

:mod:`.convert` turns bus messages into foxglove-sdk messages, :mod:`.view` decides when each is
due, :mod:`.node` serves them live over the Foxglove WebSocket protocol. The recorder writes the
same messages into every trial file (:mod:`cormorant.record.channels`).
"""
