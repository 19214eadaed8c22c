"""locbench's harness: logs, the simulator, scenarios, the runner, metrics, reports and the CLI."""
