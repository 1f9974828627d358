"""The MuJoCo results table: pool finished runs per (task, observation, noise, method), test the
differences, and aggregate over tasks.

    python -m experiments.mujoco_report RUN_DIRS... [--out runs/mujoco_report] [--collect DIR]
                                        [--random-scores FILE] [--skip-unreadable]
    python -m experiments.mujoco_report --measure-random ENV... [--episodes 100] [--seed 0]
                                        [--random-scores FILE]

Each RUN_DIR is searched recursively for the ``results.json`` of finished ``experiments.mujoco``
runs (a sweep folder, a folder of collected summaries, or single runs). A run's method is its
algorithm, refined by its settings: ``rppo-separate`` for R-PPO with separately clipped gradients,
``ppo-HxH`` / ``rppo-HxH`` for other network widths. Its observation setting is the config's
``observe`` (``all``, the default and the meaning of a run that records none; ``positions``, joint
velocities removed; ``velocities``): each setting has tables of its own. Its score is the paper's:
the mean raw return of its last 10 training episodes.

A ``results.json`` that cannot be read (not JSON, truncated, not an object, fields missing), or a run
of an unknown algorithm or observation setting, is an error: every such file is named on one stderr
line and the exit status is 2, unless ``--skip-unreadable`` is given, which leaves them out, lists
each on stderr and in table.md / results.json. Unfinished runs and other tools' results.json files are
skipped (unfinished ones are counted on stderr); a finished run whose score is not finite (diverged)
is left out of the statistics and listed.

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

``--measure-random ENV...`` measures those random-policy scores instead: ``--episodes`` episodes per
task (default 100) of actions drawn uniformly in the action space's bounds, from one seed (default
0), written to FILE (replacing it) with the command and versions.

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

from rvf_tabular.core import stats
from rvf_tabular.toolkit.cli import OneLineParser, check_out_dir, int_in, nonnegative_int
from rvf_tabular.toolkit.output import run_header, save_figure_atomic, write_bytes_atomic, write_json_atomic

COMPARISONS = (("rppo", "ppo"), ("rppo", "rppo-separate"), ("rppo-separate", "ppo"), ("rppo", "ppo_large"),
               ("rppo", "gru_ppo_window"), ("rppo", "gru_ppo_episode"), ("ra2c", "a2c"))
BETA_COMPARISONS = (("rppo", "rppo-separate"),)     # beta at the end of training: joint against separate clip
METHOD_ORDER = ("ppo", "rppo", "rppo-separate", "ppo_large", "gru_ppo_window", "gru_ppo_episode", "a2c", "ra2c")
LEVEL = 0.05                                          # significance level of the Welch tests
A2C_METHODS = ("a2c", "ra2c")                         # plotted in a figure of their own (another budget)


def known_algos() -> tuple:
    """The algorithm names a run may have: the deep algorithm table's (``rvf_tabular.deep.algos``),
    built-in and registered."""
    from rvf_tabular.deep.algos import names

    return names()


OBSERVE = ("all", "positions", "velocities")          # a run's observation setting ("all" when not recorded)
OBSERVE_TEXT = {"all": "full observations", "positions": "positions only (joint velocities removed)",
                "velocities": "velocities only"}
RANDOM_SCORES = Path(__file__).resolve().parent.parent / "docs" / "mujoco" / "random_scores.json"
N_RESAMPLES = 10000                                   # stratified bootstrap resamples of the aggregate
BOOTSTRAP_SEED = 0
PROFILE_RESAMPLES = 2000                              # for the performance profiles' bands (101 thresholds)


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


def observe_of(res: dict) -> str:
    """A run's observation setting: its config's ``observe`` (the top-level ``observe`` of a run that
    records it only there), "all" when neither is recorded; ValueError (one line) for an unknown
    setting or two that disagree."""
    cfg = (res.get("signature") or {}).get("config") or {}
    inner, outer = cfg.get("observe"), res.get("observe")
    if inner is not None and outer is not None and inner != outer:
        raise ValueError(f"records observe {inner!r} in its config but {outer!r} at the top level")
    obs = inner if inner is not None else outer if outer is not None else "all"
    if obs not in OBSERVE:
        raise ValueError(f"has an unknown observation setting {obs!r} (known: {', '.join(OBSERVE)})")
    return obs


def check_run(res: dict) -> str | None:
    """Why a finished run's summary cannot be reported (one line), or None if it can."""
    try:
        for key, kinds in (("env_id", str), ("noise", (int, float)), ("seed", int), ("summary", dict)):
            v = res.get(key)
            if not isinstance(v, kinds) or isinstance(v, bool):
                return f"has no usable {key!r} (got {v!r})"
        if not (np.isfinite(res["noise"]) and res["noise"] >= 0):
            return f"has a noise that is not a finite sigma >= 0 (got {res['noise']!r})"
        for key in ("signature", "curve"):
            if not isinstance(res.get(key, {}), dict):
                return f"has a {key!r} that is not an object"
        if not isinstance(res.get("steps_trained"), int):
            return f"has no usable 'steps_trained' (got {res.get('steps_trained')!r})"
        ep = res.get("episodes")
        if not (isinstance(ep, dict) and isinstance(ep.get("global_step"), list) and isinstance(ep.get("return"), list)
                and len(ep["global_step"]) == len(ep["return"])):
            return "has no usable 'episodes' (lists 'global_step' and 'return' of one length)"
        curve = res.get("curve", {})
        if curve.get("beta_mean") and not all(isinstance(curve.get(k), list) and len(curve[k]) == len(curve["beta_mean"])
                                              for k in ("beta_std", "global_step")):
            return "has a 'curve' whose beta_mean, beta_std and global_step are not lists of one length"
        algo = res.get("algo", res.get("signature", {}).get("algo"))
        if algo not in known_algos():
            return f"is a run of an unknown algo {algo!r} (known: {', '.join(known_algos())})"
        method_of(res)
        observe_of(res)
    except ValueError as e:
        return str(e)
    except (AttributeError, TypeError, KeyError) as e:
        return f"is not shaped like an experiments.mujoco summary ({type(e).__name__}: {e})"
    return None


