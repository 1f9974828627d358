"""Check that finished MuJoCo runs reproduce: retrain their first iterations and compare, exactly.

    python -m experiments.mujoco_reproduce RUN_DIR [RUN_DIR ...] [--iterations K]

Each RUN_DIR holds a results.json written by ``experiments.mujoco`` (for example the committed
summaries under docs/mujoco/runs). For each run the same algorithm, configuration and seed are
trained for the first K rows of its curve (default 2: two iterations of 2048 steps; for A2C, whose
curve has a row every ``log_every`` updates, that many rows) in a temporary folder, and every curve
column that does not measure time (returns, episode counts, losses, KL, clip fraction, gradient
norm, beta statistics, ...) is compared with the recorded one for equality, not within a tolerance.

One line per run: ``identical`` or the first column and row that differ. Exit status 0 if every run
reproduces, 1 if one does not, 2 on bad input. Bit-identity is expected on the software versions the
run records (``versions`` in results.json) and the same kind of CPU; another NumPy, BLAS build or CPU
may round a product differently, which shows as small differences from the first row on.
"""
from __future__ import annotations

import json
import os
import sys
import tempfile
import time

from rvf_tabular.cli import OneLineParser

TIME_COLUMNS = ("wall_time", "sps", "rollout_s", "update_s")     # measured, not computed
MAX_ITERATIONS = 1000


def load_run(run_dir: str) -> dict:
    """The run's results.json as a dict; ValueError (one line) if it is missing or is not a run summary."""
    path = os.path.join(run_dir, "results.json")
    try:
        with open(path) as f:
            d = json.load(f)
    except FileNotFoundError:
        raise ValueError(f"RUN_DIR {run_dir} holds no results.json") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"RUN_DIR {run_dir}: results.json cannot be read ({type(e).__name__})") from None
    if not (isinstance(d, dict) and d.get("experiment") == "mujoco"
            and all(k in d for k in ("algo", "signature", "curve"))):
        raise ValueError(f"RUN_DIR {run_dir}: results.json is not a run summary of experiments.mujoco")
    return d


def config_from_signature(algo: str, signature: dict):
    """The training config a run recorded in its signature (``algos.config_from_signature``).

    ValueError (one line) if the signature does not make a config of this version.
    """
    from rvf_tabular.deep import algos

    return algos.config_from_signature(algo, signature)


def first_difference(recorded: dict, curve: list, rows: int):
    """(column, row, recorded value, new value) of the first mismatch in the first ``rows`` rows, or None.

    Compares every recorded column except TIME_COLUMNS; a column the new run lacks is a mismatch.
    """
    if len(curve) < rows:
        return ("rows", len(curve), rows, len(curve))
    for i in range(rows):
        for col, values in recorded.items():
            if col in TIME_COLUMNS:
                continue
            new = curve[i].get(col, "missing")
            if new != values[i]:
                return (col, i + 1, values[i], new)
    return None


def prepare(run_dir: str, iterations: int) -> dict:
    """Load and check one run before any training: its summary, algorithm, env id, config and rows.

    Returns {"run_dir", "summary", "config"}; ValueError (one line, naming the folder) otherwise.
    """
    import gymnasium
    from rvf_tabular.deep import algos

    d = load_run(run_dir)
    algo, sig = d["algo"], d["signature"]
    if algo not in algos.names():
        raise ValueError(f"RUN_DIR {run_dir}: algo {algo!r} is not one of {algos.names()}")
    if sig.get("env_id") not in gymnasium.registry:
        raise ValueError(f"RUN_DIR {run_dir}: env {sig.get('env_id')!r} is not a registered gymnasium id")
    try:
        cfg = config_from_signature(algo, sig)
    except ValueError as e:
        raise ValueError(f"RUN_DIR {run_dir}: {e}") from None
    n_rows = len(d["curve"].get("iteration", []))
    if iterations > n_rows:
        raise ValueError(f"--iterations must be <= the {n_rows} rows recorded in {run_dir}, got {iterations}")
    return {"run_dir": run_dir, "summary": d, "config": cfg}


def reproduce(run: dict, iterations: int, log=None) -> tuple[bool, str]:
    """Retrain the first ``iterations`` curve rows of a ``prepare``d run; (identical?, one-line verdict)."""
    from rvf_tabular.deep.algos import train_algo

    run_dir, d = run["run_dir"], run["summary"]
    sig, recorded = d["signature"], d["curve"]
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        res = train_algo(d["algo"], sig["env_id"], run["config"], int(sig["seed"]), critic_kwargs=sig.get("critic"),
                         run_dir=tmp, log=log, stop_after_iterations=int(recorded["iteration"][iterations - 1]))
    wall = time.perf_counter() - t0
    if json.loads(json.dumps(res["signature"])) != sig:
        return False, f"{run_dir}: the rebuilt configuration differs from the recorded one (signature)"
    diff = first_difference(recorded, res["curve"], iterations)
    if diff is None:
        return True, f"{run_dir}: identical ({iterations} row{'s' * (iterations > 1)}, {wall:.0f} s)"
    col, row, old, new = diff
    return False, f"{run_dir}: differs at row {row}, column {col}: recorded {old!r}, now {new!r}"


def main(argv=None) -> int:
    p = OneLineParser(prog="python -m experiments.mujoco_reproduce", description=__doc__)
    p.add_argument("run_dirs", nargs="+", metavar="RUN_DIR", help="run folders holding a results.json")
    p.add_argument("--iterations", type=int, default=2,
                   help=f"curve rows to retrain and compare per run (default 2; at most {MAX_ITERATIONS})")
    p.add_argument("--quiet", action="store_true",
                   help="no per-iteration training lines on stderr (their ETA is for the whole run)")
    args = p.parse_args(argv)
    if not 1 <= args.iterations <= MAX_ITERATIONS:
        p.error(f"--iterations must be in [1, {MAX_ITERATIONS}], got {args.iterations}")
    try:
        runs = [prepare(r, args.iterations) for r in args.run_dirs]     # every input, before any training
    except ValueError as e:
        p.error(str(e))
    from rvf_tabular.deep.blas import set_blas_threads
    from rvf_tabular.deep.common import stderr_log
    from rvf_tabular.errors import DivergenceError

    set_blas_threads(1)               # as experiments.mujoco trains
    failed = 0
    for k, run in enumerate(runs, 1):
        print(f"[{k}/{len(runs)}] retraining {run['run_dir']} ...", file=sys.stderr, flush=True)
        try:
            ok, msg = reproduce(run, args.iterations, log=None if args.quiet else stderr_log)
        except DivergenceError as e:
            ok, msg = False, f"{run['run_dir']}: diverged ({e})"
        except ValueError as e:                # e.g. the env cannot be built here (no MuJoCo)
            p.error(str(e))
        failed += not ok
        print(msg, flush=True)
    if len(runs) > 1:
        print(f"{len(runs) - failed} of {len(runs)} runs reproduce exactly")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
