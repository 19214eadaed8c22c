"""The harness: preparing logs for cases, running estimators, tuning, sweeps."""
