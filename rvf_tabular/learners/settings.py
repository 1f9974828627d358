"""The allowed values of a learner's settings, declared in its registry record and checked when a
method spec is parsed (``specs.parse_method``), so a bad value is one line before anything runs.

Each kind checks one value and says what it allows: ``Real(lo, hi)`` (a finite number, or for a
per-row setting an array of them), ``Integer(lo, hi)``, ``Choice(*values)``, ``Boolean()``,
``PerState(hi, names)`` (a scalar, a per-state array, or the name of a task's parameter), ``Table(names)``
(a feature table, or the name of one the task supplies) and ``Optional(kind)`` (also None).
"""
from __future__ import annotations


import numpy as np

__all__ = ["Setting", "Real", "Integer", "Choice", "Boolean", "PerState", "Table", "Optional", "check_settings"]


class Setting:
    """One setting's allowed values: ``check(name, value)`` returns the value or raises one ``ValueError``.
    ``help``: one line on what the setting is (command-line help)."""

    help: str = ""

    def about(self, text: str) -> "Setting":
        """The same kind with the help line ``text``."""
        self.help = text
        return self

    def allows(self, value) -> bool:  # pragma: no cover - every kind defines it
        raise NotImplementedError

    def describe(self) -> str:  # pragma: no cover - every kind defines it
        raise NotImplementedError

    def check(self, name: str, value):
        """``value`` if allowed; else ``ValueError``: ``name must be <what is allowed>, got <value>``."""
        if not self.allows(value):
            raise ValueError(f"{name} must be {self.describe()}, got {value!r:.60}")
        return value


def _finite_numbers(value):
    """The value as a float array if it is a number or an array of finite numbers, else None."""
    if value is None or isinstance(value, (str, bytes, bool, np.bool_)):
        return None
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    return arr if arr.size and np.all(np.isfinite(arr)) else None


def _interval(lo, hi) -> str:
    if lo is not None and hi is not None:
        return f"in [{lo:g}, {hi:g}]"
    return f">= {lo:g}" if lo is not None else (f"<= {hi:g}" if hi is not None else "finite")


class Real(Setting):
    """A finite number in ``[lo, hi]`` (either bound may be None), or an array of them (per row)."""

    def __init__(self, lo=None, hi=None):
        self.lo, self.hi = lo, hi

    def allows(self, value) -> bool:
        arr = _finite_numbers(value)
        return arr is not None and (self.lo is None or bool(np.all(arr >= self.lo))) \
            and (self.hi is None or bool(np.all(arr <= self.hi)))

    def describe(self) -> str:
        return f"a number {_interval(self.lo, self.hi)}"


class Integer(Setting):
    """An integer in ``[lo, hi]``."""

    def __init__(self, lo=None, hi=None):
        self.lo, self.hi = lo, hi

    def allows(self, value) -> bool:
        return (isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
                and (self.lo is None or value >= self.lo) and (self.hi is None or value <= self.hi))

    def describe(self) -> str:
        return f"an integer {_interval(self.lo, self.hi)}"


class Choice(Setting):
    """One of the given values."""

    def __init__(self, *values):
        self.values = tuple(values)

    def allows(self, value) -> bool:
        return any(type(value) is type(v) and value == v for v in self.values)

    def describe(self) -> str:
        return "one of " + ", ".join(repr(v) for v in self.values)


class Boolean(Setting):
    """True or False."""

    def allows(self, value) -> bool:
        return isinstance(value, (bool, np.bool_))

    def describe(self) -> str:
        return "true or false"


class PerState(Setting):
    """A per-state parameter: a number in ``[0, hi]`` (``hi`` None: no upper limit), an array of them
    (one per state), or the name of a task's parameter (``names``)."""

    def __init__(self, hi=1.0, names=()):
        self.hi, self.names = hi, tuple(names)

    def allows(self, value) -> bool:
        if isinstance(value, str):
            return value in self.names
        return Real(0.0, self.hi).allows(value)

    def describe(self) -> str:
        named = f", or a task's {' / '.join(repr(n) for n in self.names)}" if self.names else ""
        return f"a number or per-state array {_interval(0.0, self.hi)}{named}"


class Table(Setting):
    """A feature table (a 2-d array of finite numbers), or the name of a table the task supplies."""

    def __init__(self, names=()):
        self.names = tuple(names)

    def allows(self, value) -> bool:
        if isinstance(value, str):
            return value in self.names
        arr = _finite_numbers(value)
        return arr is not None and arr.ndim == 2

    def describe(self) -> str:
        named = f" or one of {', '.join(repr(n) for n in self.names)}" if self.names else ""
        return f"a 2-d feature table{named}"


class Optional(Setting):
    """None, or a value ``kind`` allows."""

    def __init__(self, kind: Setting):
        self.kind = kind

    def allows(self, value) -> bool:
        return value is None or self.kind.allows(value)

    def describe(self) -> str:
        return f"none or {self.kind.describe()}"


def check_settings(method: str, allowed: dict, settings: dict) -> None:
    """Check each of ``settings`` that ``allowed`` declares; one ``ValueError`` naming the method, the
    setting and what it allows."""
    for key, value in settings.items():
        kind = allowed.get(key)
        if kind is None:
            continue
        try:
            kind.check(key, value)
        except ValueError as exc:
            raise ValueError(f"method {method}: {exc}") from None
