"""twolink_runner: the graph harness (processes, supervisor, probe sessions, experiments)."""
