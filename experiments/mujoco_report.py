"""The MuJoCo results table: pool finished runs per (task, method, noise), test the differences.

    python -m experiments.mujoco_report RUN_DIRS... [--out runs/mujoco_report] [--collect DIR]

Each RUN_DIR is searched recursively for the ``results.json`` of finished ``experiments.mujoco``
runs (a sweep folder, a folder of collected summaries, or single runs). A run's method is its
algorithm, refined by its settings: ``rppo-separate`` for R-PPO with separately clipped gradients,
``ppo-HxH`` / ``rppo-HxH`` for other network widths. Its score is the paper's: the mean raw return
of its last 10 training episodes.

Writes into OUT:
  results.json   per (task, noise, method): mean, standard error, std, n, the seeds and each run's
                 score and file (paths relative to where the command ran); Welch's t-tests of R-PPO
                 against PPO and of the joint against the separate clip (each flagged ``more_seeds`` when it is
                 not significant but within one s.e. of being so), and the same tests on a second
                 score, the mean return over the last 10% of training steps; beta at the end of
                 training, with Welch's tests of it between the two clips
  table.md       the same as Markdown tables (the README's tables are copied from it)
  figure.png     the paper's layout: tasks in columns, noise 0 / 0.1 in rows, every method but A2C
  a2c.png        the same for A2C and R-A2C (their own figure: their budget is another, 2M steps)
  beta.png       mean and standard deviation of beta over training (R-PPO runs), one panel per task

``--collect DIR`` also copies each finished run's results.json to DIR/RUN_NAME/results.json
(compact JSON, an absolute ``--out`` in its command replaced by the run folder's name), e.g. to
commit the run summaries under docs/ and rerun the report from them.
"""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np

from rvf_tabular import stats
from rvf_tabular.cli import OneLineParser
from rvf_tabular.output import run_header, save_figure_atomic, write_bytes_atomic, write_json_atomic

COMPARISONS = (("rppo", "ppo"), ("rppo", "rppo-separate"), ("rppo-separate", "ppo"), ("rppo", "ppo_large"),
               ("rppo", "gru_ppo_window"), ("rppo", "gru_ppo_episode"), ("ra2c", "a2c"))
BETA_COMPARISONS = (("rppo", "rppo-separate"),)     # beta at the end of training: joint against separate clip
METHOD_ORDER = ("ppo", "rppo", "rppo-separate", "ppo_large", "gru_ppo_window", "gru_ppo_episode", "a2c", "ra2c")
LEVEL = 0.05                                          # significance level of the Welch tests
A2C_METHODS = ("a2c", "ra2c")                         # plotted in a figure of their own (another budget)


# ------------------------------------------------------------------------------------- loading
def method_of(res: dict) -> str:
    """Method label of a run: algo, plus '-separate' for a separate clip, '-HxH' for other widths."""
    sig = res.get("signature", {})
    name = res.get("algo", sig.get("algo", "?"))
    if name not in ("ppo", "rppo"):                 # a baseline: its own name (ppo_large, a2c, ...)
        return name
    if sig.get("critic", {}).get("clip") == "separate":
        name += "-separate"
    hidden = sig.get("config", {}).get("hidden", [64, 64])
    if list(hidden) != [64, 64]:
        name += "-" + "x".join(map(str, hidden))
    return name


def find_runs(dirs) -> list[tuple[Path, dict]]:
    """(path, results) of every finished experiments.mujoco run under the given folders, sorted by path."""
    found = {}
    for d in dirs:
        for path in sorted(Path(d).rglob("results.json")):
            try:
                res = json.loads(path.read_text())
            except (OSError, json.JSONDecodeError):
                continue
            if res.get("experiment") == "mujoco" and res.get("finished"):
                found[path.resolve()] = (path, res)
    return [found[k] for k in sorted(found)]


def run_key(res: dict) -> tuple:
    return (res["env_id"], float(res["noise"]), method_of(res), int(res["seed"]))


