"""Simulation engines the cell may run on instead of its own kinematic one (issue 41)."""
