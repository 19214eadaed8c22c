"""The simulated Yape-like robot: its config and presets, routes, one function per sensor, the
simulator and its bags, with the truth beside them."""
