"""Check that finished MuJoCo runs reproduce: retrain their first iterations, compare, and say why not.

    python -m experiments.mujoco_reproduce RUN_DIR [RUN_DIR ...] [--iterations K] [--tolerance R]

Each RUN_DIR holds a results.json written by ``experiments.mujoco`` (for example the committed
summaries under docs/mujoco/runs). For each run the same algorithm, configuration and seed are
trained for the first K rows of its curve (default 2: two iterations of 2048 steps; for A2C, whose
curve has a row every ``log_every`` updates, that many rows) in a temporary folder, and every curve
column that does not measure time (returns, episode counts, losses, KL, clip fraction, gradient
norm, beta statistics, ...) is compared with the recorded one.

Per run, two lines. First the environment: the package versions the run recorded (numpy,
gymnasium, mujoco, rvf) and its machine record (Python, CPU, NumPy's SIMD level, BLAS library and
kernel type) against this process's, naming each difference, or saying that the run has no machine
record (summaries written before it was added). Then the verdict: "identical", or the first value
that differs and the largest relative difference |new - old| / max(|new|, |old|) of each column
over the rows compared.

What bit-identity needs: the same code (the run records its commit), the same versions of numpy,
gymnasium and mujoco (the committed summaries' versions are pinned in constraints/results.txt:
pip install -e ".[mujoco]" -c constraints/results.txt), and the same kind of machine: NumPy picks
SIMD kernels at run time by the CPU's features and OpenBLAS picks its kernels by the CPU's core type
(e.g. Haswell, Zen, SkylakeX), so another CPU, SIMD level or BLAS build may round a product
differently (another BLAS thread count would too, but every deep trainer runs under one thread).
That shows as differences from the first row on: measured after one iteration on another machine,
1e-7 to 4e-5 relative (largest column) on Hopper, Walker2d, Swimmer and InvertedDoublePendulum, and
8-35% of the return on HalfCheetah, whose 1000-step episodes amplify any rounding. Summaries written
before the machine record existed (all committed ones) cannot say which CPU they need.

--tolerance R accepts relative differences up to R in every column: such a run is "within
tolerance" instead of "differs" (a missing column, fewer rows, or a number against null always
differ). For example --iterations 1 --tolerance 1e-4 accepts rounding differences on the tasks
above except HalfCheetah; a change of the computation smaller than R passes too, hence the default
0 (only identical values pass).

A run whose summary is not usable is refused (one line, exit status 2) before anything trains: an
unknown algorithm or env, a signature that makes no config of this version, recorded settings that
experiments.mujoco would refuse on its command line (the same check, ``runs.check_settings``: seed,
steps, a noise in [0, 10], the observation setting, the critic's arguments), a summary the report
cannot read (``runs.check_run``: an unknown observation setting, an invalid noise, no summary
numbers) or whose settings disagree with its signature's (env, seed, noise, observation setting).
A summary's curve may be its columns (as experiments.mujoco writes it) or its rows.

Exit status: 0 every run identical; 3 none differs but at least one is only within tolerance (a
largest relative difference equal to R is within it); 1 at least one differs (or diverged); 2 bad
input (one line, nothing trained).
"""
from __future__ import annotations

import importlib.metadata as md
import json
import math
import os
import sys
import tempfile
import time

from rvf_tabular.core.errors import DivergenceError
from rvf_tabular.deep import algos
from rvf_tabular.deep.blas import set_blas_threads
from rvf_tabular.deep.common import SettingError, stderr_log
from rvf_tabular.deep.envs import EnvError, EnvFault, check_env_id
from rvf_tabular.deep.runs import check_run, check_settings, observe_of
from rvf_tabular.toolkit.cli import OneLineParser, nonnegative_float
from rvf_tabular.toolkit.output import library_versions, run_header, to_jsonable

TIME_COLUMNS = ("wall_time", "sps", "rollout_s", "update_s")     # measured, not computed
MAX_ITERATIONS = 1000
EXIT_IDENTICAL, EXIT_DIFFERS, EXIT_BAD_INPUT, EXIT_WITHIN_TOLERANCE = 0, 1, 2, 3

