"""Estimators to compare against, built on fusion's shared model.

Only ``baselines.gtsam_graph`` imports gtsam; importing this package does not.
"""
