"""The MuJoCo results table: pool finished runs per (task, observation, noise, method), test the
differences, and aggregate over tasks.

    python -m experiments.mujoco_report RUN_DIRS... [--out runs/mujoco_report] [--collect DIR]
                                        [--random-scores FILE] [--skip-unreadable]
    python -m experiments.mujoco_report --measure-random ENV,ENV... [--episodes 100] [--seed 0]
                                        [--random-scores FILE]

Each RUN_DIR is searched recursively for the ``results.json`` of finished ``experiments.mujoco``
runs (a sweep folder, a folder of collected summaries, or single runs). A run's method is its
algorithm, refined by its settings: ``rppo-separate`` for R-PPO with separately clipped gradients,
``ppo-HxH`` / ``rppo-HxH`` for other network widths. Its observation setting is the config's
``observe`` (``all``, the default and the meaning of a run that records none; ``positions``, joint
velocities removed; ``velocities``): each setting has tables of its own. Its score is the paper's:
the mean raw return of its last 10 training episodes.

A ``results.json`` that cannot be read (not JSON, truncated, not an object, fields missing, the
``experiment`` field among them), or a run of an unknown algorithm or observation setting, is an
error: every such file is named on one stderr line and the exit status is 2, unless
``--skip-unreadable`` is given, which leaves them out. Every run folder the report does not use is
listed with why, on stderr and in table.md / results.json (``left_out``): unreadable (with
--skip-unreadable), a finished run whose score is not finite (diverged), an unfinished run (its
results.json says so, or a folder with a checkpoint or another of a run's files but no
results.json: killed, or still training). Other tools' results.json files (another ``experiment``,
e.g. a sweep's own) are not runs and are passed over.

Writes into OUT (checked, with --collect, before anything is computed):
  results.json   per (task, observe, noise, method): mean, standard error, std, n, the seeds and each
                 run's score and file (paths relative to where the command ran); Welch's t-tests of
                 R-PPO against PPO and of the joint against the separate clip (each flagged
                 ``more_seeds`` when it is not significant but within one s.e. of being so), and the same
                 tests on a second score, the mean return over the last 10% of training steps; beta at
                 the end of training, with Welch's tests of it between the two clips; the aggregate
                 over tasks (below)
  table.md       the same as Markdown tables (the docs' tables are copied from it)
  figure.png     the paper's layout: tasks in columns, noise 0 / 0.1 in rows, every method but A2C
                 (figure_OBSERVE.png for another observation setting)
  a2c.png        the same for A2C and R-A2C (their own figure: their budget is another, 2M steps)
  beta.png       mean and standard deviation of beta over training (R-PPO runs), one panel per task
  profile.png    performance profiles of the aggregate, one panel per observation setting and noise

The aggregate (Agarwal et al., NeurIPS 2021): each run's score is normalised per task,
norm = (score - random) / (PPO's mean at noise 0 with full observations - random), where random is
the mean raw return of episodes of uniform random actions recorded in FILE (``--random-scores``,
default docs/mujoco/random_scores.json of this repository; a task without one is left out, and said
so, on stderr and in the table). Per observation setting and noise level, over the tasks with runs
at that setting and noise (a method is aggregated only if it has runs on every one of them; the
others are listed): the interquartile mean (IQM) of all runs' normalised scores per method, every task
weighing the same (``stats.balanced_iqm``: where tasks have other numbers of runs, e.g. seeds added to
one task, a pooled IQM would weigh them by it), the probability of improvement P(X > Y) of each
comparison, and performance profiles (both means over tasks), each
with a 95% stratified bootstrap percentile interval (10000 resamples of the runs within each task,
seed 0; the normalisers are held fixed). A comparison that this leaves out, because one of its methods
was run on fewer tasks (e.g. the GRU-policy PPO on three), is made over the tasks both methods were
run on, if there are at least two: the IQM of each and P(X > Y), in a table of its own.

``--measure-random ENV,ENV...`` (one comma-separated list) measures those random-policy scores
instead: ``--episodes`` episodes per task (default 100) of actions drawn uniformly in the action
space's bounds, from one seed (default 0), written to FILE (replacing it) with the command and
versions.

``--collect DIR`` also copies each finished run's results.json to DIR/RUN_NAME/results.json
(compact JSON, an absolute ``--out`` in its command replaced by the run folder's name), e.g. to
commit the run summaries under docs/ and rerun the report from them.
"""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import gymnasium
import numpy as np

