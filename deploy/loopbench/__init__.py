"""Benchmarks of the distributed loop (`snake bench loop|scale`): latency, misses, CPU and memory."""
