"""The harness core: one run_case, one tick loop, the process-pool helper, source time offsets and
comparisons of estimators on one case; the studies (compare.studies) are built on it."""
