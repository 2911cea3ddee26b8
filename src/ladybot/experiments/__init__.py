"""Experiments: closed-loop grasp suites over the simulator."""