# (label, path in the machine record) of what is compared. Recorded but not compared: "platform" (it
# holds the kernel release, which does not round anything), "cpu_count", and the BLAS thread count (the
# caller's pool when the header is written: every deep trainer runs under one BLAS thread regardless).
MACHINE_FIELDS = (
    ("python", ("python",)), ("Python implementation", ("python_implementation",)),
    ("CPU", ("cpu",)), ("CPU id", ("cpu_id",)), ("arch", ("arch",)), ("libc", ("libc",)),
    ("NumPy SIMD baseline", ("simd", "baseline")), ("NumPy SIMD dispatched", ("simd", "dispatched")),
    ("CPU features", ("simd", "cpu_features")),
    ("BLAS", ("blas", "library")), ("BLAS version", ("blas", "version")), ("BLAS core", ("blas", "core")),
)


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
    if isinstance(d["curve"], list) and all(isinstance(row, dict) for row in d["curve"]):   # rows, not columns
        d["curve"] = {k: [row.get(k) for row in d["curve"]] for k in (d["curve"][0] if d["curve"] else {})}
    d["signature"] = algos.current_signature(d["algo"], d["signature"])   # as this version records it
    return d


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

# ------------------------------------------------------------------------------ the environment
def current_environment() -> dict:
    """This process's environment in the shape a run records it: {"versions", "machine", "git_commit"}.

    ``versions`` as a run records them (``toolkit.output.library_versions``), ``machine`` and
    ``git_commit`` as ``rvf_tabular.toolkit.output.run_header`` does.
    """
    header = run_header("experiments.mujoco_reproduce", [])
    return {"versions": library_versions(), "machine": header["machine"], "git_commit": header["git_commit"]}


def recorded_environment(summary: dict) -> dict:
    """The environment a run summary recorded: {"versions", "machine", "git_commit"} (None where absent)."""
    return {k: summary.get(k) for k in ("versions", "machine", "git_commit")}


def _installed_version(pkg: str):
    """The installed version of distribution ``pkg``, None if it is not installed."""
    try:
        return md.version(pkg)
    except md.PackageNotFoundError:
        return None


def _at(record: dict, path: tuple):
    for key in path:
        if not isinstance(record, dict):
            return None
        record = record.get(key)
    return record


def _shown(value) -> str:
    if value is None:
        return "unknown"
    if isinstance(value, list):
        return "[" + " ".join(map(str, value)) + "]"
    return str(value)


def environment_differences(recorded: dict, current: dict) -> list:
    """What differs between a run's recorded environment and the current one, one phrase per item.

    Both are {"versions": {package: version}, "machine": machine_info() or None}. Names every package
    whose version differs ("mujoco 4.0.1 -> 4.1.0", recorded -> now; None means not installed) and every
    compared machine field (MACHINE_FIELDS) that differs; a run without a machine record gives one
    phrase saying so. An empty list: the environment is the recorded one, as far as it was recorded.
    """
    out = []
    rec_v, cur_v = recorded.get("versions"), dict(current.get("versions") or {})
    if not isinstance(rec_v, dict):
        out.append("no package versions recorded")
        rec_v = {}
    for pkg, old in rec_v.items():
        new = cur_v[pkg] if pkg in cur_v else _installed_version(pkg)
        if old != new:
            out.append(f"{pkg} {old or 'not installed'} -> {new or 'not installed'}")
    rec_m, cur_m = recorded.get("machine"), current.get("machine") or {}
    if not isinstance(rec_m, dict):
        out.append("no machine record (the run did not record its Python, CPU, SIMD level or BLAS, "
                   "so whether they match is unknown)")
        return out
    for label, path in MACHINE_FIELDS:
        old, new = _at(rec_m, path), _at(cur_m, path)
        if old == new:
            continue
        if label == "CPU features" and isinstance(old, list) and isinstance(new, list):
            gained, lost = sorted(set(new) - set(old)), sorted(set(old) - set(new))
            out.append("CPU features " + ", ".join(filter(None, [gained and "now also " + " ".join(gained),
                                                                 lost and "now without " + " ".join(lost)])))
        else:
            out.append(f"{label} {_shown(old)} -> {_shown(new)}")
    return out


def environment_line(run_dir: str, recorded: dict, current: dict) -> str:
    """One line: ``RUN_DIR: <code>; environment as recorded`` or ``...; environment differs: <phrases>``.

    <code> is "recorded at commit X, retrained at Y" (or "at commit X" if the same, "no commit recorded").
    """
    diffs = environment_differences(recorded, current)
    old, new = recorded.get("git_commit"), current.get("git_commit")
    code = ("no commit recorded" if not old else f"at commit {old[:7]}" if old == new
            else f"recorded at commit {old[:7]}, retrained at {new[:7] if new else 'an unknown commit'}")
    text = f"environment differs: {'; '.join(diffs)}" if diffs else "environment as recorded"
    return f"{run_dir}: {code}; {text}"


