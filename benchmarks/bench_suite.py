"""End to end: the wall time of ``python -m experiments.suite`` at its defaults, against a 90 s goal.

The whole default command (every method on the default tasks: a grid search per task and method on
10 separate seeds, then 25 evaluation seeds; results.json, table.md and the figure; its jobs in one
worker process per available core, the default) runs as a fresh process ``--repeats`` times; the minimum is the least disturbed run, the median what to expect on a
shared machine, and the load average is printed with them.

    python -m benchmarks.bench_suite [--repeats 1]
"""
from __future__ import annotations

import statistics
import sys
import tempfile
from pathlib import Path

from rvf_tabular.toolkit.pool import available_cores
from rvf_tabular.toolkit.cli import OneLineParser, int_in

from .end_to_end import load_average, python_command, time_process

GOAL_S = 90.0


def main(argv=None) -> int:
    p = OneLineParser(prog="python -m benchmarks.bench_suite", description=__doc__.split("\n\n")[0])
    p.add_argument("--repeats", type=int_in(1, 10), default=1, help="runs of the whole command (default 1)")
    a = p.parse_args(argv)
    load0 = load_average()
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(a.repeats):
            times.append(time_process(python_command("-m", "experiments.suite", "--out", str(Path(tmp) / f"r{r}"))))
    print(f"python -m experiments.suite (defaults): min {min(times):.1f} s, median {statistics.median(times):.1f} s "
          f"over {len(times)} runs [{', '.join(f'{t:.1f}' for t in times)}] = {min(times) / GOAL_S:.2f} x the "
          f"{GOAL_S:.0f} s goal; {available_cores()} cores available (the default workers); "
          f"load average {load0} -> {load_average()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