# ------------------------------------------------------------------------------------ pooling
def pool(runs) -> dict:
    """{(env, noise, method): [(seed, score, path, res), ...]}; a (task, noise, method, seed) counted once."""
    groups, seen = {}, {}
    for path, res in runs:
        k = run_key(res)
        if k in seen:
            raise ValueError(f"RUN_DIRS hold two runs of {k[0]} noise {k[1]:g} {k[2]} seed {k[3]}: "
                             f"{seen[k]} and {path}")
        seen[k] = path
        score = res["summary"].get("return_last10")
        if score is None or not np.isfinite(score):
            continue
        groups.setdefault(k[:3], []).append((k[3], float(score), path, res))
    return {k: sorted(v, key=lambda r: r[0]) for k, v in sorted(groups.items())}


def final_beta(res: dict) -> tuple[float, float] | None:
    """(mean, std) of beta over the last rollout of an R-PPO run, None otherwise."""
    c = res.get("curve", {})
    if not c.get("beta_mean"):
        return None
    return float(c["beta_mean"][-1]), float(c["beta_std"][-1])


def more_seeds(test: dict, level: float = LEVEL) -> bool | None:
    """Whether a comparison needs more seeds: not significant, but within one s.e. of being so.

    The s.e. is that of the difference of the two means, so the difference is within one s.e. of the
    smallest significant one when ``t_crit - 1 <= |t| < t_crit``, with ``t_crit`` the two-sided
    critical value of Student's t at Welch's degrees of freedom. None when the test is undefined.
    """
    if test.get("t") is None:
        return None
    t_crit = stats.t_critical(test["dof"], level)
    return bool(t_crit - 1.0 <= abs(test["t"]) < t_crit)


def late_score(res: dict) -> float | None:
    """A second score, for robustness: the mean return of the episodes of the last 10% of training
    steps (``summary.return_last10pct_steps``); None if the run has none or it is not finite."""
    v = res.get("summary", {}).get("return_last10pct_steps")
    return float(v) if v is not None and np.isfinite(v) else None


def report(groups: dict) -> dict:
    """The table rows, the Welch tests (on the paper's score and on ``late_score``) and the beta statistics."""
    rows, tests, betas, per_seed_beta = [], [], [], {}
    for (env, noise, method), rs in groups.items():
        s = stats.summary([r[1] for r in rs])
        rows.append({"env": env, "noise": noise, "method": method, **s, "seeds": [r[0] for r in rs],
                     "scores": [r[1] for r in rs], "late_scores": [late_score(r[3]) for r in rs],
                     "runs": [os.path.relpath(r[2]) for r in rs]})
        fb = [final_beta(r[3]) for r in rs]
        fb = [b for b in fb if b is not None]
        if fb:
            betas.append({"env": env, "noise": noise, "method": method, "n": len(fb),
                          "beta_mean": stats.summary([b[0] for b in fb]),
                          "beta_std": stats.summary([b[1] for b in fb])})
            per_seed_beta[(env, noise, method)] = fb
    late_tests = []
    for env, noise in sorted({(r["env"], r["noise"]) for r in rows}):
        cell = {r["method"]: r for r in rows if (r["env"], r["noise"]) == (env, noise)}
        for a, b in COMPARISONS:
            if a in cell and b in cell:
                w = stats.welch_test(cell[a]["scores"], cell[b]["scores"])
                tests.append({"env": env, "noise": noise, "a": a, "b": b, "n_a": cell[a]["n"],
                              "n_b": cell[b]["n"], **w, "more_seeds": more_seeds(w)})
                la, lb = cell[a]["late_scores"], cell[b]["late_scores"]
                if None not in la + lb:
                    late_tests.append({"env": env, "noise": noise, "a": a, "b": b, "n_a": len(la), "n_b": len(lb),
                                       "mean_a": float(np.mean(la)), "mean_b": float(np.mean(lb)),
                                       **stats.welch_test(la, lb)})
    beta_tests = []
    for env, noise in sorted({(b["env"], b["noise"]) for b in betas}):
        cell = {b["method"]: b for b in betas if (b["env"], b["noise"]) == (env, noise)}
        for a, b in BETA_COMPARISONS:
            if a in cell and b in cell:
                for i, stat in enumerate(("beta_mean", "beta_std")):
                    w = stats.welch_test([x[i] for x in per_seed_beta[(env, noise, a)]],
                                         [x[i] for x in per_seed_beta[(env, noise, b)]])
                    beta_tests.append({"env": env, "noise": noise, "statistic": stat, "a": a, "b": b,
                                       "n_a": cell[a]["n"], "n_b": cell[b]["n"], **w})
    return {"rows": rows, "welch_tests": tests, "late_welch_tests": late_tests, "beta": betas,
            "beta_welch_tests": beta_tests}