# ------------------------------------------------------------------------------ the comparison
def relative_difference(old, new) -> float:
    """|new - old| / max(|new|, |old|) of two curve values; 0 if equal, inf if they are not both finite numbers."""
    if old == new:
        return 0.0
    numbers = all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in (old, new))
    if not numbers:
        return math.inf
    return abs(new - old) / max(abs(new), abs(old))


def column_differences(recorded: dict, curve: list, rows: int) -> dict:
    """{column: (largest relative difference, its row, recorded value, new value)} over the first ``rows``
    rows, for every compared column (all but TIME_COLUMNS) whose values are not all equal.

    A column the new curve lacks has difference inf. ``curve`` must have at least ``rows`` rows.
    """
    out = {}
    for col, values in recorded.items():
        if col in TIME_COLUMNS:
            continue
        worst = None
        for i in range(rows):
            new = curve[i].get(col, "missing")
            rel = math.inf if new == "missing" else relative_difference(values[i], new)
            if rel > 0 and (worst is None or rel > worst[0]):
                worst = (rel, i + 1, values[i], new)
        if worst is not None:
            out[col] = worst
    return out


def verdict(recorded: dict, curve: list, rows: int, tolerance: float = 0.0) -> tuple:
    """(status, text) of a retrained curve against the recorded one over the first ``rows`` rows.

    status: "identical" (every compared value equal), "within tolerance" (every column's largest
    relative difference <= ``tolerance`` > 0), or "differs"; text: what differs, first and largest.
    """
    if len(curve) < rows:
        return "differs", f"differs: the retrained run has {len(curve)} rows, {rows} expected"
    cols = column_differences(recorded, curve, rows)
    if not cols:
        return "identical", f"identical ({rows} row{'s' * (rows > 1)})"
    col, row, old, new = first_difference(recorded, curve, rows)
    compared = sum(c not in TIME_COLUMNS for c in recorded)

    def item(c, d):
        rel, r, o, n = d
        return f"{c} {rel:.1e}" if math.isfinite(rel) else f"{c} (row {r}: recorded {o!r}, now {n!r})"
    largest = ", ".join(item(c, d) for c, d in sorted(cols.items(), key=lambda kv: -kv[1][0]))
    detail = (f"largest relative difference per column over {rows} row{'s' * (rows > 1)}: {largest} "
              f"({compared - len(cols)} of {compared} columns identical)")
    within = tolerance > 0 and all(d[0] <= tolerance for d in cols.values())
    if within:
        return "within tolerance", f"within tolerance {tolerance:g} (first difference at row {row}, column {col}); {detail}"
    return "differs", f"differs at row {row}, column {col}: recorded {old!r}, now {new!r}; {detail}"


def settings_mismatch(d: dict, cfg) -> str | None:
    """Why a summary's recorded settings (env, seed, noise, observation setting at the top level)
    disagree with the configuration its signature rebuilds (``cfg``), or None."""
    sig = d["signature"]
    for what, top, inner in (("env", d["env_id"], sig.get("env_id")), ("seed", d["seed"], sig.get("seed")),
                             ("noise", float(d["noise"]), float(cfg.noise)), ("observe", observe_of(d), cfg.observe)):
        if top != inner:
            return f"records {what} {top!r} but its signature {inner!r}"
    return None


def prepare(run_dir: str, iterations: int) -> dict:
    """Load and check one run before any training: its summary, algorithm, env id, config, recorded
    settings (``runs.check_run``: a usable summary, a noise, an observation setting; the same
    settings as its signature's) and rows.

    Returns {"run_dir", "summary", "config"}; ValueError (one line, naming the folder) otherwise.
    """
    d = load_run(run_dir)
    algo, sig = d["algo"], d["signature"]
    if algo not in algos.names():
        raise ValueError(f"RUN_DIR {run_dir}: algo {algo!r} is not one of {algos.names()}")
    try:
        check_env_id(sig.get("env_id"))
    except EnvError as e:
        raise ValueError(f"RUN_DIR {run_dir}: {e}") from None
    try:
        cfg = algos.config_from_signature(algo, sig)
    except ValueError as e:
        raise ValueError(f"RUN_DIR {run_dir}: {e}") from None
    try:                          # the recorded settings: the one check experiments.mujoco makes of its own
        check_settings(algo, sig["env_id"], sig.get("seed"), cfg.noise, cfg.observe, cfg.total_steps,
                       sig.get("critic"))
    except SettingError as e:
        raise ValueError(f"RUN_DIR {run_dir}: results.json records an invalid setting ({e}); it is not "
                         f"retrained") from None
    why = check_run(d) or settings_mismatch(d, cfg)
    if why:
        raise ValueError(f"RUN_DIR {run_dir}: results.json {why}; it is not retrained")
    n_rows = len(d["curve"].get("iteration", []))
    if iterations > n_rows:
        raise ValueError(f"--iterations must be <= the {n_rows} rows recorded in {run_dir}, got {iterations}")
    return {"run_dir": run_dir, "summary": d, "config": cfg}


