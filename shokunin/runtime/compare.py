"""Compare: the condition that tests a blackboard entry against a value."""

from __future__ import annotations

import operator

from shokunin.runtime.blackboard import Binding
from shokunin.runtime.errors import PortError
from shokunin.runtime.node import Condition
from shokunin.runtime.ports import In, convert_text
from shokunin.runtime.registry import register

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
        return cls.check_choice(ports, "op", OPERATORS)

    def check(self) -> bool:
        missing = object()
        entry = self.get("key", default=missing)
        self.feedback_message = ""
        if entry is missing:
            self.feedback_message = f"entry '{self._bindings['key'].written}' is not set"
            return False
        op, value = self.get("op"), self.get("value")
        if op not in OPERATORS:
            raise PortError(f"{self.path}: op {op!r} is not one of {' '.join(OPERATORS)}")
        if isinstance(value, str) and isinstance(entry, (bool, int, float)):
            try:  # a number written as text (XML, a quoted YAML value) compares as a number
                value = convert_text(value, bool if isinstance(entry, bool) else float)
            except ValueError:
                raise PortError(
                    f"{self.path}: cannot compare {type(entry).__name__} {entry!r} with text {value!r}"
                ) from None
        try:
            holds = bool(OPERATORS[op](entry, value))
        except TypeError as exc:
            raise PortError(f"{self.path}: cannot compare {entry!r} {op} {value!r}: {exc}") from None
        if not holds:
            self.feedback_message = f"{entry!r} {op} {value!r} does not hold"
        return holds
