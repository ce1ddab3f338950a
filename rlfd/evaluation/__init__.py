"""Evaluation: test episodes of a run, the pose test, robustness, time to a controller."""
