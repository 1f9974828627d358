"""The report of finished runs pooled by ``runs.pool``: per (task, observation setting, noise,
method) the mean score with its standard error, Welch's t-tests of the paper's comparisons, beta at
the end of training, and the aggregate over tasks; as Markdown tables and figures.

``report(groups, random_scores)`` computes it all. The aggregate (Agarwal et al., NeurIPS 2021)
normalises each run's score per task, norm = (score - random) / (PPO's mean at noise 0 with full
observations - random), and gives per observation setting and noise level the interquartile mean of
every method with runs on all the set's tasks (every task weighing the same, ``stats.balanced_iqm``),
the probability of improvement of each comparison and performance profiles, each with a 95%
stratified bootstrap interval; comparisons left out because a method ran on fewer tasks are made over
the tasks both ran on. ``markdown`` writes the tables; ``plot_table``, ``plot_beta`` and
``plot_profiles`` the figures. Methods are ordered, labelled, coloured and marked as the algorithm
table says (``algos.methods``, ``algos.style``).
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..core import stats
from ..toolkit import plotting
from ..toolkit.output import save_figure_atomic
from . import algos
from .runs import OBSERVE, OBSERVE_TEXT, final_beta, late_score, return_curve

__all__ = ["COMPARISONS", "BETA_COMPARISONS", "LEVEL", "N_RESAMPLES", "BOOTSTRAP_SEED", "PROFILE_RESAMPLES",
           "method_order", "more_seeds", "report", "normalisers", "normalised", "aggregate",
           "shared_task_comparisons", "markdown", "plot_table", "plot_beta", "plot_profiles"]

COMPARISONS = (("rppo", "ppo"), ("rppo", "rppo-separate"), ("rppo-separate", "ppo"), ("rppo", "ppo_large"),
               ("rppo", "gru_ppo_window"), ("rppo", "gru_ppo_episode"), ("ra2c", "a2c"))
BETA_COMPARISONS = (("rppo", "rppo-separate"),)     # beta at the end of training: joint against separate clip
LEVEL = 0.05                                          # significance level of the Welch tests
N_RESAMPLES = 10000                                   # stratified bootstrap resamples of the aggregate
BOOTSTRAP_SEED = 0
PROFILE_RESAMPLES = 2000                              # for the performance profiles' bands (101 thresholds)


def method_order(methods) -> list:
    """``methods`` in the algorithm table's order (``algos.methods``), those it does not know after
    them by name."""
    known = algos.methods()
    return sorted(methods, key=lambda m: (known.index(m) if m in known else len(known), m))


# ------------------------------------------------------------------------------------- testing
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
        methods = method_order({k[3] for k in groups if k[1:3] == (observe, noise)})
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


# ------------------------------------------------------------------------------------- tables
def _pm(m, se, digits=0):
    if m is None:
        return "n/a"
    return f"{m:.{digits}f}" if se is None else f"{m:.{digits}f} ± {se:.{digits}f}"


def _num(x, digits=2):
    return "n/a" if x is None else f"{x:.{digits}f}"


def _markdown_block(rep: dict, observe: str, aggregate_lines: list[str]) -> list[str]:
    """The tables of one observation setting (titles as for full observations when ``observe`` is "all")."""
    title = _titler(observe)
    methods = method_order({r["method"] for r in rep["rows"]})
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


# ------------------------------------------------------------------------------------ figures
def _observed(label: str, obs: str) -> str:
    """A figure label, followed by the observation setting when it is not "all"."""
    return label if obs == "all" else f"{label} ({obs})"


def _band(ax, x, mean, se, method: str, label=None, marker=None):
    """``plotting.band`` of one method in its table style (``algos.style``): its label (or ``label``),
    colour and marker (or ``marker``)."""
    st = algos.style(method)
    return plotting.band(ax, x, mean, se, label=st.label if label is None else label, color=st.color,
                         marker=st.marker if marker is None else marker)


def plot_table(groups: dict, path: Path, keep=lambda method: True, observe: str | None = None) -> Path | None:
    """Tasks in columns, noise levels in rows, the methods ``keep`` accepts: mean return ± 1 s.e.
    against steps (a column's x-axis spans its longest run). Runs of one observation setting, or of
    all (``observe`` None; a method of a setting other than "all" is labelled with it). None if no
    group is kept."""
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
        _band(ax, grid, mean, se if s is not None else None, method, _observed(algos.style(method).label, obs))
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
            _band(axes[row, envs.index(env)], x, m, se, method,
                  f"{_observed(algos.style(method).label, obs)}, $\\sigma$ = {noise:g}", "o" if noise == 0 else "s")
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
    sets = [x for x in agg["sets"] if x["methods"]]
    if not sets:
        return None
    plt = plotting.pyplot()
    fig, axes = plt.subplots(1, len(sets), figsize=(3.6 * len(sets), 3.0), squeeze=False)
    for ax, x in zip(axes[0], sets):
        taus = np.asarray(x["profiles"]["taus"])
        for m in x["methods"]:
            pr = x["profiles"][m["method"]]
            line = _band(ax, taus, pr["fraction"], None, m["method"])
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


