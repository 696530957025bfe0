"""The simulated station: wafer, table, camera and clock, deterministic for a seed.

The simulator renders the *true* geometry; it never reads a calibration being estimated.
"""
