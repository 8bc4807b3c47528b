"""The statechart runtime: loads the chart files (``cormorant/data/statecharts/*.yaml``) with
sismic (:mod:`~cormorant.charts.loader`), binds the profile's guards and actions (plain Python in
:mod:`cormorant.charts.uaav` / :mod:`cormorant.charts.auv`), fires the named timeouts on the clock
it is given (:mod:`~cormorant.charts.service`), and runs on the bus as
:class:`~cormorant.charts.node.ServiceNode`. Each class is imported from the module that defines
it; this package's ``__init__`` re-exports nothing.
"""
