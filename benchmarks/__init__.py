"""Benchmarks: printed figures, never asserted (`python -m benchmarks.run`)."""
