"""Adversarial lower bounds of any closed loop (`sdcp.System`): real runs, replayed in float64.

`system_lower_bound` (search.py: patterns and projected sign-gradient ascent on the noise and the
initial state), through the System's closed loop in torch (closed_loop.py) with the bound at the
visited state (noise.py). Mountain Car's front end is `sdcp.verify.lower_bound`.
"""

from .search import SystemLowerBound, Witness, check_witness, system_lower_bound

__all__ = ["SystemLowerBound", "Witness", "check_witness", "system_lower_bound"]
