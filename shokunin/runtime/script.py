"""BehaviorTree.CPP 4's scripting language, for Script, ScriptCondition, Precondition and the
pre- and post-conditions every node takes.

A script is statements separated by ``;``: expressions over blackboard entries, numbers, strings
in single quotes, ``true`` / ``false`` and registered enum names. Operators, loosest first:
assignment (``:=`` creates or sets, ``=`` ``+=`` ``-=`` ``*=`` ``/=`` need the entry to exist),
``c ? a : b``, ``||``, ``&&``, comparisons (``== != < <= > >=``, chainable: ``0 < x < 3``),
``|`` ``^``, ``&``, ``+`` ``-`` ``..`` (concatenation), ``*`` ``/``, prefix ``-`` ``!`` ``~``,
parentheses. An entry is a name (``count``, ``@count`` at the root, ``pose.x`` for a field) or,
as in ports, written in braces (``{count}``).

It is parsed here, never evaluated by Python: a script is compiled when the tree loads into
closures that can read and write blackboard entries and do arithmetic, nothing else. Names are
resolved through the SubTree scopes then, as ports are, so a script reads one dictionary entry
per name at run time. Types follow BT.CPP: numbers, booleans (numbers in arithmetic) and strings;
``&&``, ``||`` and comparisons give booleans; both sides of ``&&`` and ``||`` are evaluated, as in
BT.CPP. Departures: integer arithmetic stays integral (BT.CPP computes in double; ``/`` is always
real), and dividing by zero or leaving the finite numbers is an error rather than an infinity.
"""

from __future__ import annotations

import enum
import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, NamedTuple

from shokunin.runtime.errors import PortError

ENUMS: dict[str, int] = {}  # names scripts read as integers (BT.CPP's registerScriptingEnum)
EQUAL_TOLERANCE = 1.1920928955078125e-07  # BT.CPP: reals are equal within float's epsilon

_TOKEN = re.compile(
    r"""(?P<space>\s+)
    |(?P<real>(?:\d+\.(?!\.)\d*|\.\d+)(?:[eE][+-]?\d+)?|\d+[eE][+-]?\d+)
    |(?P<hex>0[xX][0-9a-fA-F]+)
    |(?P<int>\d+)
    |(?P<string>'[^']*')
    |(?P<name>\{@?[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*\}|@?[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*)
    |(?P<op>:=|\+=|-=|\*=|/=|==|!=|<=|>=|&&|\|\||\.\.|[-+*/<>=!~&|^?:;()])""",
    re.VERBOSE,
)
_ASSIGN, _TERNARY, _OR, _AND, _COMPARE, _BITOR, _BITAND, _SUM, _PRODUCT, _PREFIX = range(1, 11)
_INFIX = {
    ":=": _ASSIGN, "=": _ASSIGN, "+=": _ASSIGN, "-=": _ASSIGN, "*=": _ASSIGN, "/=": _ASSIGN,
    "?": _TERNARY, "||": _OR, "&&": _AND,
    "==": _COMPARE, "!=": _COMPARE, "<": _COMPARE, "<=": _COMPARE, ">": _COMPARE, ">=": _COMPARE,
    "|": _BITOR, "^": _BITOR, "&": _BITAND, "+": _SUM, "-": _SUM, "..": _SUM, "*": _PRODUCT, "/": _PRODUCT,
}  # fmt: skip
_COMPARISONS = {
    "==": lambda a, b: a == b,
    "!=": lambda a, b: a != b,
    "<": lambda a, b: a < b,
    "<=": lambda a, b: a <= b,
    ">": lambda a, b: a > b,
    ">=": lambda a, b: a >= b,
}
MAX_LENGTH = 10_000  # characters: a script longer than this is a mistake, not a program
MAX_NESTING = 100  # parentheses and prefix operators deep


def register_enum(name: str, value: int) -> None:
    """Make ``name`` an integer constant in every script loaded after this (BT.CPP's
    ``registerScriptingEnum``); a Python ``enum.IntEnum`` registers each member with
    :func:`register_enums`."""
    if not re.fullmatch(r"[A-Za-z_]\w*", name) or name in ("true", "false"):
        raise ValueError(f"enum name {name!r} is not a script identifier")
    if not isinstance(value, int) or isinstance(value, bool):
        raise ValueError(f"enum {name}: value must be an int, got {value!r}")
    ENUMS[name] = value


def register_enums(members: type[enum.IntEnum]) -> None:
    for member in members:
        register_enum(member.name, int(member))


class ScriptSyntaxError(ValueError):
    """A script that does not parse: what and at which column (from 1) of its text."""

    def __init__(self, message: str, column: int):
        self.column = column
        super().__init__(f"column {column}: {message}")


