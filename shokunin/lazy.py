"""Heavy libraries (Pinocchio, coal, Open3D) load on first use, not on import.

Every module a node module imports takes its heavy libraries from :func:`load`, so that listing
the nodes, validating or showing a tree knows every node's ports without importing them
(``shokunin validate`` starts in a fraction of a second instead of seconds; SciPy's submodules
load lazily by themselves, OMPL imports fast). Running a tree calls
:func:`load_all` first, in the main thread, before any driver or worker thread starts: Python's
lazy modules are not thread-safe before 3.12, and a run should not pay for an import mid-tick.
"""

from __future__ import annotations

import types

import lazy_loader

_deferred: list[types.ModuleType] = []


def load(name: str) -> types.ModuleType:
    """The module ``name``, imported when one of its attributes is first used."""
    module = lazy_loader.load(name, suppress_warning=True)  # a submodule's parent package is imported now
    _deferred.append(module)
    return module


def load_all() -> None:
    """Import every library deferred so far, now."""
    for module in _deferred:
        _ = module.__name__  # any attribute access runs the import