def read_run(path: Path) -> tuple[str, object]:
    """Classify one results.json: ("run", results) for a finished experiments.mujoco run that can be
    reported, ("unfinished", None), ("other", None) for another tool's results.json, or
    ("unreadable", reason) for one that cannot be used (not JSON, truncated, not an object, fields
    missing, an unknown algo or observation setting)."""
    try:
        text = Path(path).read_text()
    except (OSError, UnicodeDecodeError) as e:
        return "unreadable", f"cannot be read ({getattr(e, 'strerror', None) or e})"
    try:
        res = json.loads(text)
    except json.JSONDecodeError as e:
        return "unreadable", f"is not valid JSON ({e.msg} at line {e.lineno} column {e.colno}; truncated?)"
    if not isinstance(res, dict):
        return "unreadable", f"holds a JSON {type(res).__name__}, not a run summary (a JSON object)"
    if res.get("experiment") != "mujoco":
        return "other", None
    if not res.get("finished"):
        return "unfinished", None
    why = check_run(res)
    return ("unreadable", why) if why else ("run", res)


def scan_runs(dirs) -> dict:
    """Every results.json under the given folders, classified by ``read_run``: {"runs": [(path, results)]
    sorted by path, "unreadable": [(path, reason)], "unfinished": [path]} (a file reached twice counted once)."""
    found, bad, unfinished = {}, {}, {}
    for d in dirs:
        for path in sorted(Path(d).rglob("results.json")):
            key = path.resolve()
            kind, what = read_run(path)
            if kind == "run":
                found[key] = (path, what)
            elif kind == "unreadable":
                bad[key] = (path, what)
            elif kind == "unfinished":
                unfinished[key] = path
    return {"runs": [found[k] for k in sorted(found)], "unreadable": [bad[k] for k in sorted(bad)],
            "unfinished": [unfinished[k] for k in sorted(unfinished)]}


def find_runs(dirs) -> list[tuple[Path, dict]]:
    """(path, results) of every finished experiments.mujoco run under the given folders that can be
    reported, sorted by path; ``scan_runs`` also lists the files left out and why."""
    return scan_runs(dirs)["runs"]


def run_key(res: dict) -> tuple:
    return (res["env_id"], observe_of(res), float(res["noise"]), method_of(res), int(res["seed"]))


def score_of(res: dict) -> float | None:
    """The paper's score, ``summary.return_last10``; None if the run has none or it is not finite (diverged)."""
    v = res.get("summary", {}).get("return_last10")
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) else None


def unscored(runs) -> list[tuple[Path, str]]:
    """(path, reason) of the runs ``pool`` leaves out: finished, but no finite score (diverged)."""
    return [(path, f"has no finite score (return_last10 = {res.get('summary', {}).get('return_last10')!r})")
            for path, res in runs if score_of(res) is None]


# ------------------------------------------------------------------------------------ pooling
def pool(runs) -> dict:
    """{(env, observe, noise, method): [(seed, score, path, res), ...]}; a (task, observe, noise, method,
    seed) counted once (twice is a ValueError); runs without a finite score are left out (``unscored``)."""
    groups, seen = {}, {}
    for path, res in runs:
        k = run_key(res)
        if k in seen:
            obs = "" if k[1] == "all" else f" observe {k[1]}"
            raise ValueError(f"RUN_DIRS hold two runs of {k[0]}{obs} noise {k[2]:g} {k[3]} seed {k[4]}: "
                             f"{seen[k]} and {path}")
        seen[k] = path
        score = score_of(res)
        if score is None:
            continue
        groups.setdefault(k[:4], []).append((k[4], score, path, res))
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