# ------------------------------------------------------------------------------------- output
def _pm(m, se, digits=0):
    if m is None:
        return "n/a"
    return f"{m:.{digits}f}" if se is None else f"{m:.{digits}f} ± {se:.{digits}f}"


def _num(x, digits=2):
    return "n/a" if x is None else f"{x:.{digits}f}"


def markdown(rep: dict) -> str:
    """Markdown tables: final return per task and noise (mean ± s.e., n), Welch tests, beta."""
    methods = sorted({r["method"] for r in rep["rows"]},
                     key=lambda m: (METHOD_ORDER.index(m) if m in METHOD_ORDER else len(METHOD_ORDER), m))
    lines = ["Final return (mean of the last 10 training episodes; mean ± s.e. over seeds, n seeds)", "",
             "| task | noise | " + " | ".join(methods) + " |", "|---|---|" + "---|" * len(methods)]
    cells = {(r["env"], r["noise"], r["method"]): r for r in rep["rows"]}
    for env, noise in sorted({(r["env"], r["noise"]) for r in rep["rows"]}):
        vals = []
        for m in methods:
            r = cells.get((env, noise, m))
            vals.append("" if r is None else f"{_pm(r['mean'], r['se'])} (n={r['n']})")
        lines.append(f"| {env} | {noise:g} | " + " | ".join(vals) + " |")
    if rep["welch_tests"]:
        lines += ["", "Welch's t-test (unequal variances) of the final returns", "",
                  "| task | noise | comparison | difference | t | dof | p | more seeds? |",
                  "|---|---|---|---|---|---|---|---|"]
        for t in rep["welch_tests"]:
            more = {True: "yes", False: "no", None: "n/a"}[t.get("more_seeds")]
            lines.append(f"| {t['env']} | {t['noise']:g} | {t['a']} − {t['b']} (n={t['n_a']}, {t['n_b']}) | "
                         f"{_num(t['diff'], 0)} | {_num(t['t'])} | {_num(t['dof'], 1)} | {_num(t['p'], 3)} | {more} |")
        lines += ["", f"more seeds?: yes where the difference is not significant at p < {LEVEL:g} but "
                  "within one standard error (of the difference) of being so."]
    if rep.get("late_welch_tests"):
        lines += ["", "Robustness: the same comparisons scored by the mean return of the episodes of the last "
                  "10% of training steps (more episodes than the last 10, so less end-point noise)", "",
                  "| task | noise | comparison | means | difference | t | dof | p |", "|---|---|---|---|---|---|---|---|"]
        for t in rep["late_welch_tests"]:
            lines.append(f"| {t['env']} | {t['noise']:g} | {t['a']} − {t['b']} (n={t['n_a']}, {t['n_b']}) | "
                         f"{t['mean_a']:.0f} vs {t['mean_b']:.0f} | {_num(t['diff'], 0)} | {_num(t['t'])} | "
                         f"{_num(t['dof'], 1)} | {_num(t['p'], 3)} |")
    if rep["beta"]:
        lines += ["", "beta over the last rollout (mean ± s.e. over seeds)", "",
                  "| task | noise | method | mean of beta | std of beta | n |", "|---|---|---|---|---|---|"]
        for b in rep["beta"]:
            lines.append(f"| {b['env']} | {b['noise']:g} | {b['method']} | {_pm(b['beta_mean']['mean'], b['beta_mean']['se'], 3)} | "
                         f"{_pm(b['beta_std']['mean'], b['beta_std']['se'], 3)} | {b['n']} |")
    if rep.get("beta_welch_tests"):
        lines += ["", "Welch's t-test of beta over the last rollout (per-seed mean and std of beta)", "",
                  "| task | noise | statistic | comparison | difference | t | dof | p |",
                  "|---|---|---|---|---|---|---|---|"]
        for t in rep["beta_welch_tests"]:
            lines.append(f"| {t['env']} | {t['noise']:g} | {t['statistic']} | {t['a']} − {t['b']} (n={t['n_a']}, "
                         f"{t['n_b']}) | {_num(t['diff'], 3)} | {_num(t['t'])} | {_num(t['dof'], 1)} | {_num(t['p'], 3)} |")
    return "\n".join(lines) + "\n"


