#!/usr/bin/env python
"""Moved: ``locbench calibration-bound`` (compare/cli/calibration_bound.py); this shim runs it."""
import sys

from compare.cli.main import main

sys.exit(main(["calibration-bound", *sys.argv[1:]]))
