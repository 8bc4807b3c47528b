"""Cormorant: software of an underwater docking station.

Perceives a vehicle coming to dock (a UAAV landing on a clamp platform, or an AUV inserting its
poles into a station), decides with explicit statecharts when to servo, clamp, hold, release or
abort, drives the actuators, records every trial and shows it live to operators.
"""

__version__ = "0.1.0"