def return_curve(res: dict, grid: np.ndarray, last: int = 10) -> np.ndarray:
    """Mean raw return of the last ``last`` training episodes finished by each step of ``grid``."""
    steps = np.asarray(res["episodes"]["global_step"], dtype=float)
    rets = np.asarray(res["episodes"]["return"], dtype=float)
    ends = np.searchsorted(steps, grid, side="right")
    out = np.full(grid.shape, np.nan)
    for i, e in enumerate(ends):
        if e:
            out[i] = rets[max(0, e - last):e].mean()
    return out


def plot_table(groups: dict, path: Path, keep=lambda method: True) -> Path | None:
    """Tasks in columns, noise levels in rows, the methods ``keep`` accepts: mean return ± 1 s.e.
    against steps (a column's x-axis spans its longest run). None if no group is kept."""
    from rvf_tabular import plotting

    groups = {k: rs for k, rs in groups.items() if keep(k[2])}
    if not groups:
        return None
    plt = plotting.pyplot()
    envs = sorted({k[0] for k in groups})
    noises = sorted({k[1] for k in groups})
    fig, axes = plt.subplots(len(noises), len(envs), figsize=(3.2 * len(envs), 2.6 * len(noises)),
                             squeeze=False, sharex="col")
    for (env, noise, method), rs in groups.items():
        ax = axes[noises.index(noise), envs.index(env)]
        steps = max(r[3]["steps_trained"] for r in rs)
        grid = np.linspace(0, steps, 101)[1:]
        c = np.vstack([return_curve(r[3], grid) for r in rs])
        ok = np.all(np.isfinite(c), axis=0)          # grid points every run has an episode for
        m, s = stats.mean_and_se(c[:, ok], axis=0)
        mean, se = np.full(grid.shape, np.nan), np.full(grid.shape, np.nan)
        mean[ok] = m
        if s is not None:
            se[ok] = s
        plotting.band(ax, grid, mean, se if s is not None else None, method=method)
    for i, noise in enumerate(noises):
        for j, env in enumerate(envs):
            ax = axes[i, j]
            ax.set_title(f"{env}, noise $\\sigma$ = {noise:g}")
            plotting.steps_in_millions(ax)
            if j == 0:
                ax.set_ylabel("return (last 10 episodes)")
    fig.tight_layout()
    plotting.legend_outside(fig, axes)
    out = save_figure_atomic(fig, path)
    plt.close(fig)
    return out