def report(groups: dict, random_scores: dict | None = None, n_resamples: int = N_RESAMPLES,
           seed: int = BOOTSTRAP_SEED) -> dict:
    """The table rows, the Welch tests (on the paper's score and on ``late_score``), the beta statistics
    and, given ``random_scores`` ({task: mean return of the random policy}), the ``aggregate``."""
    rows, tests, betas, per_seed_beta = [], [], [], {}
    for (env, observe, noise, method), rs in groups.items():
        s = stats.summary([r[1] for r in rs])
        rows.append({"env": env, "observe": observe, "noise": noise, "method": method, **s,
                     "seeds": [r[0] for r in rs], "scores": [r[1] for r in rs],
                     "late_scores": [late_score(r[3]) for r in rs], "runs": [os.path.relpath(r[2]) for r in rs]})
        fb = [final_beta(r[3]) for r in rs]
        fb = [b for b in fb if b is not None]
        if fb:
            betas.append({"env": env, "observe": observe, "noise": noise, "method": method, "n": len(fb),
                          "beta_mean": stats.summary([b[0] for b in fb]),
                          "beta_std": stats.summary([b[1] for b in fb])})
            per_seed_beta[(env, observe, noise, method)] = fb
    late_tests = []
    for env, observe, noise in sorted({(r["env"], r["observe"], r["noise"]) for r in rows}):
        cell = {r["method"]: r for r in rows if (r["env"], r["observe"], r["noise"]) == (env, observe, noise)}
        where = {"env": env, "observe": observe, "noise": noise}
        for a, b in COMPARISONS:
            if a in cell and b in cell:
                w = stats.welch_test(cell[a]["scores"], cell[b]["scores"])
                tests.append({**where, "a": a, "b": b, "n_a": cell[a]["n"],
                              "n_b": cell[b]["n"], **w, "more_seeds": more_seeds(w)})
                la, lb = cell[a]["late_scores"], cell[b]["late_scores"]
                if None not in la + lb:
                    late_tests.append({**where, "a": a, "b": b, "n_a": len(la), "n_b": len(lb),
                                       "mean_a": float(np.mean(la)), "mean_b": float(np.mean(lb)),
                                       **stats.welch_test(la, lb)})
    beta_tests = []
    for env, observe, noise in sorted({(b["env"], b["observe"], b["noise"]) for b in betas}):
        cell = {b["method"]: b for b in betas if (b["env"], b["observe"], b["noise"]) == (env, observe, noise)}
        for a, b in BETA_COMPARISONS:
            if a in cell and b in cell:
                for i, stat in enumerate(("beta_mean", "beta_std")):
                    w = stats.welch_test([x[i] for x in per_seed_beta[(env, observe, noise, a)]],
                                         [x[i] for x in per_seed_beta[(env, observe, noise, b)]])
                    beta_tests.append({"env": env, "observe": observe, "noise": noise, "statistic": stat,
                                       "a": a, "b": b, "n_a": cell[a]["n"], "n_b": cell[b]["n"], **w})
    out = {"rows": rows, "welch_tests": tests, "late_welch_tests": late_tests, "beta": betas,
           "beta_welch_tests": beta_tests}
    if random_scores is not None:
        out["aggregate"] = aggregate(groups, random_scores, n_resamples, seed)
    return out


# ---------------------------------------------------------------------------------- aggregate
def normalisers(groups: dict, random_scores: dict) -> tuple[dict, dict]:
    """Per task, the two ends of the normalised scale: ({task: {"random", "ppo_noise0_mean",
    "ppo_noise0_n"}}, {task: why the task cannot be normalised}). The top is PPO's mean score at noise 0
    with full observations, the bottom the random policy's recorded mean return."""
    tasks = sorted({k[0] for k in groups})
    ok, missing = {}, {}
    for env in tasks:
        ppo = groups.get((env, "all", 0.0, "ppo"))
        if env not in random_scores:
            missing[env] = "no random-policy score recorded"
        elif not ppo:
            missing[env] = "no PPO run at noise 0 with full observations"
        else:
            top = float(np.mean([r[1] for r in ppo]))
            if not top > random_scores[env]:
                missing[env] = (f"PPO's mean at noise 0 ({top:.1f}) is not above the random policy's "
                                f"score ({random_scores[env]:.1f})")
            else:
                ok[env] = {"random": float(random_scores[env]), "ppo_noise0_mean": top, "ppo_noise0_n": len(ppo)}
    return ok, missing


def normalised(score: float, norm: dict) -> float:
    """(score - random) / (PPO's mean at noise 0 - random): 0 is the random policy, 1 PPO without noise."""
    return (score - norm["random"]) / (norm["ppo_noise0_mean"] - norm["random"])


