"""Actions: behaviours that act, thin layers over a skill or a driver."""

from . import generic  # noqa: F401  (registers the generic leaves)