def plot_beta(groups: dict, path: Path) -> Path | None:
    """Mean and standard deviation of beta over the rollout during training, per task and noise."""
    from rvf_tabular import plotting

    series = {k: rs for k, rs in groups.items() if any(final_beta(r[3]) for r in rs)}
    if not series:
        return None
    plt = plotting.pyplot()
    envs = sorted({k[0] for k in series})
    fig, axes = plt.subplots(2, len(envs), figsize=(3.2 * len(envs), 5.0), squeeze=False, sharex=True)
    for (env, noise, method), rs in series.items():
        runs = [r[3]["curve"] for r in rs if r[3]["curve"].get("beta_mean")]
        L = min(len(c["global_step"]) for c in runs)
        x = np.asarray(runs[0]["global_step"][:L], float)
        for row, key in enumerate(("beta_mean", "beta_std")):
            v = np.asarray([c[key][:L] for c in runs], float)
            m, se = stats.mean_and_se(v, axis=0)
            plotting.band(axes[row, envs.index(env)], x, m, se, method=method,
                          label=f"{plotting.label_for(method)}, $\\sigma$ = {noise:g}",
                          marker="o" if noise == 0 else "s")
    for j, env in enumerate(envs):
        axes[0, j].set_title(env)
        axes[0, j].set_ylabel(r"mean of $\beta$ over the rollout")
        axes[1, j].set_ylabel(r"std of $\beta$ over the rollout")
        plotting.steps_in_millions(axes[1, j])
    fig.tight_layout()
    plotting.legend_outside(fig, axes)
    out = save_figure_atomic(fig, path)
    plt.close(fig)
    return out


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
    """Copy each run's results.json to DEST/NAME/results.json (compact, ``portable_command``); returns how many."""
    for path, res in runs:
        name = f"{res['env_id']}_{method_of(res)}_noise{float(res['noise']):g}_seed{res['seed']}"
        command = res.get("command")
        portable = portable_command(command, path.parent) if isinstance(command, str) else command
        if portable != command:
            note = "collected: the absolute --out path of the command was replaced by the run folder's name"
            res = {**res, "command": portable, "notes": [*res.get("notes", []), note]}
        write_bytes_atomic(dest / name / "results.json", json.dumps(res, separators=(",", ":")).encode())
    return len(runs)


# ---------------------------------------------------------------------------------------- CLI
def build_parser() -> OneLineParser:
    p = OneLineParser(prog="python -m experiments.mujoco_report", description=__doc__)
    p.add_argument("run_dirs", nargs="+", metavar="RUN_DIR", help="folders holding experiments.mujoco runs")
    p.add_argument("--out", type=Path, default=Path("runs/mujoco_report"), help="output folder")
    p.add_argument("--collect", type=Path, default=None, metavar="DIR",
                   help="also copy each finished run's results.json to DIR/RUN_NAME/results.json")
    return p


def main(argv=None) -> int:
    p = build_parser()
    args = p.parse_args(argv)
    for d in args.run_dirs:
        if not Path(d).is_dir():
            p.error(f"RUN_DIR {d} is not a folder")
    for flag, d in (("--out", args.out), ("--collect", args.collect)):
        if d is not None and d.exists() and not d.is_dir():
            p.error(f"{flag} {d} exists and is not a folder")
    runs = find_runs(args.run_dirs)
    if not runs:
        p.error(f"RUN_DIRS hold no finished experiments.mujoco run: {' '.join(args.run_dirs)}")
    try:
        groups = pool(runs)
    except ValueError as e:
        p.error(str(e))
    rep = report(groups)
    args.out.mkdir(parents=True, exist_ok=True)
    if args.collect is not None:
        print(f"collected {collect(runs, args.collect)} run summaries into {args.collect}", file=sys.stderr)
    md = markdown(rep)
    write_bytes_atomic(args.out / "table.md", md.encode())
    fig = plot_table(groups, args.out / "figure.png", keep=lambda m: m not in A2C_METHODS)
    a2c = plot_table(groups, args.out / "a2c.png", keep=lambda m: m in A2C_METHODS)
    beta = plot_beta(groups, args.out / "beta.png")
    js = write_json_atomic(args.out / "results.json", {**run_header("experiments.mujoco_report", argv),
                                                       "n_runs": len(runs), **rep})
    print(md)
    figures = ", ".join(str(f) for f in (fig, a2c, beta) if f is not None)
    print(f"wrote {js}, {args.out / 'table.md'} and {figures}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
