"""Log -> Log operations (outage, delay, multipath, ...) and the scenario files that chain them."""
