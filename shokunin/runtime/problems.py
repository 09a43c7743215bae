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


def closest(word: str, options: list[str]) -> str | None:
    """The option most like ``word`` (a misspelling), preferring one of about its length; None
    when none is much like it."""

    def likeness(option: str) -> tuple[float, int]:
        return difflib.SequenceMatcher(None, word, option).ratio(), -abs(len(option) - len(word))

    best = max(options, key=likeness, default=None)
    return best if best is not None and likeness(best)[0] >= 0.6 else None


def suggest(word: str, options: list[str]) -> str:
    """What to say after an unknown ``word``: the closest of ``options``, or all of them."""
    close = closest(word, options)
    if close:
        return f" (expected {close})"
    return f" (expected one of: {', '.join(options)})" if options else ""