def reproduce(run: dict, iterations: int, log=None, tolerance: float = 0.0) -> tuple[str, str]:
    """Retrain the first ``iterations`` curve rows of a ``prepare``d run; (status, one-line verdict).

    status is ``verdict``'s ("identical", "within tolerance", "differs"); a rebuilt signature that is
    not the recorded one "differs".
    """
    run_dir, d = run["run_dir"], run["summary"]
    sig, recorded = d["signature"], d["curve"]
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        res = algos.train(d["algo"], sig["env_id"], run["config"], int(sig["seed"]), critic_kwargs=sig.get("critic"),
                          run_dir=tmp, log=log, stop_after=int(recorded["iteration"][iterations - 1]))
    wall = time.perf_counter() - t0
    if json.loads(json.dumps(res["signature"])) != sig:
        return "differs", f"{run_dir}: the rebuilt configuration differs from the recorded one (signature)"
    status, text = verdict(recorded, to_jsonable(res["curve"]), iterations, tolerance)   # as results.json holds it
    if status == "identical":
        text = text[:-1] + f", {wall:.0f} s)"
    return status, f"{run_dir}: {text}"


def exit_status(statuses) -> int:
    """EXIT_DIFFERS if any run differs, else EXIT_WITHIN_TOLERANCE if any is only within tolerance, else 0."""
    statuses = list(statuses)
    if "differs" in statuses:
        return EXIT_DIFFERS
    return EXIT_WITHIN_TOLERANCE if "within tolerance" in statuses else EXIT_IDENTICAL


def main(argv=None) -> int:
    p = OneLineParser(prog="python -m experiments.mujoco_reproduce", description=__doc__)
    p.add_argument("run_dirs", nargs="+", metavar="RUN_DIR", help="run folders holding a results.json")
    p.add_argument("--iterations", type=int, default=2,
                   help=f"curve rows to retrain and compare per run (default 2; at most {MAX_ITERATIONS})")
    p.add_argument("--tolerance", type=nonnegative_float, default=0.0, metavar="R",
                   help="accept relative differences up to R (a finite number >= 0) in every column: the run "
                        "is then 'within tolerance', exit status 3 (default 0: only identical values pass)")
    p.add_argument("--quiet", action="store_true",
                   help="no per-iteration training lines on stderr (their ETA is for the whole run)")
    args = p.parse_args(argv)
    if not 1 <= args.iterations <= MAX_ITERATIONS:
        p.error(f"--iterations must be in [1, {MAX_ITERATIONS}], got {args.iterations}")
    try:
        runs = [prepare(r, args.iterations) for r in args.run_dirs]     # every input, before any training
    except ValueError as e:
        p.error(str(e))
    set_blas_threads(1)               # as experiments.mujoco trains
    here = current_environment()
    statuses = []
    for k, run in enumerate(runs, 1):
        print(environment_line(run["run_dir"], recorded_environment(run["summary"]), here), flush=True)
        print(f"[{k}/{len(runs)}] retraining {run['run_dir']} ...", file=sys.stderr, flush=True)
        try:
            status, msg = reproduce(run, args.iterations, log=None if args.quiet else stderr_log,
                                    tolerance=args.tolerance)
        except DivergenceError as e:
            status, msg = "differs", f"{run['run_dir']}: diverged ({e})"
        except EnvFault as e:                  # the run's own env (MODULE:ID, FILE.py:ID) broke
            status, msg = "differs", f"{run['run_dir']}: its env failed while retraining ({e})"
        except ValueError as e:                # e.g. the env cannot be built here (no MuJoCo)
            p.error(str(e))
        statuses.append(status)
        print(msg, flush=True)
    if len(runs) > 1:
        n_same, n_within = statuses.count("identical"), statuses.count("within tolerance")
        within = f", {n_within} within tolerance {args.tolerance:g}" if args.tolerance > 0 else ""
        print(f"{n_same} of {len(runs)} runs reproduce exactly{within}, {statuses.count('differs')} differ")
    return exit_status(statuses)


if __name__ == "__main__":
    sys.exit(main())
