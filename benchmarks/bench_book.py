"""End to end: the S&B Figure 12.6 sweep by ``experiments.random_walk`` against the book's own code.

The book's code is the public repository of the Python replication of Sutton & Barto's
*Reinforcement Learning: An Introduction* (GitHub ShangtongZhang/reinforcement-learning-an-introduction),
``chapter12/random_walk.py``: its ``figure_12_6`` runs ``parameter_sweep`` with
``TemporalDifferenceLambda`` over its grid of 8 lambdas x 11 alphas, 10 episodes per run, and saves
the figure. It is not part of this project: clone the public repository (``git clone
https://github.com/ShangtongZhang/reinforcement-learning-an-introduction``) and pass --book-code PATH
(the clone or its ``chapter12/random_walk.py``). The file is loaded by path in a fresh interpreter and
``figure_12_6`` runs as written, with its number of runs set to ``--runs`` R and its figure written
to a temporary folder; its progress bar (tqdm) is replaced by a plain loop if tqdm is not installed.

Against it, the whole command ``python -m experiments.random_walk --methods td_lambda --runs 10R
--alphas 11`` (8 lambdas x 11 alphas, 10 episodes per run: the same grid size; results.json and the
figure written to a temporary folder), also a fresh process, so both include start-up, imports and
the figure. Each side runs ``--rounds`` times, alternating; the throughput ratio (runs per second of
rvf over runs per second of the book's code) is reported per round and as the median. Without
--book-code only the rvf command is timed.

    python -m benchmarks.bench_book --book-code PATH [--runs 10] [--rounds 3]
"""
from __future__ import annotations

import statistics
import sys
import tempfile
from pathlib import Path

from rvf_tabular.toolkit.cli import OneLineParser, int_in

from .end_to_end import load_average, python_command, time_process

# Loads the book's file by path and runs its figure_12_6 with R runs, the figure going to a temporary
# folder (the file saves to ../images/ relative to the working folder).
_DRIVER = """
import importlib.util, os, sys, tempfile, types
path, runs = sys.argv[1], int(sys.argv[2])
try:
    import tqdm
except ImportError:
    sys.modules["tqdm"] = types.SimpleNamespace(tqdm=lambda it, *a, **k: it)
spec = importlib.util.spec_from_file_location("book_random_walk", path)
book = importlib.util.module_from_spec(spec)
spec.loader.exec_module(book)
sweep = book.parameter_sweep
book.parameter_sweep = lambda gen, _runs, lambdas, alphas: sweep(gen, runs, lambdas, alphas)
with tempfile.TemporaryDirectory() as tmp:
    os.makedirs(os.path.join(tmp, "images"))
    os.makedirs(os.path.join(tmp, "work"))
    os.chdir(os.path.join(tmp, "work"))
    book.figure_12_6()
    assert os.path.getsize(os.path.join(tmp, "images", "figure_12_6.png")) > 0
"""


def book_file(path: Path) -> Path:
    """The book's ``chapter12/random_walk.py`` given the clone or the file itself."""
    f = path / "chapter12" / "random_walk.py" if path.is_dir() else path
    if not f.is_file() or "parameter_sweep" not in f.read_text(encoding="utf-8", errors="replace"):
        raise ValueError(f"--book-code must be the book repository's clone or its chapter12/random_walk.py, got {path}")
    return f


def rvf_command(runs: int, out: Path) -> list[str]:
    """The experiment's own command for ``runs`` runs of the Figure 12.6 grid."""
    return python_command("-m", "experiments.random_walk", "--methods", "td_lambda", "--runs", str(runs),
                          "--alphas", "11", "--out", str(out))


def parse_args(argv=None):
    p = OneLineParser(prog="python -m benchmarks.bench_book", description=__doc__.split("\n\n")[0],
                      epilog="Clone the public repository ShangtongZhang/reinforcement-learning-an-introduction "
                             "and pass --book-code PATH; without it only the rvf command is timed.")
    p.add_argument("--book-code", type=Path, default=None,
                   help="the book code's clone, or its chapter12/random_walk.py (default: none, rvf side only)")
    p.add_argument("--runs", type=int_in(1, 1000), default=10,
                   help="runs R of the book's code; rvf runs 10 R (default 10)")
    p.add_argument("--rounds", type=int_in(1, 20), default=3, help="alternating rounds (default 3)")
    a = p.parse_args(argv)
    if a.book_code is not None:
        try:
            a.book_file = book_file(a.book_code)
        except ValueError as exc:
            p.error(str(exc))
    return a


def main(argv=None) -> int:
    a = parse_args(argv)
    book = getattr(a, "book_file", None)
    if book is None:
        print("book code: skipped (no --book-code; clone ShangtongZhang/reinforcement-learning-an-introduction "
              "and pass --book-code PATH)")
    rvf_runs = 10 * a.runs
    t_book, t_rvf = [], []
    load0 = load_average()
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(a.rounds):
            if book is not None:
                t_book.append(time_process(python_command("-c", _DRIVER, str(book), str(a.runs))))
            t_rvf.append(time_process(rvf_command(rvf_runs, Path(tmp) / f"rvf{r}")))
    print(f"S&B Figure 12.6 sweep end to end (8 lambdas x 11 alphas x 10 episodes per run; start-up, imports "
          f"and figure included), {a.rounds} alternating rounds, load average {load0} -> {load_average()}")
    print(f"  rvf  python -m experiments.random_walk --methods td_lambda --runs {rvf_runs} --alphas 11: "
          f"median {statistics.median(t_rvf):.2f} s ({', '.join(f'{t:.2f}' for t in t_rvf)}), "
          f"{rvf_runs / statistics.median(t_rvf):.1f} runs/s")
    if book is not None:
        ratios = [(rvf_runs / tr) / (a.runs / tb) for tb, tr in zip(t_book, t_rvf)]
        print(f"  book chapter12/random_walk.py figure_12_6, {a.runs} runs: median {statistics.median(t_book):.2f} s "
              f"({', '.join(f'{t:.2f}' for t in t_book)}), {a.runs / statistics.median(t_book):.2f} runs/s")
        print(f"  throughput ratio rvf / book: median {statistics.median(ratios):.1f}x "
              f"(rounds: {', '.join(f'{x:.1f}' for x in ratios)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
