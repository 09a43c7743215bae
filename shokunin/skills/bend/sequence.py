"""Bending sequence planning (thesis §5.4.1, Algorithms 5–6): in which order to make the bends.

Bends are numbered by position along the wire from where the robot holds it (index 0 nearest).
Orders are ranked by the pick-and-places they need, then by their unstable bends (Algorithm 6):
bending one farther than the last means the robot must lift the wire and place it again (its
stretch to the next bend is no longer straight), twice if an earlier bend lies between them; a
bend farther than one already made is unstable (the wire between the hand and the rollers is
bent, so the roller's friction and the hand's pull are not in line). A bend checked in the wire
model (:class:`~shokunin.skills.bend.bender.Bender`) that the machine cannot make invalidates its
order's prefix, and no order through that prefix is tried again (Algorithm 5's pruning); the
motion planner feeds its failures back the same way (``reject``). When no order is left,
:meth:`SequencePlanner.blame` names the bends whose checks pruned them, and why.

The orders are searched best first (A*): a prefix is ranked by its counts plus the least its
remaining bends must still add (:func:`remaining_costs`), so expanding the cheapest prefix (ties:
the longest) yields whole orders cheapest first without listing all m! of them, and goes straight
down a cheapest order rather than through every prefix as cheap as it (a decreasing order's
subsets, 2^m of them, cost nothing so far).
"""

from __future__ import annotations

import functools
import heapq
import re
import time
from collections import Counter
from collections.abc import Callable, Sequence

from shokunin.skills.bend.bender import Bender
from shokunin.skills.bend.wire import BendingSet, Wire

PLAN_STEP = 1e-3  # m: the wire sampled this finely for the machine's checks
SHAPES_KEPT = 1024  # wire shapes of recent prefixes kept: a prefix's children start from its shape


def step_costs(prefix: Sequence[int], bend: int) -> tuple[int, int]:
    """What making ``bend`` after ``prefix`` adds to (N_pnp, N_unstable) (Algorithm 6)."""
    if not prefix:
        return 0, 0
    last, earlier = prefix[-1], prefix[:-1]
    pnp = 0
    if bend > last:
        pnp += 1
        if any(min(last, bend) < k < max(last, bend) for k in earlier):
            pnp += 1
    return pnp, int(bend > min(prefix))


def remaining_costs(prefix: Sequence[int], m: int) -> tuple[int, int]:
    """The least that bending the rest of ``m`` bends after ``prefix`` adds to (N_pnp, N_unstable):
    one pick-and-place when a bend farther than the last is left (some later bend must be
    farther than the one before it), and an unstable bend for each left farther than the
    nearest made (the nearest made only comes nearer)."""
    if not prefix:
        return 0, 0
    left = set(range(m)) - set(prefix)
    nearest = min(prefix)
    return int(any(bend > prefix[-1] for bend in left)), sum(bend > nearest for bend in left)


def order_costs(order: Sequence[int]) -> tuple[int, int]:
    """(N_pnp, N_unstable) of a whole order."""
    pnp = unstable = 0
    for i, bend in enumerate(order):
        p, u = step_costs(order[:i], bend)
        pnp, unstable = pnp + p, unstable + u
    return pnp, unstable


