"""Loading a tree: tree files in, one checked and fully resolved :class:`TreeSpec` out.

Stages, each on located values (:mod:`shokunin.runtime.document`) so every problem has a place:

1. read the file (YAML, or BehaviorTree.CPP v4 XML) and check its top level
   (:mod:`~shokunin.runtime.tree_files`);
2. substitute ``${param}`` (tree defaults, ``--set`` overrides, parameters of included files;
   :mod:`~shokunin.runtime.params`);
3. resolve each node: its type from the registry, its options against the class's declared
   ports, literals converted to the port types, ``{key}`` references bound to absolute
   blackboard keys through the SubTree scopes (BT.CPP's remapping, done once, statically;
   :mod:`~shokunin.runtime.binding`, :mod:`~shokunin.runtime.scopes`);
4. expand subtrees (by ``id`` or ``file``), refusing a subtree that includes itself
   (:mod:`~shokunin.runtime.subtrees`);
5. check that the ports each entry links agree on its type (:mod:`~shokunin.runtime.links`).

Problems are collected, not raised one by one (:mod:`~shokunin.runtime.problems`): a
:class:`LoadError` carries all of them, and it is the only exception loading raises on any input.
"""

from __future__ import annotations

import contextlib
import gc
from pathlib import Path
from typing import Any

from shokunin.runtime.binding import Binder
from shokunin.runtime.errors import LoadError, Location, Problem
from shokunin.runtime.links import check_links
from shokunin.runtime.params import Params
from shokunin.runtime.problems import Problems
from shokunin.runtime.scopes import Scope, Where
from shokunin.runtime.tree_files import (
    BUILTIN_TREES,
    PACKAGE_DIR,
    TreeFiles,
    display_path,
    read_yaml_file,
    resolve_tree,
)
from shokunin.runtime.tree_spec import NodeSpec, SubtreeUse, TreeSpec

__all__ = [
    "BUILTIN_TREES",
    "PACKAGE_DIR",
    "NodeSpec",
    "SubtreeUse",
    "TreeSpec",
    "display_path",
    "load_tree",
    "read_yaml_file",
    "resolve_tree",
]


def load_tree(
    tree: str | Path, overrides: dict[str, Any] | None = None, subtree_roots: tuple[str | Path, ...] = ()
) -> TreeSpec:
    """Load, resolve and check a tree; raises LoadError listing every problem found.

    Subtree files are read only from inside the tree's folder, the package's trees and
    ``subtree_roots``: a tree cannot make the loader read, and quote, any other file."""
    with _no_cycle_collection():
        return _load(resolve_tree(tree), overrides or {}, [Path(root).resolve() for root in subtree_roots])


def _load(file: Path, overrides: dict[str, Any], subtree_roots: list[Path]) -> TreeSpec:
    problems = Problems()
    params = Params(problems, overrides)
    files = TreeFiles(problems, params, subtree_roots)
    source = files.read(file, Location(display_path(file)), None)
    root = None
    if source is not None and source.root is not None:
        for _ in range(2):  # a second pass when an included file declared parameters used before it
            known = set(params.declared)
            read_problems = len(problems.found)
            where = Where(Scope("", {}, None, False), source, ((source.file, source.id),), 0)
            root = Binder(problems, params, files).tree(source.root, where)
            if set(params.declared) == known:
                break
            del problems.found[read_problems:]
    params.check_overrides()
    if root is not None and not problems.found:
        check_links(root, problems)
    if problems.found or source is None or root is None:
        raise LoadError(problems.found or [Problem(Location(display_path(file)), "", "tree has no root")])
    return TreeSpec(source.id, source.description, source.file, params.values(), root, source.result)


@contextlib.contextmanager
def _no_cycle_collection():
    """Pause Python's cycle collector: loading makes a located value for every scalar of the
    file, none of them in a cycle, and the collector's passes over them were 60 % of a large
    tree's loading time (1 MB: 1.19 s with them, 0.47 s without)."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()