class ScriptError(PortError):
    """A script that parsed but cannot run as its entries stand (unset, of the wrong type)."""


class _Token(NamedTuple):
    kind: str  # real, hex, int, string, name, op, end
    text: str
    column: int


def tokenize(code: str) -> list[_Token]:
    if len(code) > MAX_LENGTH:
        raise ScriptSyntaxError(f"longer than {MAX_LENGTH} characters", MAX_LENGTH + 1)
    tokens, at = [], 0
    while at < len(code):
        match = _TOKEN.match(code, at)
        if match is None:
            what = "an unterminated string" if code[at] == "'" else f"unexpected character {code[at]!r}"
            raise ScriptSyntaxError(what, at + 1)
        if match.lastgroup != "space":
            tokens.append(_Token(match.lastgroup, match.group(), at + 1))
        at = match.end()
    tokens.append(_Token("end", "", len(code) + 1))
    return tokens


# An expression compiles to a function of the blackboard's entries; these build them.
Evaluate = Callable[[dict[str, Any]], Any]


def _kind(value: Any) -> str:
    if isinstance(value, bool):
        return "boolean"
    if isinstance(value, (int, float)):
        return "number"
    if isinstance(value, str):
        return "string"
    return type(value).__name__


def _number(value: Any, what: str) -> int | float:
    if isinstance(value, (int, float)):  # bool included: BT.CPP's booleans are numbers
        return value
    raise ScriptError(f"{what} needs a number, got {_kind(value)} {value!r}")


def _integer(value: Any, what: str) -> int:
    number = _number(value, what)
    if isinstance(number, float):
        if not number.is_integer():
            raise ScriptError(f"{what} needs an integer, got {number!r}")
        return int(number)
    return int(number)


def truthy(value: Any) -> bool:
    """BT.CPP's test of a condition: a non-empty string or a number other than 0."""
    if isinstance(value, str):
        return bool(value)
    return _number(value, "a condition") != 0


def _text(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float, str)):
        return str(value)
    raise ScriptError(f"'..' joins strings and numbers, got {_kind(value)} {value!r}")


def _arithmetic(op: str, a: Any, b: Any) -> Any:
    if op == "..":
        if isinstance(a, str) or isinstance(b, str):
            return _text(a) + _text(b)
        raise ScriptError(f"'..' joins strings (and numbers to strings), got {_kind(a)} and {_kind(b)}")
    if op == "+" and isinstance(a, str) and isinstance(b, str):
        return a + b
    x, y = _number(a, f"'{op}'"), _number(b, f"'{op}'")
    if op in ("&", "|", "^"):
        i, j = _integer(x, f"'{op}'"), _integer(y, f"'{op}'")
        return i & j if op == "&" else i | j if op == "|" else i ^ j
    if op == "/" and y == 0:
        raise ScriptError(f"division by zero ({x!r} / {y!r})")
    result = x + y if op == "+" else x - y if op == "-" else x * y if op == "*" else x / y
    if isinstance(result, float) and not math.isfinite(result):
        raise ScriptError(f"{x!r} {op} {y!r} is not a finite number")
    return result


def _compare(op: str, a: Any, b: Any) -> bool:
    a_text, b_text = isinstance(a, str), isinstance(b, str)
    if a_text != b_text:  # BT.CPP reads the string as a number
        try:
            a, b = (float(a), b) if a_text else (a, float(b))
        except ValueError:
            raise ScriptError(f"cannot compare {_kind(a)} {a!r} {op} {_kind(b)} {b!r}") from None
    if not a_text or not b_text:
        a, b = _number(a, f"'{op}'"), _number(b, f"'{op}'")
        if op in ("==", "!=") and (isinstance(a, float) or isinstance(b, float)):
            return (abs(a - b) <= EQUAL_TOLERANCE) == (op == "==")
    return _COMPARISONS[op](a, b)


def _assigned(op: str, current: Any, value: Any, name: str) -> Any:
    """What ``name`` holds after ``name op value``: the entry keeps its type (BT.CPP)."""
    if op in ("+=", "-=", "*=", "/="):
        value = _arithmetic(op[0], current, value)
    if current is _UNSET:
        return value
    if isinstance(current, str):
        if not isinstance(value, str):
            raise ScriptError(f"entry '{name}' holds a string; cannot assign {_kind(value)} {value!r}")
        return value
    if isinstance(current, (bool, int, float)):
        number = _number(value, f"entry '{name}' holds a {_kind(current)}: assigning it")
        if isinstance(current, bool):
            return bool(number)
        if isinstance(current, int):
            if isinstance(number, float) and not number.is_integer():
                raise ScriptError(f"entry '{name}' holds an integer; {number!r} would lose its fraction")
            return int(number)
        return float(number)
    raise ScriptError(f"entry '{name}' holds a {type(current).__name__}; a script assigns numbers, booleans, strings")


