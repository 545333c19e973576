"""Argument types shared by the commands: the checks of ``hetpg.checks`` as argparse types.

argparse reports a failed type as a usage error that names the option, e.g. ``argument --seed:
expected an integer >= 0, got -1``: the same words as ``Config`` and the library use.
``option_message`` gives a library error found later the same form.
"""

import argparse
import pathlib

from hetpg import checks


def _argument_type(parse, check, name):
    def convert(text):
        try:
            value = parse(text)
        except ValueError:
            value = text
        try:
            return check("value", value)
        except checks.SettingError as error:
            raise argparse.ArgumentTypeError(f"expected {error.expected}, got {text}") from None

    convert.__name__ = name  # argparse names the type in some messages
    return convert


def existing_path(text):
    """A path that exists: argparse says ``argument --run: runs/x does not exist`` otherwise,
    before a reader could call it a damaged run."""
    if not pathlib.Path(text).exists():
        raise argparse.ArgumentTypeError(f"{text} does not exist")
    return pathlib.Path(text)


def option_message(error, options):
    """The message of a library error, ``"name: expected ..."``, as argparse words its own:
    ``"argument --name: expected ..."``, with `options` mapping the library's argument names to
    the command's options. Unchanged when it names none of them."""
    message = str(error)
    name, separator, reason = message.partition(": ")
    if separator and name in options:
        return f"argument {options[name]}: {reason}"
    return message


def _flag_text(text):
    if text.lower() in ("1", "true", "yes"):
        return True
    if text.lower() in ("0", "false", "no"):
        return False
    raise ValueError(text)


positive_int = _argument_type(int, checks.positive_int, "positive_int")
non_negative_int = _argument_type(int, checks.non_negative_int, "non_negative_int")
positive_float = _argument_type(float, checks.positive_float, "positive_float")
non_negative_float = _argument_type(float, checks.non_negative_float, "non_negative_float")
discount = _argument_type(float, checks.discount, "discount")
flag = _argument_type(_flag_text, checks.flag, "flag")

# The argparse type of each check of hetpg.checks (choices are argparse choices instead).
TYPES = {checks.positive_int: positive_int, checks.non_negative_int: non_negative_int,
         checks.positive_float: positive_float, checks.non_negative_float: non_negative_float,
         checks.discount: discount, checks.flag: flag}
