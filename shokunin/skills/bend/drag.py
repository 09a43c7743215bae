"""The rollers' drag on the held wire, learnt online (beyond the thesis, §5.6: its largest error).

As the rollers wrap the wire they pull it through towards the bend, so the bend forms nearer the
hand than the plan put it. A hand held compliant along the die follows the pull, and how far it
yielded is the wire's pull-through, read from the arm's own joints. Taken as proportional to the
angle wrapped, d = rate·θ, the rate is fitted through the origin to each (θ, d) measured; before a
bend the hand draws the wire back by the d predicted for it, so the rollers pull the bend to
where the plan has it.
"""

from __future__ import annotations

import numpy as np

MAX_PULL = 0.01  # m: a yield past this in one press is not the rollers' drag (the hand was pushed)


class DragModel:
    """d = rate·θ: the wire pulled through (m) for θ rad wrapped, least squares through the origin."""

    def __init__(self) -> None:
        self._wraps: list[float] = []
        self._pulls: list[float] = []

    @property
    def rate(self) -> float:
        """m a radian; 0 until a press is measured."""
        wraps, pulls = np.array(self._wraps), np.array(self._pulls)
        return float(wraps @ pulls / (wraps @ wraps)) if len(wraps) else 0.0

    def predict(self, wrap: float) -> float:
        """The pull-through (m) of a press that wraps the wire ``wrap`` rad."""
        return self.rate * wrap

    def update(self, wrap: float, pulled: float) -> bool:
        """Add a press that wrapped the wire ``wrap`` rad and pulled it ``pulled`` m. False (not
        used) for a press that wrapped nothing or a yield that is not finite or past MAX_PULL."""
        if not (np.isfinite(wrap) and np.isfinite(pulled) and wrap > 0.0 and abs(pulled) <= MAX_PULL):
            return False
        self._wraps.append(float(wrap))
        self._pulls.append(float(pulled))
        return True