def aggregate(groups: dict, random_scores: dict, n_resamples: int = N_RESAMPLES,
              seed: int = BOOTSTRAP_SEED) -> dict:
    """Agarwal et al.'s aggregates of the normalised scores, per (observe, noise) set of cells.

    A set's tasks are those with a run at that observation setting and noise that can be normalised
    (``normalisers``); a method enters the set's aggregate only with runs on every one of them (the
    others are listed with the number of tasks they have). Per method: IQM of all its runs' normalised
    scores, every task weighing the same, with the stratified bootstrap 95% interval (``stats.iqm_ci``);
    per comparison of ``COMPARISONS`` whose two methods entered: P(a > b) with its interval
    (``stats.probability_of_improvement_ci``); per method the performance profile over 101 thresholds
    spanning the set's normalised scores, with a pointwise band (``PROFILE_RESAMPLES`` resamples).
    """
    norms, missing = normalisers(groups, random_scores)
    sets = []
    for observe, noise in sorted({(k[1], k[2]) for k in groups}, key=lambda x: (OBSERVE.index(x[0]), x[1])):
        here = {k[0] for k in groups if k[1:3] == (observe, noise)}
        tasks = sorted(here & set(norms))
        entry = {"observe": observe, "noise": noise, "tasks": tasks,
                 "left_out_tasks": {env: missing[env] for env in sorted(here - set(norms))},
                 "methods": [], "left_out_methods": [], "improvement": [], "profiles": {}}
        sets.append(entry)
        methods = sorted({k[3] for k in groups if k[1:3] == (observe, noise)},
                         key=lambda m: (METHOD_ORDER.index(m) if m in METHOD_ORDER else len(METHOD_ORDER), m))
        scores = {}
        for m in methods:
            have = [env for env in tasks if (env, observe, noise, m) in groups]
            if not tasks or len(have) < len(tasks):
                entry["left_out_methods"].append({"method": m, "tasks": len(have)})
                continue
            scores[m] = [np.array([normalised(r[1], norms[env]) for r in groups[(env, observe, noise, m)]])
                         for env in tasks]
            entry["methods"].append({"method": m, **stats.iqm_ci(scores[m], n_resamples=n_resamples, seed=seed)})
        for a, b in COMPARISONS:
            if a in scores and b in scores:
                pi = stats.probability_of_improvement_ci(scores[a], scores[b], n_resamples=n_resamples, seed=seed)
                entry["improvement"].append({"a": a, "b": b, **pi})
        entry["shared_tasks"] = shared_task_comparisons(groups, norms, tasks, observe, noise, set(scores),
                                                        n_resamples, seed)
        if scores:
            every = np.concatenate([x for m in scores for x in scores[m]])
            taus = np.linspace(min(0.0, every.min()), max(1.0, every.max()), 101)
            entry["profiles"] = {"taus": taus.tolist()}
            for m, xs in scores.items():
                lo, hi = stats.performance_profile_band(xs, taus, n_resamples=PROFILE_RESAMPLES, seed=seed)
                entry["profiles"][m] = {"fraction": stats.performance_profile(xs, taus).tolist(),
                                        "lower": lo.tolist(), "upper": hi.tolist()}
    return {"normalisers": norms, "not_normalised": missing, "sets": sets, "n_resamples": n_resamples,
            "seed": seed, "level": 0.95}


def shared_task_comparisons(groups: dict, norms: dict, tasks: list, observe: str, noise: float,
                            aggregated: set, n_resamples: int = N_RESAMPLES, seed: int = BOOTSTRAP_SEED) -> list:
    """The comparisons of ``COMPARISONS`` that the aggregate of one (observe, noise) set leaves out because
    a method of the pair was not run on all its ``tasks``, made over the tasks both methods were run on
    (at least two; one task is the per-task Welch test). Each: {"a", "b", "tasks" (names), "iqm_a",
    "iqm_b" (``stats.iqm_ci`` over those tasks), "p", "ci" (``stats.probability_of_improvement_ci``)};
    the normalisers are the set's. The main aggregate's comparisons (both methods in ``aggregated``)
    are not repeated."""
    out = []
    for a, b in COMPARISONS:
        if a in aggregated and b in aggregated:
            continue
        shared = [env for env in tasks if (env, observe, noise, a) in groups and (env, observe, noise, b) in groups]
        if len(shared) < 2:
            continue
        xs = {m: [np.array([normalised(r[1], norms[env]) for r in groups[(env, observe, noise, m)]]) for env in shared]
              for m in (a, b)}
        pi = stats.probability_of_improvement_ci(xs[a], xs[b], n_resamples=n_resamples, seed=seed)
        out.append({"a": a, "b": b, "iqm_a": stats.iqm_ci(xs[a], n_resamples=n_resamples, seed=seed),
                    "iqm_b": stats.iqm_ci(xs[b], n_resamples=n_resamples, seed=seed), **pi, "tasks": shared})
    return out


