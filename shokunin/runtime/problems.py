"""The problems one load finds, collected rather than raised, and the name a message suggests.

Loading goes on after a problem, so that one :class:`~shokunin.runtime.errors.LoadError` lists
every mistake of a file with its place, as a compiler does, instead of one per attempt.
"""

from __future__ import annotations

import difflib

from shokunin.runtime.errors import Location, Problem


class Problems:
    """Every problem found so far, in the order found."""

    def __init__(self) -> None:
        self.found: list[Problem] = []

    def add(self, loc: Location, path: str, message: str) -> None:
        self.found.append(Problem(loc, path, message))


def suggest(word: str, options: list[str]) -> str:
    """What to say after an unknown ``word``: the closest of ``options``, or all of them."""
    close = difflib.get_close_matches(word, options, n=1)
    if close:
        return f" (expected {close[0]})"
    return f" (expected one of: {', '.join(options)})" if options else ""
