"""Co-simulation master, monolithic reference solver and scenarios.

Vertical displacement and acceleration of the span are positive downward.
"""