# ------------------------------------------------------------------------------------- output
def _pm(m, se, digits=0):
    if m is None:
        return "n/a"
    return f"{m:.{digits}f}" if se is None else f"{m:.{digits}f} ± {se:.{digits}f}"


def _num(x, digits=2):
    return "n/a" if x is None else f"{x:.{digits}f}"


def _markdown_block(rep: dict, observe: str, aggregate_lines: list[str]) -> list[str]:
    """The tables of one observation setting (titles as for full observations when ``observe`` is "all")."""
    title = _titler(observe)
    methods = sorted({r["method"] for r in rep["rows"]},
                     key=lambda m: (METHOD_ORDER.index(m) if m in METHOD_ORDER else len(METHOD_ORDER), m))
    lines = [title("Final return (mean of the last 10 training episodes; mean ± s.e. over seeds, n seeds)"), "",
             "| task | noise | " + " | ".join(methods) + " |", "|---|---|" + "---|" * len(methods)]
    cells = {(r["env"], r["noise"], r["method"]): r for r in rep["rows"]}
    for env, noise in sorted({(r["env"], r["noise"]) for r in rep["rows"]}):
        vals = []
        for m in methods:
            r = cells.get((env, noise, m))
            vals.append("" if r is None else f"{_pm(r['mean'], r['se'])} (n={r['n']})")
        lines.append(f"| {env} | {noise:g} | " + " | ".join(vals) + " |")
    if rep["welch_tests"]:
        lines += ["", title("Welch's t-test (unequal variances) of the final returns"), "",
                  "| task | noise | comparison | difference | t | dof | p | more seeds? |",
                  "|---|---|---|---|---|---|---|---|"]
        for t in rep["welch_tests"]:
            more = {True: "yes", False: "no", None: "n/a"}[t.get("more_seeds")]
            lines.append(f"| {t['env']} | {t['noise']:g} | {t['a']} − {t['b']} (n={t['n_a']}, {t['n_b']}) | "
                         f"{_num(t['diff'], 0)} | {_num(t['t'])} | {_num(t['dof'], 1)} | {_num(t['p'], 3)} | {more} |")
        lines += ["", f"more seeds?: yes where the difference is not significant at p < {LEVEL:g} but "
                  "within one standard error (of the difference) of being so."]
    if rep.get("late_welch_tests"):
        lines += ["", title("Robustness: the same comparisons scored by the mean return of the episodes of the last "
                  "10% of training steps (more episodes than the last 10, so less end-point noise)"), "",
                  "| task | noise | comparison | means | difference | t | dof | p |", "|---|---|---|---|---|---|---|---|"]
        for t in rep["late_welch_tests"]:
            lines.append(f"| {t['env']} | {t['noise']:g} | {t['a']} − {t['b']} (n={t['n_a']}, {t['n_b']}) | "
                         f"{t['mean_a']:.0f} vs {t['mean_b']:.0f} | {_num(t['diff'], 0)} | {_num(t['t'])} | "
                         f"{_num(t['dof'], 1)} | {_num(t['p'], 3)} |")
    lines += aggregate_lines
    if rep["beta"]:
        lines += ["", title("beta over the last rollout (mean ± s.e. over seeds)"), "",
                  "| task | noise | method | mean of beta | std of beta | n |", "|---|---|---|---|---|---|"]
        for b in rep["beta"]:
            lines.append(f"| {b['env']} | {b['noise']:g} | {b['method']} | {_pm(b['beta_mean']['mean'], b['beta_mean']['se'], 3)} | "
                         f"{_pm(b['beta_std']['mean'], b['beta_std']['se'], 3)} | {b['n']} |")
    if rep.get("beta_welch_tests"):
        lines += ["", title("Welch's t-test of beta over the last rollout (per-seed mean and std of beta)"), "",
                  "| task | noise | statistic | comparison | difference | t | dof | p |",
                  "|---|---|---|---|---|---|---|---|"]
        for t in rep["beta_welch_tests"]:
            lines.append(f"| {t['env']} | {t['noise']:g} | {t['statistic']} | {t['a']} − {t['b']} (n={t['n_a']}, "
                         f"{t['n_b']}) | {_num(t['diff'], 3)} | {_num(t['t'])} | {_num(t['dof'], 1)} | {_num(t['p'], 3)} |")
    return lines



def _titler(observe: str):
    """A table title as it is for full observations, or followed by the observation setting."""
    return (lambda text: text) if observe == "all" else (lambda text: f"{text} — observations: {OBSERVE_TEXT[observe]}")


def _ci(x: dict, key: str) -> str:
    return f"{x[key]:.2f} [{x['ci'][0]:.2f}, {x['ci'][1]:.2f}]"


