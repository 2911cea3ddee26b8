"""Simulate: table-top trajectories and episodes, the F-PHAB loader and the hand generator."""
