"""Baseline FDI methods scored on the same plant runs as the ECU (same ``step`` interface)."""
