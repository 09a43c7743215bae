"""Expanding a ``SubTree`` node: its body found by ``id`` or ``file``, resolved in a scope of its own.

As in BT.CPP v4, a subtree's entries are its own unless remapped: ``{key: "{parent_key}"}``
points one at an entry of the parent, ``{key: literal}`` seeds it once as the tree is built, and
``_autoremap`` shares every name but ``_private`` ones. A remap the body never uses is an error,
and so is a subtree that includes itself, directly or through others.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from shokunin.runtime.document import Item
from shokunin.runtime.errors import Location
from shokunin.runtime.node import CONDITIONS
from shokunin.runtime.params import Params
from shokunin.runtime.ports import convert, convert_text
from shokunin.runtime.problems import Problems, suggest
from shokunin.runtime.scopes import KEY_NAME, REF, Scope, Where, Written
from shokunin.runtime.tree_files import Source, TreeFiles, visible
from shokunin.runtime.tree_spec import NodeSpec, SubtreeUse

if TYPE_CHECKING:
    from shokunin.runtime.binding import Binder

Body = tuple[Item, Source, tuple[Path, str]]  # a subtree's root node, its file, and its (file, id)


class Subtrees:
    """The SubTree nodes of one load."""

    def __init__(self, problems: Problems, params: Params, files: TreeFiles):
        self.problems = problems
        self.params = params
        self.files = files

    def expand(self, node: Written, where: Where, nodes: Binder) -> NodeSpec | None:
        """The SubTree ``node``: its body below it, in a scope of its own, resolved by ``nodes``
        (passed, not kept: a Binder keeping it would be a cycle holding the whole document)."""
        problem, opts, path, source = self.problems.add, node.options, node.path, where.source
        reference = {key: opts[key] for key in ("id", "file") if key in opts}
        if len(reference) != 1:
            problem(node.loc, path, "SubTree needs exactly one of 'id' (a subtree of this file) or 'file'")
            return None
        ((kind, written_ref),) = reference.items()
        ref_item, _ = self.params.substitute(written_ref, source.file.parent, path)
        if ref_item is None:
            return None
        if not isinstance(ref_item.value, str) or not ref_item.value:
            problem(ref_item.loc, path, f"SubTree: '{kind}' must be a string")
            return None
        autoremap = False
        if "_autoremap" in opts:
            flag, _ = self.params.substitute(opts["_autoremap"], source.file.parent, path)
            try:
                if flag is not None:
                    autoremap = convert_text(flag.value, bool) if flag.textual else convert(flag.value, bool)
            except ValueError as exc:
                problem(flag.loc, path, f"SubTree: '_autoremap': {exc}")
        conditions = nodes.conditions(opts, "SubTree: ", path, where)
        options = ("id", "file", "name", "_autoremap", *CONDITIONS)
        remap_items = {k: v for k, v in opts.items() if k not in options}

        body = self._body(kind, ref_item, source, path)
        if body is None:
            return None
        body_item, body_source, identity = body
        if identity in where.stack:
            chain = " -> ".join(label for _, label in (*where.stack, identity))
            problem(ref_item.loc, path, f"subtree '{identity[1]}' includes itself ({chain})")
            return None

        inner = Scope(f"{path}/", {}, where.scope, autoremap)
        seeds, written, ok = self._remap(remap_items, inner, where, path)
        child = nodes.tree(body_item, Where(inner, body_source, (*where.stack, identity), where.depth + 1), path)
        for key in written:
            if key not in inner.used:
                problem(
                    remap_items[key].loc,
                    path,
                    f"SubTree: subtree '{identity[1]}' has no entry '{key}'{suggest(key, sorted(inner.used))}",
                )
                ok = False
        if child is None or not ok:
            return None
        use = SubtreeUse(
            id=identity[1],
            source=identity[0],
            file=ref_item.value if kind == "file" else None,
            remaps=written,
            autoremap=autoremap,
            seeds={inner.prefix + key: value for key, value in seeds.items()},
        )
        if conditions is None:
            return None
        return NodeSpec("SubTree", node.cls, node.name, path, node.loc, {}, [child], use, conditions)

    def _remap(
        self, remap_items: dict[str, Item], inner: Scope, where: Where, path: str
    ) -> tuple[dict[str, Any], dict[str, Any], bool]:
        """The SubTree's remaps into ``inner``: the literals that seed its entries, every remap
        as written, and whether all were right."""
        problem = self.problems.add
        seeds: dict[str, Any] = {}
        written: dict[str, Any] = {}
        ok = True
        for key, item in remap_items.items():
            if not KEY_NAME.fullmatch(key) or key.startswith("@"):
                problem(item.loc, path, f"SubTree: {key!r} is not a valid entry name to remap")
                ok = False
                continue
            substituted, _ = self.params.substitute(item, where.source.file.parent, path)
            if substituted is None:
                ok = False
                continue
            written[key] = substituted.plain()
            ref = REF.fullmatch(substituted.value) if isinstance(substituted.value, str) else None
            if ref is None:
                value = substituted.value
                try:  # a literal seeds the subtree's entry through the same checks as a port's (finite, bounded)
                    seeds[key] = (
                        convert_text(value, object)
                        if substituted.textual and isinstance(value, str)
                        else convert(written[key], object)
                    )
                except ValueError as exc:
                    problem(item.loc, path, f"SubTree: remap '{key}': {exc}")
                    ok = False
                    continue
                inner.locals.add(key)
            elif ref.group(2):
                problem(item.loc, path, f"SubTree: remap '{key}' cannot point at a field ({substituted.value})")
                ok = False
            else:
                inner.remaps[key] = where.scope.resolve(key if ref.group(1) == "=" else ref.group(1))
        return seeds, written, ok

    def _body(self, kind: str, ref: Item, source: Source, path: str) -> Body | None:
        """The root node item of the referenced subtree, its source file, and its identity."""
        if kind == "file":
            return self._file_body(ref.value, ref.loc, source, path)
        for owner in visible(source):
            if ref.value in owner.subtrees:
                break
            if ref.value == owner.id and owner.root is not None:  # a tree naming itself, an includer or an include
                return owner.root, owner, (owner.file, owner.id)
        else:
            seen = list(visible(source))
            known = sorted(set().union(*(s.subtrees for s in seen)) | {s.id for s in seen if s.root is not None})
            self.problems.add(ref.loc, path, f"unknown subtree id '{ref.value}'{suggest(ref.value, known)}")
            return None
        definition = owner.subtrees[ref.value]
        if not isinstance(definition.value, dict) or set(definition.value) not in ({"file"}, {"root"}):
            self.problems.add(
                definition.loc, path, f"subtree '{ref.value}' must be defined as {{file: PATH}} or {{root: NODE}}"
            )
            return None
        if "root" in definition.value:
            return definition.value["root"], owner, (owner.file, ref.value)
        file_item, _ = self.params.substitute(definition.value["file"], owner.file.parent, path)
        if file_item is None:
            return None
        if not isinstance(file_item.value, str):
            self.problems.add(file_item.loc, path, f"subtree '{ref.value}': 'file' must be a path")
            return None
        found = self._file_body(file_item.value, file_item.loc, owner, path)
        if found is None:
            return None
        body, body_source, _ = found
        return body, body_source, (body_source.file, ref.value)

    def _file_body(self, text: str, loc: Location, source: Source, path: str) -> Body | None:
        file = self.files.find(text, loc, source, path)
        included = None if file is None else self.files.read(file, loc, source)
        if included is None or included.root is None:
            return None
        return included.root, included, (included.file, included.id)
