"""Shared command-line plumbing: an argparse parser whose errors are one line and exit status 2."""
from __future__ import annotations

import argparse
import sys

__all__ = ["OneLineParser"]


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
