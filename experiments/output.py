"""Atomic output for experiments (re-exported from ``rvf_tabular.output``)."""
from rvf_tabular.output import save_figure_atomic, to_jsonable, write_json_atomic

__all__ = ["write_json_atomic", "save_figure_atomic", "to_jsonable"]