def _normaliser_lines(agg: dict) -> list[str]:
    lines = ["", "Normalisation of the aggregate: norm = (score − random) / (PPO's mean at noise 0 with full "
             "observations − random), per task; random is the mean raw return of episodes of uniform random "
             "actions (`--random-scores`)", "",
             "| task | random policy | PPO at noise 0 (full observations) | n |", "|---|---|---|---|"]
    for env, nm in sorted(agg["normalisers"].items()):
        lines.append(f"| {env} | {nm['random']:.1f} | {nm['ppo_noise0_mean']:.1f} | {nm['ppo_noise0_n']} |")
    for env, why in sorted(agg["not_normalised"].items()):
        lines.append(f"| {env} | NOT NORMALISED: {why} | | |")
    return lines


def _aggregate_lines(agg: dict, observe: str) -> list[str]:
    """The aggregate tables of one observation setting (empty if it has no set)."""
    sets = [x for x in agg["sets"] if x["observe"] == observe]
    if not sets:
        return []
    t = _titler(observe)
    level = f"{agg['level']:.0%}"
    lines = ["", t(f"Aggregate over tasks (Agarwal et al. 2021): interquartile mean (IQM) of the normalised scores "
                   f"of all runs, every task weighing the same [{level} stratified bootstrap CI: "
                   f"{agg['n_resamples']} resamples of the runs within each task, seed {agg['seed']}]"), "",
             "| noise | method | tasks | runs | IQM [95% CI] |", "|---|---|---|---|---|"]
    for x in sets:
        for m in x["methods"]:
            lines.append(f"| {x['noise']:g} | {m['method']} | {m['tasks']} | {m['n']} | {_ci(m, 'iqm')} |")
    if any(x["improvement"] for x in sets):
        lines += ["", t(f"Probability of improvement P(a > b): the mean over tasks of P(a run of a scores above a run of "
                        f"b) + P(equal)/2 [{level} stratified bootstrap CI]"), "",
                  "| noise | comparison | tasks | P(a > b) [95% CI] |", "|---|---|---|---|"]
        for x in sets:
            n = {m["method"]: m["n"] for m in x["methods"]}
            for c in x["improvement"]:
                lines.append(f"| {x['noise']:g} | {c['a']} > {c['b']} (n={n[c['a']]}, {n[c['b']]}) | {c['tasks']} | "
                             f"{_ci(c, 'p')} |")
    if any(x.get("shared_tasks") for x in sets):
        lines += ["", t(f"Comparisons left out of the aggregate (a method run on fewer tasks), made over the tasks both "
                        f"methods were run on: IQM of each and P(a > b) [{level} stratified bootstrap CI]"), "",
                  "| noise | comparison | tasks | IQM of a [95% CI] | IQM of b [95% CI] | P(a > b) [95% CI] |",
                  "|---|---|---|---|---|---|"]
        for x in sets:
            for c in x.get("shared_tasks", []):
                lines.append(f"| {x['noise']:g} | {c['a']} > {c['b']} (n={c['iqm_a']['n']}, {c['iqm_b']['n']}) | "
                             f"{', '.join(env.split('-')[0] for env in c['tasks'])} | {_ci(c['iqm_a'], 'iqm')} | "
                             f"{_ci(c['iqm_b'], 'iqm')} | {_ci(c, 'p')} |")
    notes = []
    for x in sets:
        if x["left_out_methods"]:
            notes.append(f"noise {x['noise']:g}, not aggregated (runs on fewer than the {len(x['tasks'])} tasks): "
                         + ", ".join(f"{m['method']} ({m['tasks']})" for m in x["left_out_methods"]))
        if x["left_out_tasks"]:
            notes.append(f"**noise {x['noise']:g}, tasks left out of the aggregate**: "
                         + "; ".join(f"{env} ({why})" for env, why in x["left_out_tasks"].items()))
    if notes:
        lines += [""] + [f"- {n}" for n in notes]
    return lines


def markdown(rep: dict) -> str:
    """Markdown tables per observation setting: final return per task and noise (mean ± s.e., n), Welch
    tests, the robustness tests, the aggregate over tasks (when the report has one), beta; then what was
    left out."""
    observes = sorted({r.get("observe", "all") for r in rep["rows"]}, key=OBSERVE.index)
    agg = rep.get("aggregate")
    blocks = []
    for observe in observes:
        sub = {k: [x for x in rep.get(k) or [] if x.get("observe", "all") == observe]
               for k in ("rows", "welch_tests", "late_welch_tests", "beta", "beta_welch_tests")}
        agg_lines = []
        if agg is not None:
            agg_lines = _aggregate_lines(agg, observe)
            if agg_lines and not blocks:                 # the normalisers once, before the first aggregate
                agg_lines = _normaliser_lines(agg) + agg_lines
        blocks.append("\n".join(_markdown_block(sub, observe, agg_lines)) + "\n")
    left = [*rep.get("left_out", [])]
    if left:
        blocks.append("\n".join(["**Left out of every table above:**", ""] +
                                 [f"- {x['run']}: {x['reason']}" for x in left]) + "\n")
    return "\n".join(blocks)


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


def _observed(label: str, obs: str) -> str:
    return label if obs == "all" else f"{label} ({obs})"


