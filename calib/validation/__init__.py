"""Closed-loop validation of a candidate parameter file in the built-in simulator."""