from rvf_tabular.core import stats
from rvf_tabular.deep.envs import make_env
from rvf_tabular.deep.report import markdown, plot_beta, plot_profiles, plot_table, report
from rvf_tabular.deep.runs import OBSERVE, method_of, observe_of, pool, run_name, scan_runs, unscored
from rvf_tabular.toolkit.cli import CommaList, OneLineParser, check_out_dir, int_in, nonnegative_int
from rvf_tabular.toolkit.output import run_header, write_bytes_atomic, write_json_atomic

A2C_METHODS = ("a2c", "ra2c")                         # plotted in a figure of their own (another budget)
RANDOM_SCORES = Path(__file__).resolve().parent.parent / "docs" / "mujoco" / "random_scores.json"


def measure_random(env_id: str, episodes: int = 100, seed: int = 0) -> dict:
    """The random policy's score on one task, measured as the report scores a run: the mean raw return
    (the sum of the env's rewards, no normalisation) of ``episodes`` whole episodes of actions drawn
    uniformly in the action space's bounds, on the env ``experiments.mujoco`` trains on
    (``rvf_tabular.deep.envs.make_env``: the default time limit). One seed: the env is reset with it
    once, then continues its own stream; actions come from ``numpy.random.default_rng(seed)``.
    Returns {"mean", "se", "std", "n", "mean_length", "seed"}."""
    if not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be an integer >= 1, got {episodes!r}")
    env = make_env(env_id)
    rng = np.random.default_rng(seed)
    sp = env.action_space
    low, high = sp.low.astype(np.float64), sp.high.astype(np.float64)
    returns, lengths = [], []
    try:
        env.reset(seed=seed)
        for ep in range(episodes):
            if ep:
                env.reset()
            total, n, done = 0.0, 0, False
            while not done:
                _, reward, terminated, truncated, _ = env.step(rng.uniform(low, high).astype(sp.dtype))
                total += float(reward)
                n += 1
                done = terminated or truncated
            returns.append(total)
            lengths.append(n)
    finally:
        env.close()
    return {**stats.summary(returns), "mean_length": float(np.mean(lengths)), "seed": seed}


def load_random_scores(path) -> dict:
    """{task: mean return of the random policy} from a file written by ``--measure-random``;
    FileNotFoundError if there is none, ValueError (one line) if it is not such a file."""
    try:
        data = json.loads(Path(path).read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"--random-scores {path} is not valid JSON ({e.msg} at line {e.lineno})") from None
    except IsADirectoryError:
        raise ValueError(f"--random-scores {path} is a folder, not a file") from None
    tasks = data.get("tasks") if isinstance(data, dict) else None
    if not isinstance(tasks, dict) or not all(isinstance(v, dict) and isinstance(v.get("mean"), (int, float))
                                              and np.isfinite(v["mean"]) for v in tasks.values()):
        raise ValueError(f"--random-scores {path} must hold {{\"tasks\": {{TASK: {{\"mean\": number, ...}}}}}} "
                         "as written by --measure-random")
    return {env: float(v["mean"]) for env, v in tasks.items()}


def portable_command(command: str, run_dir: Path) -> str:
    """The run's command line with an absolute ``--out`` path replaced by the run folder's name, so a
    collected summary does not carry the folder layout of the machine it ran on."""
    words = command.split(" ")
    for i, w in enumerate(words):
        if w == "--out" and i + 1 < len(words) and os.path.isabs(words[i + 1]):
            words[i + 1] = run_dir.name
        elif w.startswith("--out=") and os.path.isabs(w[len("--out="):]):
            words[i] = f"--out={run_dir.name}"
    return " ".join(words)


def collect(runs, dest: Path) -> int:
    """Copy each run's results.json to DEST/NAME/results.json (compact, ``portable_command``), NAME the
    run's ``runs.run_name`` with its method; returns how many."""
    for path, res in runs:
        name = run_name(res["env_id"], method_of(res), float(res["noise"]), res["seed"], observe_of(res))
        command = res.get("command")
        portable = portable_command(command, path.parent) if isinstance(command, str) else command
        if portable != command:
            note = "collected: the absolute --out path of the command was replaced by the run folder's name"
            res = {**res, "command": portable, "notes": [*res.get("notes", []), note]}
        write_bytes_atomic(dest / name / "results.json", json.dumps(res, separators=(",", ":")).encode())
    return len(runs)


