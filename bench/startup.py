"""How long the commands that only read trees take to start, and how much the install weighs.

    python bench/startup.py [--rounds R]

Each command runs as a user runs it (a fresh interpreter, ``python -m shokunin.cli``), in
alternating rounds with its peers, and the median round is kept:

- ``python_s``: a bare interpreter, the floor;
- ``py_trees_s``: an interpreter that imports py_trees, the peer a user would script instead;
- ``version_s``, ``validate_s`` (the draw tree), ``show_s``, ``nodes_s``;
- ``import_s``: importing every node module and then every library a run needs: what a run
  pays before its first tick, and what each of those commands paid before the libraries
  loaded lazily (shokunin/lazy.py).

``install_mb``: the installed size of shokunin's requirements without extras (the files pip
recorded, shokunin itself included), and with ``scan`` (torch) and ``test``. Goal: validate,
show and nodes under 1 s on a quiet machine.
"""

from __future__ import annotations

import argparse
import re
import statistics
import subprocess
import sys
import time
from importlib import metadata

from packaging.requirements import Requirement  # pip's own parser of requirement strings
from report import report

COMMANDS = {
    "python_s": ["-c", "pass"],
    "py_trees_s": ["-c", "import py_trees"],
    "version_s": ["-m", "shokunin.cli", "--version"],
    "validate_s": ["-m", "shokunin.cli", "validate", "draw"],
    "show_s": ["-m", "shokunin.cli", "show", "draw"],
    "nodes_s": ["-m", "shokunin.cli", "nodes"],
    "import_s": ["-c", "from shokunin import lazy, runtime; runtime.registry.catalogue(); lazy.load_all()"],
}


def seconds(args: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run([sys.executable, *args], check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - start


def _name(requirement: str) -> str:
    return re.sub(r"[-_.]+", "-", requirement).lower()


def installed_mb(extras: tuple[str, ...]) -> float:
    """The size of shokunin's installed requirement closure with ``extras``, MB."""
    pending, expanded, counted = [("shokunin", extras)], set(), set()
    total = 0
    while pending:
        name, wanted = pending.pop()
        if (_name(name), wanted) in expanded:
            continue
        expanded.add((_name(name), wanted))
        try:
            dist = metadata.distribution(name)
        except metadata.PackageNotFoundError:  # a requirement for another platform
            continue
        if _name(name) not in counted:
            counted.add(_name(name))
            total += sum(f.size or 0 for f in dist.files or [])
        for text in dist.requires or []:
            requirement = Requirement(text)
            if requirement.marker is None or any(requirement.marker.evaluate({"extra": e}) for e in ("", *wanted)):
                pending.append((requirement.name, tuple(sorted(requirement.extras))))
    return total / 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    times: dict[str, list[float]] = {name: [] for name in COMMANDS}
    for _ in range(args.rounds):
        for name, command in COMMANDS.items():
            times[name].append(seconds(command))
    result = {name: round(statistics.median(values), 3) for name, values in times.items()}
    for name in ("validate_s", "show_s", "nodes_s"):
        result[name.removesuffix("_s") + "_vs_py_trees"] = round(result[name] / result["py_trees_s"], 2)
    result["install_mb"] = round(installed_mb(()), 1)
    result["install_mb_scan"] = round(installed_mb(("scan",)), 1)
    result["install_mb_test"] = round(installed_mb(("test",)), 1)
    report(result)


if __name__ == "__main__":
    main()
