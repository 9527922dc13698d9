"""Lockstep simulation and scoring harness: runs the plant and the ECU together (imports both)."""
