"""The ``shokunin`` command: run, validate, show and list nodes (SPEC §4)."""

from __future__ import annotations

import argparse
import json
import sys

import yaml

from . import registry
from .errors import LoadError
from .loader import load_tree
from .runner import EXIT_CODES, run_tree
from .show import FORMATS, render

EXIT_BAD_INPUT = EXIT_CODES["BAD_INPUT"]


def _parse_sets(pairs: list[str]) -> dict:
    """``--set k=v`` pairs; ``v`` is read as a YAML scalar (``n=2`` is the number 2)."""
    overrides = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep or not key:
            raise LoadError.single(f"--set {pair}", "expected --set NAME=VALUE")
        try:
            value = yaml.safe_load(text) if text else ""
        except yaml.YAMLError as exc:
            raise LoadError.single(f"--set {pair}", f"value is not a YAML scalar: {exc}") from None
        if isinstance(value, (dict, list)):
            value = text
        overrides[key] = value
    return overrides


def _cmd_run(args: argparse.Namespace) -> int:
    tree = load_tree(args.tree, _parse_sets(args.set))
    return run_tree(tree, journal_path=args.journal, tick_hz=args.tick_hz, timeout_s=args.timeout).exit_code


def _cmd_validate(args: argparse.Namespace) -> int:
    code = 0
    for tree_arg in args.trees:
        try:
            tree = load_tree(tree_arg, _parse_sets(args.set))
        except LoadError as exc:
            print(exc)
            code = EXIT_BAD_INPUT
        else:
            print(f"{tree_arg}: ok ({sum(1 for _ in tree.root.walk())} nodes)")
    return code


def _cmd_show(args: argparse.Namespace) -> int:
    sys.stdout.write(render(load_tree(args.tree, _parse_sets(args.set)), args.format))
    return 0


def _cmd_nodes(args: argparse.Namespace) -> int:
    nodes = registry.catalogue()
    if args.json:
        print(json.dumps(nodes, indent=2))
        return 0
    for node in nodes:
        summary = node["doc"].split("\n\n")[0].replace("\n", " ")
        print(f"{node['type']} ({node['kind']}): {summary}")
        for port in node["ports"]:
            default = "" if port["required"] else f" = {port['default']!r}"
            print(f"    {port['direction']:<5} {port['name']}: {port['type']}{default}  {port['doc']}")
    return 0


def parser() -> argparse.ArgumentParser:
    top = argparse.ArgumentParser(prog="shokunin", description="Behavior trees for skilled robot manipulation.")
    commands = top.add_subparsers(dest="command", required=True)

    def with_sets(p: argparse.ArgumentParser) -> None:
        p.add_argument("--set", action="append", default=[], metavar="K=V", help="override a tree parameter")

    run = commands.add_parser("run", help="load, validate and tick a tree until it stops")
    run.add_argument("tree", help="a tree file, or a built-in tree's name")
    with_sets(run)
    run.add_argument("--journal", metavar="FILE", help="write the run journal (JSON Lines)")
    run.add_argument("--tick-hz", type=float, default=50.0, help="tick rate (default 50)")
    run.add_argument("--timeout", type=float, metavar="S", help="halt and exit 4 after S seconds")
    run.set_defaults(func=_cmd_run)

    validate = commands.add_parser("validate", help="load and check trees without running them")
    validate.add_argument("trees", nargs="+", metavar="tree")
    with_sets(validate)
    validate.set_defaults(func=_cmd_validate)

    show = commands.add_parser("show", help="print a tree")
    show.add_argument("tree")
    show.add_argument("--format", choices=FORMATS, default="ascii")
    with_sets(show)
    show.set_defaults(func=_cmd_show)

    nodes = commands.add_parser("nodes", help="list every registered node with its ports")
    nodes.add_argument("--json", action="store_true", help="print the catalogue as JSON")
    nodes.set_defaults(func=_cmd_nodes)
    return top


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    if getattr(args, "tick_hz", 1) <= 0:
        print("--tick-hz must be positive", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        return args.func(args)
    except LoadError as exc:
        print(exc, file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:  # output piped into `head` and the like
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