def plot_table(groups: dict, path: Path, keep=lambda method: True, observe: str | None = None) -> Path | None:
    """Tasks in columns, noise levels in rows, the methods ``keep`` accepts: mean return ± 1 s.e.
    against steps (a column's x-axis spans its longest run). Runs of one observation setting, or of
    all (``observe`` None; a method of a setting other than "all" is labelled with it). None if no
    group is kept."""
    from rvf_tabular.toolkit import plotting

    groups = {(k[0], k[2], k[3], k[1]): rs for k, rs in groups.items()
              if keep(k[3]) and (observe is None or k[1] == observe)}
    if not groups:
        return None
    plt = plotting.pyplot()
    envs = sorted({k[0] for k in groups})
    noises = sorted({k[1] for k in groups})
    fig, axes = plt.subplots(len(noises), len(envs), figsize=(3.2 * len(envs), 2.6 * len(noises)),
                             squeeze=False, sharex="col")
    for (env, noise, method, obs), rs in groups.items():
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
        plotting.band(ax, grid, mean, se if s is not None else None, method=method,
                      label=_observed(plotting.label_for(method), obs))
    for i, noise in enumerate(noises):
        for j, env in enumerate(envs):
            ax = axes[i, j]
            ax.set_title(f"{env}, noise $\\sigma$ = {noise:g}" + ("" if observe in (None, "all") else f", {observe}"))
            plotting.steps_in_millions(ax)
            if j == 0:
                ax.set_ylabel("return (last 10 episodes)")
    fig.tight_layout()
    plotting.legend_outside(fig, axes)
    out = save_figure_atomic(fig, path)
    plt.close(fig)
    return out


