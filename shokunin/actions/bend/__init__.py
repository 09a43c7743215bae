"""The bend workflow's actions: thin layers over the bending machine's driver (``bender`` on the
bus, docs/bender.md) and, later, the bend skills."""

from shokunin.actions.bend import machine  # noqa: F401  (registers the nodes)
