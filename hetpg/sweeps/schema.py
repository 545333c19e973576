"""Typed checks of the JSON files a sweep reads: each file kind is one :func:`record` of fields,
written once beside its writer (sweep.json and sweep-run.json: ``store``; model-error.json:
``hetpg.experiments.tasks``), and checked after ``hetpg.files.read_json`` has parsed it.

A handful of types do for these files, so they are plain functions rather than a schema
library: each names what it expects, and a mismatch is one ``FileFormatError`` line naming the
file, the field (``sessions[2].wall_seconds``) and what was expected.
"""

import math
import numbers

from hetpg.files import FileFormatError, read_json


MISSING = object()  # the value of a required field that is absent


class Invalid(Exception):
    """A value that is not what its field expects: `where` (the field's path) and `expected`."""

    def __init__(self, where, expected, value):
        super().__init__(where, expected, value)
        self.where, self.expected, self.value = where, expected, value

    def message(self, source):
        field = f" {self.where}:" if self.where else ""
        if self.value is MISSING:
            return f"{source}:{field} missing (expected {self.expected})"
        value = repr(self.value)
        if len(value) > 60:
            value = value[:57] + "..."
        return f"{source}:{field} expected {self.expected}, got {value}"


class Type:
    """A field's type: `expected` in words and `check(value, where) -> value`."""

    def __init__(self, expected, check):
        self.expected = expected
        self._check = check

    def __call__(self, value, where=""):
        return self._check(value, where)


def _simple(expected, test):
    def check(value, where):
        if not test(value):
            raise Invalid(where, expected, value)
        return value
    return Type(expected, check)


def _real(value):
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _int(value):
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


TEXT = _simple("a string", lambda v: isinstance(v, str))
BOOLEAN = _simple("true or false", lambda v: isinstance(v, bool))
NUMBER = _simple("a finite number", lambda v: _real(v) and math.isfinite(v))
SECONDS = _simple("a finite number >= 0", lambda v: _real(v) and math.isfinite(v) and v >= 0)
COUNT = _simple("an integer >= 0", lambda v: _int(v) and v >= 0)


def optional(kind, expected=None):
    """`kind` or null (`expected`: what that is in words, default "<kind's> or null")."""
    expected = expected or f"{kind.expected} or null"

    def check(value, where):
        if value is None:
            return None
        try:
            return kind(value, where)
        except Invalid:
            raise Invalid(where, expected, value) from None
    return Type(expected, check)


def list_of(kind):
    def check(value, where):
        if not isinstance(value, list):
            raise Invalid(where, f"a list of {kind.expected}", value)
        return [kind(item, f"{where}[{i}]") for i, item in enumerate(value)]
    return Type(f"a list of {kind.expected}", check)


def mapping(kind, keys=None):
    """An object whose values are `kind`; with `keys`, exactly those keys."""
    expected = f"an object of {kind.expected}" + (f" with keys {list(keys)}" if keys else "")

    def check(value, where):
        if not isinstance(value, dict) or (keys is not None and sorted(value) != sorted(keys)):
            raise Invalid(where, expected, value)
        return {k: kind(v, f"{where}.{k}" if where else k) for k, v in value.items()}
    return Type(expected, check)


def record(required, optional_fields=None):
    """An object with the `required` fields ({name: Type}) and maybe the optional ones; other
    fields are allowed (a newer writer's additions)."""
    optional_fields = optional_fields or {}

    def check(value, where):
        if not isinstance(value, dict):
            raise Invalid(where, "an object", value)
        for name, kind in {**required, **optional_fields}.items():
            path = f"{where}.{name}" if where else name
            if name in value:
                kind(value[name], path)
            elif name in required:
                raise Invalid(path, kind.expected, MISSING)
        return value
    return Type("an object", check)


def read(path, kind):
    """The JSON value of file `path` checked against `kind`; FileFormatError (one line naming
    the file and the field) when it is not JSON or not of that kind."""
    return check(read_json(path), kind, path)


def check(value, kind, source):
    """`value` checked against `kind`; FileFormatError naming `source` and the field."""
    try:
        return kind(value)
    except Invalid as error:
        raise FileFormatError(error.message(source)) from None