def build_parser() -> OneLineParser:
    """The command line (module docstring)."""
    p = OneLineParser(prog="python -m experiments.mujoco_report", description=__doc__)
    p.add_argument("run_dirs", nargs="*", metavar="RUN_DIR", help="folders holding experiments.mujoco runs")
    p.add_argument("--out", type=Path, default=Path("runs/mujoco_report"), help="output folder")
    p.add_argument("--collect", type=Path, default=None, metavar="DIR",
                   help="also copy each finished run's results.json to DIR/RUN_NAME/results.json")
    p.add_argument("--random-scores", type=Path, default=None, metavar="FILE",
                   help="the random policy's score per task, read by the report and written by --measure-random "
                        "(default docs/mujoco/random_scores.json of this repository)")
    p.add_argument("--skip-unreadable", action="store_true",
                   help="leave out (and list) run summaries that cannot be read or are of an unknown algo or "
                        "observation setting, instead of stopping with exit status 2")
    p.add_argument("--measure-random", action=CommaList, metavar="ENV,ENV...", default=None,
                   help="measure the random policy's score on these comma-separated gymnasium ids and write "
                        "--random-scores")
    p.add_argument("--episodes", type=int_in(1, 100000), default=None,
                   help="episodes per task for --measure-random (default 100)")
    p.add_argument("--seed", type=nonnegative_int, default=None, help="seed for --measure-random (default 0)")
    return p


def _relative(path: Path) -> str:
    """A path for the record: relative to where the command ran when it lies below it."""
    rel = os.path.relpath(path)
    return str(path) if rel.startswith("..") else rel


def _main_measure(p, args, argv, scores_file: Path) -> int:
    """--measure-random: measure each task's random-policy score and write FILE."""
    if args.run_dirs:
        p.error("give RUN_DIRs or --measure-random, not both")
    for env in args.measure_random:
        if env not in gymnasium.registry:
            p.error(f"--measure-random: unknown gymnasium id {env!r}")
    if len(set(args.measure_random)) != len(args.measure_random):
        p.error("--measure-random lists a task more than once")
    if scores_file.is_dir():
        p.error(f"--random-scores {scores_file} is a folder, not a file")
    check_out_dir(p, scores_file.parent, "--random-scores folder")
    tasks = {}
    for env in args.measure_random:
        try:
            tasks[env] = measure_random(env, args.episodes, args.seed)
        except ValueError as e:
            p.error(f"--measure-random {env}: {e}")
        print(f"{env}: random policy {tasks[env]['mean']:.2f} ± {tasks[env]['se']:.2f} (mean raw return of "
              f"{args.episodes} episodes, mean length {tasks[env]['mean_length']:.1f})", file=sys.stderr)
    doc = {**run_header("experiments.mujoco_report", argv, args.seed),
           "policy": "actions drawn uniformly in the action space's bounds (numpy.random.default_rng(seed))",
           "score": "mean raw return (sum of the env's rewards) of whole episodes, as the report scores a run",
           "episodes": args.episodes, "tasks": tasks}
    try:
        out = write_json_atomic(scores_file, doc)
    except OSError as e:
        p.error(f"--random-scores {scores_file} cannot be written: {e.strerror or e}")
    print(f"wrote {out}")
    return 0


def _check_report_args(p, args) -> None:
    """The report's inputs, before anything is read (p.error: one line, exit 2)."""
    for flag in ("episodes", "seed"):
        if getattr(args, flag) is not None:
            p.error(f"--{flag} is an option of --measure-random, which was not given")
    if not args.run_dirs:
        p.error("give at least one RUN_DIR (or --measure-random ENV,ENV...)")
    for d in args.run_dirs:
        if not Path(d).is_dir():
            p.error(f"RUN_DIR {d} is not a folder")
    check_out_dir(p, args.out, "--out")
    if args.collect is not None:
        check_out_dir(p, args.collect, "--collect")


