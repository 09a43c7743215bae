"""Actions: behaviours that act, thin layers over a skill or a driver. Registered through the
``shokunin.nodes`` entry points (pyproject.toml), like any plug-in's nodes."""
