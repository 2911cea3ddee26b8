"""Evaluate: metrics and reference predictors on fixed test windows."""
