"""benchmarks.bench_limit's command line: one-line argument errors with exit status 2, --help and the
missing-numba message without numba (the comparisons against the compiled loops need numba, the
bench extra, and are run by hand: docs/performance.md), and the settings it reads from the
experiments' results."""
from __future__ import annotations

import contextlib
import io
import sys

import pytest

from benchmarks import bench_limit, limit_settings


@pytest.fixture
def no_numba(monkeypatch):
    """numba cannot be imported (as without the bench extra)."""
    monkeypatch.setitem(sys.modules, "numba", None)
    for name in [m for m in sys.modules if m.startswith("benchmarks.limit_loops")]:
        monkeypatch.delitem(sys.modules, name)


@pytest.mark.parametrize("argv, words", [
    (["--work", "suite,nope"], "--work"),
    (["--work", "suite,suite"], "--work"),
    (["--learners", "td0,sarsa"], "--learners"),
    (["--runs", "0"], "--runs"),
    (["--seeds", "many"], "--seeds"),
    (["--repeat", "0"], "--repeat"),
    (["--frobnicate"], "unrecognized"),
])
def test_a_bad_argument_is_one_line_and_exit_status_2(argv, words, no_numba):
    err = io.StringIO()
    with contextlib.redirect_stderr(err), pytest.raises(SystemExit) as exc:
        bench_limit.main(argv)
    assert exc.value.code == 2
    lines = err.getvalue().strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("python -m benchmarks.bench_limit: error:") and words in lines[0]


def test_help_works_without_numba(no_numba):
    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit) as exc:
        bench_limit.main(["--help"])
    assert exc.value.code == 0
    text = out.getvalue()
    assert text.startswith("usage: python -m benchmarks.bench_limit") and "--work" in text and "ptd_figure" in text


def test_without_numba_the_run_is_one_line_naming_the_extra(no_numba):
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = bench_limit.main(["--work", "suite", "--learners", "td0"])
    assert code == 1
    lines = err.getvalue().strip().splitlines()
    assert len(lines) == 1 and "numba" in lines[0] and ".[bench]" in lines[0]


def test_the_settings_are_each_search_s_choice():
    suite = dict(config=dict(seeds=25, seed=0),
                 rows=[dict(task="ychain:10", method="td0", hyper={"alpha": 0.1}),
                       dict(task="ychain:10", method="rtd", hyper=None)])
    best = dict(best=dict(setting={"alpha": 0.3, "lam": 0.9}))
    ptd = dict(config=dict(seeds=25, seed=0),
               searches={"ychain": {"5": {"gru": best, "ortd": dict(best=None)}}})
    got = limit_settings.from_results(suite, ptd)
    assert got["suite"] == dict(seeds=25, seed=0, settings={"ychain:10": {"td0": {"alpha": 0.1}, "rtd": None}})
    assert got["ptd_figure"]["settings"] == {"ychain": {"5": {"gru": {"alpha": 0.3, "lam": 0.9}, "ortd": None}}}


def test_the_kept_settings_cover_every_default_method_of_both_experiments():
    """benchmarks/limit_settings.json holds a setting (or a search that diverged) for each default
    (task, method) of the suite and each searched method and length of ptd_figure."""
    s = limit_settings.load()
    from rvf_tabular.processes.tasks import PTD_LENGTHS
    assert len(s["suite"]["settings"]) == 5 and all(len(m) == 13 for m in s["suite"]["settings"].values())
    assert sorted(s["ptd_figure"]["settings"]) == ["elevator", "ychain"]
    assert all(sorted(map(int, by_n)) == list(PTD_LENGTHS) for by_n in s["ptd_figure"]["settings"].values())


def test_fastest_keeps_the_smallest_time_and_the_result():
    times = iter([0.3, 0.1, 0.2])
    calls = []

    def timed():
        calls.append(1)
        return next(times), len(calls)
    assert bench_limit.fastest(timed, 3) == (0.1, 3) and len(calls) == 3
