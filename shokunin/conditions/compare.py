"""Compare: the condition that tests a blackboard entry against a value."""

from __future__ import annotations

import operator
from ..blackboard import Binding
from ..errors import PortError
from ..node import Condition
from ..ports import In, convert_text
from ..registry import register

OPERATORS = {
    "==": operator.eq,
    "!=": operator.ne,
    "<": operator.lt,
    "<=": operator.le,
    ">": operator.gt,
    ">=": operator.ge,
}


@register
class Compare(Condition):
    """SUCCESS when ``entry op value`` holds (op one of == != < <= > >=), FAILURE otherwise;
    a missing entry is FAILURE. Text values (from XML) are read as the entry's type."""

    PORTS = (
        In("key", object, doc="entry to test", bare_key=True),
        In("op", str, doc="one of == != < <= > >="),
        In("value", object, doc="value to compare with"),
    )

    @classmethod
    def check_ports(cls, ports: dict[str, Binding], n_children: int) -> list[str]:
        op = ports["op"]
        if op.key is None and op.literal not in OPERATORS:
            return [f"op {op.literal!r} is not one of {' '.join(OPERATORS)}"]
        return []

    def check(self) -> bool:
        missing = object()
        entry = self.get("key", default=missing)
        if entry is missing:
            return False
        value = self.get("value")
        if isinstance(value, str) and not isinstance(entry, str):
            value = convert_text(value, type(entry) if isinstance(entry, (bool, int, float)) else object)
        try:
            return bool(OPERATORS[self.get("op")](entry, value))
        except TypeError as exc:
            raise PortError(f"{self.path}: cannot compare {entry!r} {self.get('op')} {value!r}: {exc}") from None
