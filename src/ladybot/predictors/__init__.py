"""Predict: loaded runs and the closed-loop predictors (network, ground truth, filters)."""
