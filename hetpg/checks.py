"""Argument checks shared by the learner's public functions, ``Config`` and the command lines.

Each check returns the value (converted where that is lossless) or raises ``ValueError`` with one
wording everywhere: ``"<name>: expected <what>, got <value>"``. The command lines wrap the same
checks as argparse types (``hetpg.cli``), so a setting is refused in the same words whether it
came from ``--flag``, ``Config(...)`` or a library call.
"""

import numbers

import numpy as np


class SettingError(ValueError):
    """A bad value for the setting or argument called ``name``."""

    def __init__(self, name, expected, value):
        self.name, self.expected, self.value = name, expected, value
        super().__init__(f"{name}: expected {expected}, got {value!r}")


def _is_int(value):
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _is_real(value):
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def positive_int(name, value):
    """An integer >= 1."""
    if not _is_int(value) or value < 1:
        raise SettingError(name, "a positive integer", value)
    return int(value)


def non_negative_int(name, value):
    """An integer >= 0 (a seed, a count that may be zero)."""
    if not _is_int(value) or value < 0:
        raise SettingError(name, "an integer >= 0", value)
    return int(value)


def positive_float(name, value):
    """A finite number > 0."""
    if not _is_real(value) or not (np.isfinite(value) and value > 0):
        raise SettingError(name, "a finite number > 0", value)
    return float(value)


def non_negative_float(name, value):
    """A finite number >= 0."""
    if not _is_real(value) or not (np.isfinite(value) and value >= 0):
        raise SettingError(name, "a finite number >= 0", value)
    return float(value)


def discount(name, value):
    """A number in [0, 1]."""
    if not _is_real(value) or not 0.0 <= value <= 1.0:
        raise SettingError(name, "a discount in [0, 1]", value)
    return float(value)


def flag(name, value):
    """True or False."""
    if not isinstance(value, (bool, np.bool_)):
        raise SettingError(name, "true or false", value)
    return bool(value)


def choice(name, value, choices):
    """One of `choices`."""
    if value not in choices:
        raise SettingError(name, f"one of {tuple(choices)}", value)
    return value


def known_settings(settings, names, expected):
    """`settings` (a dict) when each of its keys is one of `names`; else SettingError naming the
    first unknown key (in sorted order), expected: `expected` ("a hetpg.pg.Config setting")."""
    unknown = sorted(set(settings) - set(names))
    if unknown:
        raise SettingError(unknown[0], expected, settings[unknown[0]])
    return settings
