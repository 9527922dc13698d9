"""Benchmarks of the SbW FDI ECU: baselines, detection quality and speed (``python -m benchmarks.run``)."""