def _read_random_scores(p, scores_file: Path) -> dict:
    """``load_random_scores`` of FILE; none (with a warning) if there is no such file."""
    try:
        return load_random_scores(scores_file)
    except FileNotFoundError:
        print(f"WARNING: no random-policy scores at {scores_file}: no task can be normalised, so there is no "
              f"aggregate (measure them with --measure-random ENV,ENV...)", file=sys.stderr)
        return {}
    except (ValueError, OSError) as e:
        p.error(str(e) if isinstance(e, ValueError) else f"--random-scores {scores_file}: {e.strerror or e}")


def _read_runs(p, args) -> tuple[list, list]:
    """(the finished runs to report, what is left out and why), each left-out one said on stderr:
    unreadable summaries (an error unless --skip-unreadable), runs without a finite score and
    unfinished runs (a results.json that says so, or a checkpoint without one)."""
    scan = scan_runs(args.run_dirs)
    runs = scan["runs"]
    bad = [(str(path), why) for path, why in scan["unreadable"]]
    if bad and not args.skip_unreadable:
        p.error(f"{len(bad)} run summar{'y' if len(bad) == 1 else 'ies'} under RUN_DIRS cannot be used "
                f"(--skip-unreadable leaves them out): " + "; ".join(f"{path} {why}" for path, why in bad))
    left_out = [{"run": _relative(Path(path)), "reason": why} for path, why in bad]
    left_out += [{"run": _relative(path), "reason": why} for path, why in unscored(runs)]
    left_out += [{"run": _relative(path), "reason": why} for path, why in scan["unfinished"]]
    for x in left_out:
        print(f"WARNING: left out {x['run']}: {x['reason']}", file=sys.stderr)
    if not runs:
        p.error(f"RUN_DIRS hold no finished experiments.mujoco run: {' '.join(args.run_dirs)}")
    return runs, left_out


def _figures(groups: dict, rep: dict, out: Path) -> list:
    """Per observation setting the table figure (A2C apart), A2C's and beta's; the profiles."""
    figs = []
    for observe in OBSERVE:
        suffix = "" if observe == "all" else f"_{observe}"
        figs.append(plot_table(groups, out / f"figure{suffix}.png", observe=observe,
                               keep=lambda m: m not in A2C_METHODS))
        figs.append(plot_table(groups, out / f"a2c{suffix}.png", observe=observe, keep=lambda m: m in A2C_METHODS))
        figs.append(plot_beta(groups, out / f"beta{suffix}.png", observe=observe))
    figs.append(plot_profiles(rep["aggregate"], out / "profile.png"))
    return [f for f in figs if f is not None]


def main(argv=None) -> int:
    p = build_parser()
    args = p.parse_args(argv)
    scores_file = args.random_scores if args.random_scores is not None else RANDOM_SCORES
    if args.measure_random is not None:
        args.episodes = 100 if args.episodes is None else args.episodes
        args.seed = 0 if args.seed is None else args.seed
        return _main_measure(p, args, argv, scores_file)
    _check_report_args(p, args)
    random_scores = _read_random_scores(p, scores_file)
    runs, left_out = _read_runs(p, args)
    try:
        groups = pool(runs)
    except ValueError as e:
        p.error(str(e))
    rep = report(groups, random_scores)
    for env, why in rep["aggregate"]["not_normalised"].items():
        print(f"WARNING: {env} is left out of the aggregate: {why}", file=sys.stderr)
    rep["left_out"] = left_out
    rep["random_scores"] = _relative(scores_file)
    md = markdown(rep)
    try:
        if args.collect is not None:
            print(f"collected {collect(runs, args.collect)} run summaries into {args.collect}", file=sys.stderr)
        write_bytes_atomic(args.out / "table.md", md.encode())
        figs = _figures(groups, rep, args.out)
        js = write_json_atomic(args.out / "results.json", {**run_header("experiments.mujoco_report", argv),
                                                           "n_runs": len(runs), **rep})
    except OSError as e:
        p.error(f"cannot write the report: {e.strerror or e} ({getattr(e, 'filename', None) or args.out})")
    print(md)
    print(f"wrote {js}, {args.out / 'table.md'} and {', '.join(map(str, figs))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
