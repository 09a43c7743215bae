"""Actions: behaviours that act, thin layers over a skill or a driver."""

from . import draw, generic, motion  # noqa: F401  (registers the leaves)