class SequencePlanner:
    """Feasible bending orders of a :class:`BendingSet`, cheapest first, one per :meth:`next`.

    ``check(order)`` says why the last bend of ``order`` cannot be made after the others ("" if
    it can); by default the machine's wire model decides. Each prefix is checked once. Orders
    start with ``done`` (bends already made) and run through no prefix of ``invalid``."""

    def __init__(
        self,
        bending: BendingSet,
        bender: Bender | None = None,
        check: Callable[[tuple[int, ...]], str] | None = None,
        done: tuple[int, ...] = (),
        invalid: dict[tuple[int, ...], str] | None = None,
    ):
        self.bending = bending
        self.bender = bender if bender is not None else Bender()
        self.check = check if check is not None else self._machine_check
        self.invalid: dict[tuple[int, ...], str] = dict(invalid or {})  # pruned prefix -> why
        self.checked = 0  # prefixes checked
        self.passed: Counter[int] = Counter()  # bend -> prefixes it was checked after and could be made
        self.timed_out = False
        # orders go on from ``done``, the bends made already (re-planning mid-way)
        self._frontier: list[tuple[int, int, int, tuple[int, ...], tuple[int, int]]] = [
            (*self._ranked(tuple(done), order_costs(done)), -len(done), tuple(done), order_costs(done))
        ]
        self._done = tuple(done)
        self._rolls = bending.rolls()
        self._straight = Wire.straight(bending.length, PLAN_STEP, bending.start, bending.frame)
        self._shape = functools.lru_cache(maxsize=SHAPES_KEPT)(self._bent)

    def next(self, timeout: float | None = None, cancelled: Callable[[], bool] | None = None) -> tuple[int, ...] | None:
        """The next feasible order, or None when there is none left (or none was found within
        ``timeout`` s: then ``timed_out`` is set; or ``cancelled()``, asked before each prefix
        is checked, became true; either way a later call goes on where this one stopped)."""
        m = len(self.bending.bends)
        deadline = None if timeout is None else time.perf_counter() + timeout
        self.timed_out = False
        while self._frontier:
            if deadline is not None and time.perf_counter() > deadline:
                self.timed_out = True
                return None
            if cancelled is not None and cancelled():
                return None
            *_, prefix, (pnp, unstable) = heapq.heappop(self._frontier)
            if self._pruned(prefix):
                continue
            if len(prefix) > len(self._done):  # the bends made were checked when they were planned
                self.checked += 1
                reason = self.check(prefix)
                if reason:
                    self.invalid[prefix] = reason
                    continue
                self.passed[prefix[-1]] += 1
            if len(prefix) == m:
                return prefix
            for bend in range(m):
                if bend not in prefix:
                    p, u = step_costs(prefix, bend)
                    child, costs = (*prefix, bend), (pnp + p, unstable + u)
                    heapq.heappush(self._frontier, (*self._ranked(child, costs), -len(child), child, costs))
        return None

    def _ranked(self, prefix: tuple[int, ...], costs: tuple[int, int]) -> tuple[int, int]:
        """A prefix's rank: its costs plus the least its remaining bends add."""
        pnp, unstable = remaining_costs(prefix, len(self.bending.bends))
        return costs[0] + pnp, costs[1] + unstable

    def reject(self, prefix: Sequence[int], reason: str = "rejected by the motion planner") -> None:
        """Prune ``prefix``: no order through it is returned again."""
        self.invalid[tuple(prefix)] = reason

    def blame(self, most: int = 3) -> str:
        """Why no order is left: the ``most`` bends that pruned the most prefixes (one that
        failed every time it was tried first), each with a few of the bends made before it when
        it failed, the bends made before it every time it failed (when it could be made after
        others), and its commonest reason."""
        failed: dict[int, list[tuple[tuple[int, ...], str]]] = {}
        for prefix, reason in self.invalid.items():
            failed.setdefault(prefix[-1], []).append((prefix[:-1], reason))
        parts = []
        ranked = sorted(failed.items(), key=lambda item: (self.passed[item[0]] > 0, -len(item[1]), item[0]))
        for bend, tries in ranked[:most]:
            before = sorted((made for made, _ in tries), key=lambda made: (len(made), made))
            shown = "after " + ", ".join(str(list(made)) for made in before[:3]) + (", …" if len(before) > 3 else "")
            reasons = Counter(_kind(reason) for _, reason in tries)
            kind, count = reasons.most_common(1)[0]
            example = next(_plain(reason, bend) for _, reason in tries if _kind(reason) == kind)
            n, passed = len(tries), self.passed[bend]
            after = self._after(tries) if n > 1 else []  # one failure is "after" all it followed
            if not passed:
                how = f"every time it was tried ({n}: {shown})"
            elif after:
                how = f"after bend{'s' * (len(after) > 1)} {', '.join(map(str, after))} ({n} times: {shown})"
            else:
                how = f"{n} of the {n + passed} times it was tried ({shown})"
            parts.append(f"bend {bend} fails {how}: {example}" + (f" ({count} of {n})" if count < n else ""))
        return "; ".join(parts)

    @staticmethod
    def _after(tries: list[tuple[tuple[int, ...], str]]) -> list[int]:
        """The bends made before every one of ``tries``: what a bend failing after them may need undone."""
        return sorted(set.intersection(*(set(made) for made, _ in tries)))

    def _pruned(self, prefix: tuple[int, ...]) -> bool:
        return any(prefix[:k] in self.invalid for k in range(1, len(prefix) + 1))

    def _machine_check(self, order: tuple[int, ...]) -> str:
        """The wire as the bends before the last one left it, the last one checked in the machine."""
        last = self.bending.bends[order[-1]]
        found = self.bender.check(self._shape(order[:-1]), last.position, last.angle, self._rolls[order[-1]])
        return "" if found.feasible else f"bend {order[-1]}: {found.reason}"

    def _bent(self, prefix: tuple[int, ...]) -> Wire:
        """The wire after the bends of ``prefix``, in that order."""
        if not prefix:
            return self._straight
        bend = self.bending.bends[prefix[-1]]
        return self._shape(prefix[:-1]).bent(bend.position, bend.angle, self._rolls[prefix[-1]], self.bending.radius)


def _plain(reason: str, bend: int) -> str:
    """A check's reason without the bend it names (the blame names it)."""
    return reason.removeprefix(f"bend {bend}: ")


def _kind(reason: str) -> str:
    """A reason with its figures left out: what to count alike (the die, the body, a range)."""
    return re.sub(r"-?\d+(\.\d+)?", "#", re.sub(r"^bend \d+: ", "", reason))
