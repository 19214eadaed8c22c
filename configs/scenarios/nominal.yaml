# The log as recorded: every source fused, nothing changed.
name: nominal
description: All sources, no changes.
operations: []
