"""Scores of one run against its reference: accuracy, consistency, runtime, calibration errors and
health, gathered in the typed RunMetrics (result.py) that score.py fills."""
