"""Development scripts that are not benchmarks: the soak of the process-level tests, the log-K study."""
