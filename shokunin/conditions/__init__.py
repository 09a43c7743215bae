"""Conditions: behaviours that only test; they never block and never move hardware."""