_UNSET: Any = object()


@dataclass(frozen=True)
class Script:
    """A compiled script: ``run`` evaluates its statements on the blackboard's entries and
    returns the last one's value."""

    text: str
    statements: tuple[Evaluate, ...] = field(compare=False)  # two compilations of one text are equal
    reads: frozenset[str]  # absolute keys it reads
    writes: frozenset[str]  # absolute keys it assigns

    def run(self, entries: dict[str, Any]) -> Any:
        statements = self.statements
        if len(statements) > 1:
            for statement in statements[:-1]:
                statement(entries)
        return statements[-1](entries)

    def holds(self, entries: dict[str, Any]) -> bool:
        """The script's value as a condition (ScriptCondition, Precondition, ``_skipIf``…)."""
        return truthy(self.run(entries))

    def btcpp_text(self) -> str:
        """The text BT.CPP reads: entries in braces written as bare names (strings untouched)."""
        out, at = [], 0
        for token in tokenize(self.text):
            if token.kind == "name" and token.text[0] == "{":
                start = token.column - 1
                out += [self.text[at:start], token.text[1:-1]]
                at = start + len(token.text)
        return "".join(out) + self.text[at:]


class _Parser:
    """A Pratt parser over the tokens, building the evaluation closures as it goes."""

    def __init__(self, code: str, resolve: Callable[[str], str]):
        self.tokens = tokenize(code)
        self.at = 0
        self.resolve = resolve
        self.reads: set[str] = set()
        self.writes: set[str] = set()
        self.depth = 0

    def peek(self) -> _Token:
        return self.tokens[self.at]

    def advance(self) -> _Token:
        token = self.tokens[self.at]
        self.at += 1
        return token

    def fail(self, message: str, token: _Token | None = None) -> ScriptSyntaxError:
        token = token or self.peek()
        got = "the end" if token.kind == "end" else repr(token.text)
        return ScriptSyntaxError(f"{message}, got {got}", token.column)

    def statements(self) -> tuple[Evaluate, ...]:
        out = []
        while self.peek().kind != "end":
            if self.peek().text == ";":
                self.advance()
                continue
            out.append(self.expression(0)[0])
            if self.peek().kind != "end" and self.peek().text != ";":
                raise self.fail("expected ';' or the end of the script")
        if not out:
            raise ScriptSyntaxError("empty script", 1)
        return tuple(out)

    def expression(self, least: int) -> tuple[Evaluate, _Token | None]:
        """An expression binding at least as tightly as ``least``; and the name token if the
        expression is a bare entry (what an assignment needs on its left)."""
        evaluate, name = self.prefix()
        while True:
            token = self.peek()
            power = _INFIX.get(token.text) if token.kind == "op" else None
            if power is None or power < least:
                return evaluate, name
            if power == _ASSIGN:
                return self.assignment(name), None  # non-associative
            if power == _TERNARY:
                return self.ternary(evaluate), None
            if power == _COMPARE:
                evaluate, name = self.comparison(evaluate), None
                continue
            self.advance()
            right, _ = self.expression(power + 1)
            evaluate, name = self.binary(token.text, evaluate, right), None

    def prefix(self) -> tuple[Evaluate, _Token | None]:
        token = self.advance()
        self.depth += 1
        if self.depth > MAX_NESTING:
            raise ScriptSyntaxError(f"nested deeper than {MAX_NESTING}", token.column)
        try:
            if token.kind == "op" and token.text in ("-", "!", "~"):
                operand, _ = self.expression(_PREFIX)
                return self.unary(token.text, operand), None
            if token.kind == "op" and token.text == "(":
                inner, _ = self.expression(0)
                if self.peek().text != ")":
                    raise self.fail("expected ')'")
                self.advance()
                return inner, None
            if token.kind in ("int", "hex", "real", "string"):
                value = self.literal(token)
                return (lambda entries: value), None
            if token.kind == "name":
                return self.name(token), token
            raise self.fail("expected a value, an entry or '('", token)
        finally:
            self.depth -= 1

    @staticmethod
    def literal(token: _Token) -> Any:
        if token.kind == "int":
            return int(token.text)
        if token.kind == "hex":
            return int(token.text, 16)
        if token.kind == "real":
            value = float(token.text)
            if not math.isfinite(value):
                raise ScriptSyntaxError(f"{token.text} is not a finite number", token.column)
            return value
        return token.text[1:-1]

    def entry(self, token: _Token) -> tuple[str, tuple[str, ...]]:
        """The absolute key and fields a name token reads."""
        name = token.text.strip("{}")
        head, *fields = name.split(".")
        if any(field.startswith("_") for field in fields):
            raise ScriptSyntaxError(f"{name}: a field name may not start with '_'", token.column)
        return self.resolve(head), tuple(fields)

    def name(self, token: _Token) -> Evaluate:
        bare = token.text.strip("{}")
        if token.text[0] != "{":
            if bare in ("true", "false"):
                value = bare == "true"
                return lambda entries: value
            if bare in ENUMS:
                number = ENUMS[bare]
                return lambda entries: number
        key, fields = self.entry(token)
        self.reads.add(key)

        def read(entries: dict[str, Any]) -> Any:
            try:
                value = entries[key]
            except KeyError:
                raise ScriptError(f"entry '{key}' is not set") from None
            for name in fields:
                if isinstance(value, Mapping) and name in value:
                    value = value[name]
                elif not isinstance(value, Mapping) and hasattr(value, name):
                    value = getattr(value, name)
                else:
                    raise ScriptError(f"entry '{key}' has no field '{name}'")
            return value

        return read

    def unary(self, op: str, operand: Evaluate) -> Evaluate:
        if op == "-":
            return lambda entries: -_number(operand(entries), "'-'")
        if op == "!":
            return lambda entries: not truthy(operand(entries))
        return lambda entries: ~_integer(operand(entries), "'~'")

    def binary(self, op: str, left: Evaluate, right: Evaluate) -> Evaluate:
        if op == "&&":
            return lambda entries: truthy(left(entries)) & truthy(right(entries))  # both sides, as BT.CPP
        if op == "||":
            return lambda entries: truthy(left(entries)) | truthy(right(entries))
        return lambda entries: _arithmetic(op, left(entries), right(entries))

    def comparison(self, first: Evaluate) -> Evaluate:
        ops, operands = [], [first]
        while self.peek().kind == "op" and _INFIX.get(self.peek().text) == _COMPARE:
            ops.append(self.advance().text)
            operands.append(self.expression(_COMPARE + 1)[0])
        if len(ops) == 1:
            (op,), (a, b) = ops, operands
            return lambda entries: _compare(op, a(entries), b(entries))

        def chained(entries: dict[str, Any]) -> bool:
            values = [operand(entries) for operand in operands]
            return all(_compare(op, values[i], values[i + 1]) for i, op in enumerate(ops))

        return chained

    def ternary(self, condition: Evaluate) -> Evaluate:
        self.advance()
        then, _ = self.expression(0)
        if self.peek().text != ":":
            raise self.fail("expected ':' of 'c ? a : b'")
        self.advance()
        otherwise, _ = self.expression(_TERNARY + 1)
        return lambda entries: then(entries) if truthy(condition(entries)) else otherwise(entries)

    def assignment(self, target: _Token | None) -> Evaluate:
        op_token = self.advance()
        op = op_token.text
        if target is None:
            raise ScriptSyntaxError(f"the left of '{op}' must be an entry", op_token.column)
        bare = target.text.strip("{}")
        if target.text[0] != "{" and (bare in ENUMS or bare in ("true", "false")):
            raise ScriptSyntaxError(f"cannot assign to {bare!r}: it is a constant", target.column)
        key, fields = self.entry(target)
        if fields:
            raise ScriptSyntaxError(f"cannot assign to a field ({bare})", target.column)
        self.writes.add(key)
        if op in (":=", "="):
            self.reads.discard(key)  # parsed as a name on the left; read again only if the right reads it
        value, _ = self.expression(_ASSIGN + 1)
        creates = op == ":="

        def assign(entries: dict[str, Any]) -> Any:
            current = entries.get(key, _UNSET)
            if current is _UNSET and not creates:
                raise ScriptError(f"entry '{key}' is not set ('{op}' needs it; ':=' creates it)")
            result = _assigned(op, current, value(entries), key)
            entries[key] = result
            return result

        return assign


def compile_script(code: str, resolve: Callable[[str], str] = lambda name: name.lstrip("@")) -> Script:
    """Parse ``code``; each entry name goes through ``resolve`` to its absolute key (the
    loader passes the SubTree scope's). Raises ScriptSyntaxError naming the column."""
    if not isinstance(code, str):
        raise ScriptSyntaxError(f"a script is text, got {type(code).__name__}", 1)
    parser = _Parser(code, resolve)
    statements = parser.statements()
    return Script(code, statements, frozenset(parser.reads), frozenset(parser.writes))
