"""Helpers shared by the theory CLIs, re-exported from the toolkit's shared modules: the one-line-error
parser and argparse types (``rvf_tabular.cli``) and atomic JSON output (``rvf_tabular.output``)."""
from rvf_tabular.cli import OneLineParser, finite_float, nonnegative_int, positive_int
from rvf_tabular.output import write_json_atomic

__all__ = ["OneLineParser", "finite_float", "nonnegative_int", "positive_int", "write_json_atomic"]
