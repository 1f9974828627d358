"""End to end: ``experiments.ptd_figure`` on the PTD paper's four methods against the PTD authors' own code.

The authors' code is the public repository of *Preferential Temporal Difference Learning* (Anand &
Precup, ICML 2021; GitHub NishanthVAnand/Preferential-Temporal-Difference-Learning), folder
``LinearFA``: one script per method (``ptd.py``, ``etrace.py`` for TD(lambda), ``etd.py`` for ETD
with variable interest, ``etd_fixed.py``), run once per seed of ``seed.txt`` for every line
``method,length,lr`` of ``YChain.txt`` (100 episodes) and ``elevator.txt`` (200 episodes), as their
``run_Ychain.sh`` / ``run_elevator.sh`` do, then their two plot scripts (which read all 25 seeds, so
they run only with ``--seeds 25``). It is not part of this
project: clone the public repository and pass --ptd-code PATH (the clone or its ``LinearFA``).

Here every one of those script runs happens in ONE interpreter (``runpy``), so process start-ups do
not count against the authors' code; their results and plots go to a temporary folder. Their scripts
import the old ``gym`` package only for its ``spaces``; if it is not installed, ``gymnasium`` stands
in for it, and a plot style later matplotlib renamed (``seaborn-white``) is looked up by its new name. ``--seeds S`` takes the first S seeds of ``seed.txt``.

Against it, the whole command ``python -m experiments.ptd_figure --methods
ptd,td_lambda_sd,etd:interest=variable,etd:interest=fixed --seeds S`` (both tasks, lengths 5-25, results.json and the figure), as a fresh process. The two
alternate for ``--rounds`` rounds; the ratio of the authors' time to rvf's (the same work) is
reported per round and as the median. Without --ptd-code only the rvf command is timed.

    python -m benchmarks.bench_ptd_authors --ptd-code PATH [--seeds 25] [--rounds 1]
"""
from __future__ import annotations

import statistics
import sys
import tempfile
from pathlib import Path

from rvf_tabular.toolkit.cli import OneLineParser, int_in

from .end_to_end import load_average, python_command, time_process

#: the authors' four scripts: ptd.py, etrace.py (TD(lambda) with lambda 0 on the fully observed states),
#: etd.py (variable interest) and etd_fixed.py; ``td_lambda`` would name constant-lambda TD(lambda),
#: which ptd_figure searches, so not the same work
METHODS = "ptd,td_lambda_sd,etd:interest=variable,etd:interest=fixed"

# Runs the authors' LinearFA scripts as their shell scripts do, all in this one interpreter.
_DRIVER = """
import os, runpy, sys, tempfile
linear, n_seeds = os.path.abspath(sys.argv[1]), int(sys.argv[2])
try:
    import gym
except ImportError:
    import gymnasium, gymnasium.spaces, gymnasium.utils, gymnasium.utils.seeding, gymnasium.envs.registration
    for name in ("", ".spaces", ".utils", ".utils.seeding", ".envs", ".envs.registration"):
        sys.modules["gym" + name] = sys.modules["gymnasium" + name]
import matplotlib
matplotlib.use("Agg")
import matplotlib.style
for old, new in (("seaborn-white", "seaborn-v0_8-white"),):   # a style renamed by later matplotlib
    if old not in matplotlib.style.library and new in matplotlib.style.library:
        matplotlib.style.library[old] = matplotlib.style.library[new]
sys.path.insert(0, linear)
seeds = [s.strip() for s in open(os.path.join(linear, "seed.txt")) if s.strip()][:n_seeds]
with tempfile.TemporaryDirectory() as tmp:
    os.chdir(tmp)
    os.makedirs("plots")
    for env, jobs, episodes in (("YChain", "YChain.txt", 100), ("elevator", "elevator.txt", 200)):
        os.makedirs("results_" + env)
        for line in open(os.path.join(linear, jobs)):
            if not line.strip():
                continue
            alg, length, lr = line.strip().split(",")
            for seed in seeds:
                sys.argv = [alg + ".py", "--seed=" + seed, "--lr=" + lr, "--len=" + length, "--env=" + env,
                            "--episodes=" + str(episodes)]
                runpy.run_path(os.path.join(linear, alg + ".py"), run_name="__main__")
    for plot in ("plot_ychain.py", "plot_elevator.py") if len(seeds) == 25 else ():   # they read all 25 seeds
        sys.argv = [plot]
        runpy.run_path(os.path.join(linear, "plots", plot), run_name="__main__")
"""


