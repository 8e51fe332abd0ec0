"""Benchmark harness: performance measurement (and, later, jobs, executors and the results store)."""
