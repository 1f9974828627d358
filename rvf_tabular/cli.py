"""Shared command-line plumbing: an argparse parser whose errors are one line and exit status 2,
and argparse types for the usual ranges."""
from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
from pathlib import Path

__all__ = ["add_plugin_argument", "load_plugins", "clock_text", "OneLineParser", "finite_float", "nonnegative_float", "unit_float", "positive_int",
           "nonnegative_int", "int_in", "check_out_dir"]


class OneLineParser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` whose errors are a single stderr line and exit status 2.

    The stock ``error`` prints the multi-line usage first; here the usage stays on ``--help``, so a bad
    argument gives exactly ``prog: error: message (see --help)`` and no traceback.
    """

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", argparse.RawDescriptionHelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str):  # argparse API
        message = " ".join(str(message).split())
        sys.stderr.write(f"{self.prog}: error: {message} (see --help)\n")
        sys.exit(2)


def clock_text(seconds: float, hours: bool = False) -> str:
    """A duration as ``M:SS``, or ``H:MM:SS`` from one hour on (always with ``hours=True``)."""
    s = int(round(seconds))
    if hours or s >= 3600:
        return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"
    return f"{s // 60}:{s % 60:02d}"


def _number(text: str, kind):
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {'an integer' if kind is int else 'a number'}, got {text!r}") from None
    if kind is float and not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def finite_float(text: str) -> float:
    """argparse type: a finite float."""
    return _number(text, float)


def nonnegative_float(text: str) -> float:
    """argparse type: a finite float >= 0."""
    value = _number(text, float)
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}")
    return value


def unit_float(text: str) -> float:
    """argparse type: a float in [0, 1]."""
    value = _number(text, float)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1], got {text!r}")
    return value


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    value = _number(text, int)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {value}")
    return value


def nonnegative_int(text: str) -> int:
    """argparse type: an integer >= 0."""
    value = _number(text, int)
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {value}")
    return value


def int_in(lo: int, hi: int):
    """argparse type factory: an integer in [lo, hi] (the bound keeps arrays to a size that fits)."""
    def parse(text: str) -> int:
        value = _number(text, int)
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"expected an integer in [{lo}, {hi}], got {text!r}")
        return value
    parse.__name__ = f"integer in [{lo}, {hi}]"
    return parse


def check_out_dir(parser, out, flag: str = "--out") -> Path:
    """Fail fast, before any computation (one line, exit 2 through ``parser.error``), unless ``out`` is,
    or can be created as, a folder this process can write into; returns it as a ``Path``."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        parser.error(f"{flag} {out} exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=out, prefix=".write-test.")
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        parser.error(f"{flag} {out} is not a writable folder: {exc.strerror or exc}")
    return out


def add_plugin_argument(parser) -> None:
    """``--plugin MODULE_OR_FILE`` (repeatable), the same in every experiment."""
    parser.add_argument("--plugin", action="append", default=[], metavar="MODULE_OR_FILE",
                        help="import a Python module or .py file that registers learners "
                             "(rvf_tabular.learners.register_learner); their names then work in --methods "
                             "(repeatable)")


def load_plugins(parser, plugins) -> list:
    """Load each ``--plugin`` (``learners.load_plugin``); a failure is the parser's one-line error (exit 2).
    Returns the names the plugins registered."""
    from .learners import PluginError, load_plugin

    names = []
    for p in plugins or []:
        try:
            names += load_plugin(p)
        except PluginError as exc:
            parser.error(f"--plugin: {exc}")
    return names
