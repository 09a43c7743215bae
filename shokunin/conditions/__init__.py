"""Conditions: behaviours that only test; they never block and never move hardware."""

from . import compare, draw  # noqa: F401  (registers the conditions)
