"""Simulation: world, arm, gripper, boxes, controller, closed-loop episode."""