def linear_folder(path: Path) -> Path:
    """The authors' ``LinearFA`` folder given the clone or the folder itself."""
    f = path / "LinearFA" if (path / "LinearFA").is_dir() else path
    if not all((f / n).is_file() for n in ("ptd.py", "YChain.txt", "elevator.txt", "seed.txt")):
        raise ValueError(f"--ptd-code must be the PTD authors' clone or its LinearFA folder, got {path}")
    return f


def parse_args(argv=None):
    p = OneLineParser(prog="python -m benchmarks.bench_ptd_authors", description=__doc__.split("\n\n")[0],
                      epilog="Clone the public repository NishanthVAnand/Preferential-Temporal-Difference-Learning "
                             "and pass --ptd-code PATH; without it only the rvf command is timed.")
    p.add_argument("--ptd-code", type=Path, default=None,
                   help="the PTD authors' clone, or its LinearFA folder (default: none, rvf side only)")
    p.add_argument("--seeds", type=int_in(1, 25), default=25, help="seeds on both sides (default 25, all of seed.txt)")
    p.add_argument("--rounds", type=int_in(1, 20), default=1, help="alternating rounds (default 1)")
    a = p.parse_args(argv)
    a.linear = None
    if a.ptd_code is not None:
        try:
            a.linear = linear_folder(a.ptd_code)
        except ValueError as exc:
            p.error(str(exc))
    return a


def main(argv=None) -> int:
    a = parse_args(argv)
    if a.linear is None:
        print("PTD authors' code: skipped (no --ptd-code; clone NishanthVAnand/Preferential-Temporal-Difference-"
              "Learning and pass --ptd-code PATH)")
    t_theirs, t_rvf = [], []
    load0 = load_average()
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(a.rounds):
            if a.linear is not None:
                t_theirs.append(time_process(python_command("-c", _DRIVER, str(a.linear), str(a.seeds)),
                                             label="the authors' LinearFA scripts"))
            t_rvf.append(time_process(python_command("-m", "experiments.ptd_figure", "--methods", METHODS,
                                                     "--seeds", str(a.seeds), "--out", str(Path(tmp) / f"r{r}"))))
    print(f"PTD paper's comparison end to end (Y-chain and elevator, lengths 5-25, PTD, TD(lambda) with a state-dependent lambda, ETD variable, "
          f"ETD fixed, {a.seeds} seeds; figures included), {a.rounds} alternating rounds, "
          f"load average {load0} -> {load_average()}")
    print(f"  rvf  python -m experiments.ptd_figure --methods {METHODS} --seeds {a.seeds}: "
          f"median {statistics.median(t_rvf):.2f} s ({', '.join(f'{t:.2f}' for t in t_rvf)})")
    if a.linear is not None:
        ratios = [tt / tr for tt, tr in zip(t_theirs, t_rvf)]
        print(f"  authors' LinearFA scripts, {len(t_theirs)} x (40 jobs x {a.seeds} seeds) in one interpreter{'' if a.seeds == 25 else ', no plots'}: "
              f"median {statistics.median(t_theirs):.2f} s ({', '.join(f'{t:.2f}' for t in t_theirs)})")
        print(f"  speed ratio authors / rvf: median {statistics.median(ratios):.1f}x "
              f"(rounds: {', '.join(f'{x:.1f}' for x in ratios)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