def plot_beta(groups: dict, path: Path, observe: str | None = None) -> Path | None:
    """Mean and standard deviation of beta over the rollout during training, per task and noise (runs of
    one observation setting, or of all as in ``plot_table``)."""
    from rvf_tabular.toolkit import plotting

    series = {(k[0], k[2], k[3], k[1]): rs for k, rs in groups.items()
              if (observe is None or k[1] == observe) and any(final_beta(r[3]) for r in rs)}
    if not series:
        return None
    plt = plotting.pyplot()
    envs = sorted({k[0] for k in series})
    fig, axes = plt.subplots(2, len(envs), figsize=(3.2 * len(envs), 5.0), squeeze=False, sharex=True)
    for (env, noise, method, obs), rs in series.items():
        runs = [r[3]["curve"] for r in rs if r[3]["curve"].get("beta_mean")]
        L = min(len(c["global_step"]) for c in runs)
        x = np.asarray(runs[0]["global_step"][:L], float)
        for row, key in enumerate(("beta_mean", "beta_std")):
            v = np.asarray([c[key][:L] for c in runs], float)
            m, se = stats.mean_and_se(v, axis=0)
            plotting.band(axes[row, envs.index(env)], x, m, se, method=method,
                          label=f"{_observed(plotting.label_for(method), obs)}, $\\sigma$ = {noise:g}",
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


def plot_profiles(agg: dict, path: Path) -> Path | None:
    """Performance profiles of the aggregate: one panel per (observe, noise) set, per method the fraction
    of runs whose normalised score is above tau, with its 95% stratified bootstrap band. None if no set
    has an aggregated method."""
    from rvf_tabular.toolkit import plotting

    sets = [x for x in agg["sets"] if x["methods"]]
    if not sets:
        return None
    plt = plotting.pyplot()
    fig, axes = plt.subplots(1, len(sets), figsize=(3.6 * len(sets), 3.0), squeeze=False)
    for ax, x in zip(axes[0], sets):
        taus = np.asarray(x["profiles"]["taus"])
        for m in x["methods"]:
            pr = x["profiles"][m["method"]]
            line = plotting.band(ax, taus, pr["fraction"], method=m["method"])
            ax.fill_between(taus, pr["lower"], pr["upper"], color=line.get_color(), alpha=0.2, lw=0)
        obs = "" if x["observe"] == "all" else f", {x['observe']}"
        ax.set_title(f"noise $\\sigma$ = {x['noise']:g}{obs} ({len(x['tasks'])} tasks)")
        ax.set_xlabel(r"normalised score $\tau$")
        ax.set_ylabel(r"fraction of runs with score $> \tau$")
        ax.set_ylim(-0.02, 1.02)
    fig.tight_layout()
    plotting.legend_outside(fig, axes)
    out = save_figure_atomic(fig, path)
    plt.close(fig)
    return out


def measure_random(env_id: str, episodes: int = 100, seed: int = 0) -> dict:
    """The random policy's score on one task, measured as the report scores a run: the mean raw return
    (the sum of the env's rewards, no normalisation) of ``episodes`` whole episodes of actions drawn
    uniformly in the action space's bounds, on the env ``experiments.mujoco`` trains on
    (``rvf_tabular.deep.envs.make_env``: the default time limit). One seed: the env is reset with it
    once, then continues its own stream; actions come from ``numpy.random.default_rng(seed)``.
    Returns {"mean", "se", "std", "n", "mean_length", "seed"}."""
    from rvf_tabular.deep.envs import make_env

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
    """Copy each run's results.json to DEST/NAME/results.json (compact, ``portable_command``), NAME =
    ENV_METHOD[_OBSERVE]_noiseN_seedS (OBSERVE only when not "all"); returns how many."""
    for path, res in runs:
        obs = observe_of(res)
        name = (f"{res['env_id']}_{method_of(res)}{'' if obs == 'all' else '_' + obs}"
                f"_noise{float(res['noise']):g}_seed{res['seed']}")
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
    p.add_argument("--measure-random", nargs="+", metavar="ENV", default=None,
                   help="measure the random policy's score on these gymnasium ids and write --random-scores")
    p.add_argument("--episodes", type=int_in(1, 100000), default=None,
                   help="episodes per task for --measure-random (default 100)")
    p.add_argument("--seed", type=nonnegative_int, default=None, help="seed for --measure-random (default 0)")
    return p


def _relative(path: Path) -> str:
    """A path for the record: relative to where the command ran when it lies below it."""
    rel = os.path.relpath(path)
    return str(path) if rel.startswith("..") else rel


def _main_measure(p, args, argv, scores_file: Path) -> int:
    import gymnasium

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


def main(argv=None) -> int:
    p = build_parser()
    args = p.parse_args(argv)
    scores_file = args.random_scores if args.random_scores is not None else RANDOM_SCORES
    if args.measure_random is not None:
        args.episodes = 100 if args.episodes is None else args.episodes
        args.seed = 0 if args.seed is None else args.seed
        return _main_measure(p, args, argv, scores_file)
    for flag in ("episodes", "seed"):
        if getattr(args, flag) is not None:
            p.error(f"--{flag} is an option of --measure-random, which was not given")
    if not args.run_dirs:
        p.error("give at least one RUN_DIR (or --measure-random ENV...)")
    for d in args.run_dirs:
        if not Path(d).is_dir():
            p.error(f"RUN_DIR {d} is not a folder")
    check_out_dir(p, args.out, "--out")
    if args.collect is not None:
        check_out_dir(p, args.collect, "--collect")
    try:
        random_scores = load_random_scores(scores_file)
    except FileNotFoundError:
        random_scores = {}
        print(f"WARNING: no random-policy scores at {scores_file}: no task can be normalised, so there is no "
              f"aggregate (measure them with --measure-random ENV...)", file=sys.stderr)
    except (ValueError, OSError) as e:
        p.error(str(e) if isinstance(e, ValueError) else f"--random-scores {scores_file}: {e.strerror or e}")
    scan = scan_runs(args.run_dirs)
    runs = scan["runs"]
    bad = [(str(path), why) for path, why in scan["unreadable"]]
    if bad and not args.skip_unreadable:
        p.error(f"{len(bad)} run summar{'y' if len(bad) == 1 else 'ies'} under RUN_DIRS cannot be used "
                f"(--skip-unreadable leaves them out): " + "; ".join(f"{path} {why}" for path, why in bad))
    left_out = [{"run": _relative(Path(path)), "reason": why} for path, why in bad]
    left_out += [{"run": _relative(path), "reason": why} for path, why in unscored(runs)]
    for x in left_out:
        print(f"WARNING: left out {x['run']}: {x['reason']}", file=sys.stderr)
    if scan["unfinished"]:
        print(f"note: {len(scan['unfinished'])} unfinished run(s) not reported", file=sys.stderr)
    if not runs:
        p.error(f"RUN_DIRS hold no finished experiments.mujoco run: {' '.join(args.run_dirs)}")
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
        figs = []
        for observe in OBSERVE:
            suffix = "" if observe == "all" else f"_{observe}"
            figs.append(plot_table(groups, args.out / f"figure{suffix}.png", observe=observe,
                                   keep=lambda m: m not in A2C_METHODS))
            figs.append(plot_table(groups, args.out / f"a2c{suffix}.png", observe=observe,
                                   keep=lambda m: m in A2C_METHODS))
            figs.append(plot_beta(groups, args.out / f"beta{suffix}.png", observe=observe))
        figs.append(plot_profiles(rep["aggregate"], args.out / "profile.png"))
        js = write_json_atomic(args.out / "results.json", {**run_header("experiments.mujoco_report", argv),
                                                           "n_runs": len(runs), **rep})
    except OSError as e:
        p.error(f"cannot write the report: {e.strerror or e} ({getattr(e, 'filename', None) or args.out})")
    print(md)
    figures = ", ".join(str(f) for f in figs if f is not None)
    print(f"wrote {js}, {args.out / 'table.md'} and {figures}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
