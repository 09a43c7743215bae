"""Conditions: behaviours that only test; they never block and never move hardware."""

from . import compare  # noqa: F401  (registers Compare)
