"""Benchmarks: throughput, scaling, memory, compile modes, the GPU learner, and their reports."""
