"""Helpers shared by the theory CLIs, re-exported from the toolkit's shared modules: the one-line-error
parser, argparse types and the output-folder check (``rvf_tabular.toolkit.cli``), and atomic JSON output and
the results header (``rvf_tabular.toolkit.output``)."""
from rvf_tabular.toolkit.cli import OneLineParser, check_out_dir, finite_float, int_in, nonnegative_int, positive_int
from rvf_tabular.toolkit.output import run_header, to_jsonable, write_json_atomic

__all__ = ["OneLineParser", "check_out_dir", "finite_float", "int_in", "nonnegative_int", "positive_int",
           "run_header", "to_jsonable", "write_json_atomic", "dumps"]


def dumps(obj) -> str:
    """Strict JSON text for stdout: NaN and infinities become null (``to_jsonable``), never bare NaN."""
    import json

    return json.dumps(to_jsonable(obj), indent=2, allow_nan=False)
