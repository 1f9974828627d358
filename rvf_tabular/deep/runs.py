"""A run of ``experiments.mujoco``: its folder's name, training a run into its folder, and reading
finished runs back for a report.

* Naming: ``run_name`` (ENV_METHOD[_OBSERVE]_noiseSIGMA_seedS), ``default_out``.
* Settings: ``check_settings``, the one check of a run's settings (algo, seed, steps, noise,
  observation setting, critic arguments) for the command lines and for a recorded run alike.
* One run into its folder: ``run_experiment`` trains (``algos.train`` with the folder, so it
  checkpoints and resumes there), evaluates, and writes results.json (``run_header`` first, then the
  signature, versions, summary numbers, curve, episodes and evaluation) and learning_curve.png.
  ``experiments.mujoco`` and the sweep's workers both run it.
* Reading: ``read_run`` classifies one results.json, ``scan_runs`` every one under some folders,
  saying why each one that cannot be used is left out; ``method_of`` (the algorithm, or a variant of
  it, ``-HxH`` for other widths), ``observe_of``, ``score_of`` (the paper's score: the mean raw return
  of the last 10 training episodes), ``late_score``, ``final_beta``; ``pool`` groups runs by (task,
  observation setting, noise, method). ``report`` tests and aggregates the pooled runs.
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from ..learners.plugins import is_file_plugin
from ..toolkit import plotting
from ..toolkit.output import library_versions, run_header, save_figure_atomic, write_json_atomic
from . import algos
from .common import SettingError
from .observe import OBSERVATIONS, check_observe
from .ppo import MAX_TOTAL_STEPS
from .resume import RUN_FOLDER_FILES

__all__ = ["MAX_NOISE", "RUN_FILES", "OBSERVE", "OBSERVE_TEXT", "run_name", "default_out", "check_noise",
           "check_settings", "summarize",
           "plot_learning_curve", "run_record", "run_experiment", "method_of", "observe_of", "check_run", "read_run",
           "scan_runs", "find_runs", "run_key", "score_of", "unscored", "pool", "final_beta", "late_score",
           "return_curve"]

MAX_NOISE = 10.0          # the largest sensor noise sigma (on the normalised observation) a run may have
RUN_FILES = ("results.json", "curve.csv", "episodes.csv", "learning_curve.png")   # a finished run's outputs
EXPERIMENT, COMMAND = "mujoco", "experiments.mujoco"    # how a run's results.json names its experiment and command
OBSERVE = OBSERVATIONS                                  # a run's observation setting ("all" when not recorded)
OBSERVE_TEXT = {"all": "full observations", "positions": "positions only (joint velocities removed)",
                "velocities": "velocities only"}


# ------------------------------------------------------------------------------------- naming
def run_name(env_id: str, algo: str, noise: float, seed: int, observe: str = "all") -> str:
    """ENV_ALGO_noiseSIGMA_seedS, with _OBSERVE after ALGO when the run does not observe everything
    (a MODULE:ID env is named MODULE_ID, a FILE.py:ID env by the file's name: STEM_ID)."""
    obs = "" if observe == "all" else f"_{observe}"
    module, _, name = env_id.rpartition(":")
    env = f"{Path(module).stem}_{name}" if module and is_file_plugin(module) else env_id.replace(":", "_")
    return f"{env}_{algo}{obs}_noise{noise:g}_seed{seed}"


def default_out(env_id: str, algo: str, noise: float, seed: int, observe: str = "all") -> str:
    """runs/mujoco/RUN_NAME (``run_name``): where ``experiments.mujoco`` writes a run by default."""
    return os.path.join("runs", "mujoco", run_name(env_id, algo, noise, seed, observe))


# ------------------------------------------------------------------------------------ one run
def summarize(res: dict, steps_trained: int) -> dict:
    """Final numbers of a run: the last 10 training episodes (the paper's measure), the evaluation."""
    eps = res["episodes"]
    rets = np.array([e[1] for e in eps], dtype=float)
    steps = np.array([e[0] for e in eps], dtype=float)
    last_steps = rets[steps > 0.9 * steps_trained]
    ev = np.array(res["eval_returns"], dtype=float)
    curve, wall = res["curve"], res["wall_time"]
    return {
        "episodes": int(len(rets)),
        "return_last10": float(rets[-10:].mean()) if len(rets) else None,
        "return_last10pct_steps": float(last_steps.mean()) if len(last_steps) else None,
        "eval_mean": float(ev.mean()) if len(ev) else None,
        "eval_std": float(ev.std()) if len(ev) else None,
        "wall_time_s": wall,
        "steps_per_s": (curve[-1]["global_step"] / wall) if curve and wall > 0 else None,
    }


def plot_learning_curve(out: str, res: dict, title: str) -> str:
    """OUT/learning_curve.png of a training result (``common.training_result``): episodic return, KL /
    clip fraction, value loss / explained variance, entropy; returns its path."""
    plt = plotting.pyplot()
    eps, curve = res["episodes"], res["curve"]
    fig, axes = plt.subplots(1, 4, figsize=(19, 4))
    ax = axes[0]
    if eps:
        s = np.array([e[0] for e in eps], dtype=float)
        r = np.array([e[1] for e in eps], dtype=float)
        ax.plot(s, r, ".", ms=2, alpha=0.3, color="tab:blue", label="episode")
        k = min(20, len(r))
        ax.plot(s[k - 1:], np.convolve(r, np.ones(k) / k, mode="valid"), color="tab:blue", label=f"mean of {k}")
        ax.legend(loc="upper left")
    ax.set_ylabel("episodic return (raw)")
    ax.set_title(title)
    steps = [c["global_step"] for c in curve]
    nan = lambda x: np.nan if x is None else x          # noqa: E731
    axes[1].plot(steps, [nan(c.get("approx_kl")) for c in curve], label="approx KL")
    axes[1].plot(steps, [nan(c.get("clipfrac")) for c in curve], label="clip fraction")
    axes[1].legend()
    axes[2].semilogy(steps, [nan(c.get("value_loss")) for c in curve], color="tab:red", label="value loss")
    axes[2].set_ylabel("value loss (normalised rewards)")
    twin = axes[2].twinx()
    twin.plot(steps, [nan(c.get("explained_variance")) for c in curve], color="tab:green")
    twin.set_ylabel("explained variance", color="tab:green")
    twin.set_ylim(-0.1, 1.05)
    axes[3].plot(steps, [nan(c.get("entropy")) for c in curve], label="policy entropy")
    axes[3].legend()
    for a in axes:
        plotting.steps_in_millions(a)
    fig.tight_layout()
    path = save_figure_atomic(fig, os.path.join(out, "learning_curve.png"), dpi=100)
    plt.close(fig)
    return str(path)


def run_record(res: dict, env_id: str, algo: str, cfg, seed: int, argv=None) -> dict:
    """A run's results.json: ``run_header`` (the command ``experiments.mujoco`` ARGV), the run's
    settings and signature, the package versions, ``summarize``'s numbers, the evaluation, the curve
    (one list per column) and the episodes."""
    cols = list(res["curve"][0].keys()) if res["curve"] else []
    return {
        **run_header(COMMAND, argv, seed=int(seed)),
        "experiment": EXPERIMENT, "env_id": env_id, "algo": algo, "seed": int(seed), "noise": float(cfg.noise),
        **({} if cfg.observe == "all" else {"observe": cfg.observe}),
        "steps": int(cfg.total_steps), "steps_trained": cfg.steps_trained, "finished": res["finished"],
        "signature": res["signature"], "versions": library_versions(),
        "summary": summarize(res, cfg.steps_trained),
        "eval": {"episodes": len(res["eval_returns"]), "returns": res["eval_returns"],
                 "lengths": res["eval_lengths"], "policy": "deterministic (mean action), obs stats frozen"},
        "curve": {k: [row.get(k) for row in res["curve"]] for k in cols},
        "episodes": {"global_step": [e[0] for e in res["episodes"]], "return": [e[1] for e in res["episodes"]],
                     "length": [e[2] for e in res["episodes"]]},
        "notes": ["null in a curve means undefined (no finished episode yet, or zero return variance)"],
    }


def run_experiment(env_id: str, algo: str, cfg, seed: int, out: str, *, critic_kwargs=None,
                   resume: bool = False, eval_episodes: int = 10, checkpoint_every: int = 1, log=None,
                   stop_after=None, argv=None) -> dict:
    """One run into the folder ``out``: train (``algos.train`` with the folder), evaluate, write
    results.json (``run_record``; ``argv`` the ``experiments.mujoco`` command line that makes the run)
    and learning_curve.png. Returns the record with "png" and "out" added.

    Inputs are checked by the caller. Raises the library's ValueErrors (CheckpointError,
    CheckpointMismatch, RunLocked, a bad env) and DivergenceError.
    """
    kwargs = {} if log is None else {"log": log}
    res = algos.train(algo, env_id, cfg, seed, critic_kwargs=critic_kwargs, run_dir=out, resume=resume,
                      checkpoint_every=checkpoint_every, eval_episodes=eval_episodes, stop_after=stop_after,
                      **kwargs)
    results = run_record(res, env_id, algo, cfg, seed, argv)
    write_json_atomic(os.path.join(out, "results.json"), results)
    seen = "" if cfg.observe == "all" else f", observing {cfg.observe} only"
    title = f"{algos.style(algo).label} on {env_id}, seed {seed}, noise {cfg.noise:g}{seen}"
    results["png"] = plot_learning_curve(out, res, title)
    results["out"] = out
    return results


# ------------------------------------------------------------------------------------ settings
def check_noise(noise) -> None:
    """The one check of a run's sensor noise: ``SettingError`` unless a finite sigma in [0, MAX_NOISE]."""
    if (isinstance(noise, bool) or not isinstance(noise, (int, float, np.integer, np.floating))
            or not (math.isfinite(noise) and 0 <= noise <= MAX_NOISE)):
        raise SettingError("noise", f"must be a finite sigma in [0, {MAX_NOISE:g}], got {noise!r}")


def check_settings(algo: str, env_id: str, seed, noise, observe: str, steps, critic_kwargs=None) -> None:
    """The one check of a run's settings, whether a command line gives them (``experiments.mujoco``,
    the sweep's runs) or a finished run recorded them (``experiments.mujoco_reproduce``):
    ``SettingError`` (one line naming the setting) unless ``algo`` is in the table, ``seed`` an
    integer >= 0, ``steps`` an integer in [1, MAX_TOTAL_STEPS], ``noise`` a sigma (``check_noise``),
    ``observe`` a setting ``env_id``'s task has (``observe.check_observe``) and ``critic_kwargs``
    arguments of the algorithm's critic (``algos.critic_defaults``) that its ``check_args`` accepts.
    The env id itself is ``envs.check_env_id``'s to check."""
    if algo not in algos.names():
        raise SettingError("algo", f"must be one of {', '.join(algos.names())}, got {algo!r}")
    for name, v, lo, hi in (("seed", seed, 0, None), ("steps", steps, 1, MAX_TOTAL_STEPS)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo or (hi is not None and v > hi):
            within = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
            raise SettingError(name, f"must be an integer {within}, got {v!r}")
    check_noise(noise)
    try:
        check_observe(observe, env_id)
    except ValueError as e:
        raise SettingError("observe", str(e).removeprefix("observe ")) from None
    defaults = algos.critic_defaults(algo)
    kwargs = dict(critic_kwargs or {})
    for k in kwargs:
        if k not in defaults:
            raise SettingError(k, f"does not apply to algo {algo} (its critic takes "
                                  f"{', '.join(defaults) or 'no settings'})")
    if defaults:
        check = getattr(algos.critic_class(algo), "check_args", None)
        if check is not None:
            check(**{**defaults, **kwargs})


# ------------------------------------------------------------------------------------- reading
def method_of(res: dict) -> str:
    """A run's method: its algorithm, or the table's variant of it whose critic settings the run has
    (``algos.Entry.variants``: rppo-separate for R-PPO with a separate clip); a PPO-with-critic
    algorithm (``ppo``, ``rppo``, a registered critic) at other hidden widths than 64-64 adds
    "-HxH"."""
    sig = res.get("signature", {})
    name = res.get("algo", sig.get("algo", "?"))
    e = algos.entry(name) if name in algos.names() else None
    if e is None or e.builder is not algos.build_ppo:          # a baseline: its own name (ppo_large, a2c, ...)
        return name
    critic = sig.get("critic", {})
    for v in e.variants:
        if all(critic.get(k) == want for k, want in v.settings.items()):
            name = v.name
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
    try:
        check_observe(obs)
    except ValueError:
        raise ValueError(f"has an unknown observation setting {obs!r} (known: {', '.join(OBSERVE)})") from None
    return obs


def check_run(res: dict) -> str | None:
    """Why a finished run's summary cannot be reported (one line), or None if it can."""
    try:
        for key, kinds in (("env_id", str), ("noise", (int, float)), ("seed", int), ("summary", dict)):
            v = res.get(key)
            if not isinstance(v, kinds) or isinstance(v, bool):
                return f"has no usable {key!r} (got {v!r})"
        check_noise(res["noise"])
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
        if algo not in algos.names():
            return f"is a run of an unknown algo {algo!r} (known: {', '.join(algos.names())})"
        method_of(res)
        observe_of(res)
    except SettingError as e:
        return f"records an invalid setting: {e}"
    except ValueError as e:
        return str(e)
    except (AttributeError, TypeError, KeyError) as e:
        return f"is not shaped like an experiments.mujoco summary ({type(e).__name__}: {e})"
    return None


def read_run(path: Path) -> tuple[str, object]:
    """Classify one results.json: ("run", results) for a finished experiments.mujoco run that can be
    reported, ("unfinished", reason), ("other", None) for another tool's results.json (its
    ``experiment`` another), or ("unreadable", reason) for one that cannot be used (not JSON,
    truncated, not an object, fields missing, an unknown algo or observation setting)."""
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
    if "experiment" not in res:
        return "unreadable", "has no 'experiment' field (every results.json starts with one)"
    if res.get("experiment") != EXPERIMENT:
        return "other", None
    if not res.get("finished"):
        return "unfinished", "unfinished (its results.json says finished: false)"
    why = check_run(res)
    return ("unreadable", why) if why else ("run", res)


def scan_runs(dirs) -> dict:
    """Every run under the given folders: each results.json classified by ``read_run``, and each run
    folder without one (it holds a checkpoint or another of a run's files, ``RUN_FOLDER_FILES``: a run
    killed or still training). {"runs": [(path, results)] sorted by path, "unreadable": [(path,
    reason)], "unfinished": [(path, reason)]} (the results.json, or the folder without one); a file
    reached twice is counted once."""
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
                unfinished[key] = (path, what)
        held: dict = {}
        for name in (*(n for n in RUN_FOLDER_FILES if n != "results.json"), "checkpoint.npz.damaged"):
            for f in Path(d).rglob(name):
                if f.is_file() and not (f.parent / "results.json").exists():
                    held.setdefault(f.parent, []).append(name)
        for folder, names in held.items():
            what = ("a checkpoint but no results.json (killed, or still training)" if "checkpoint.npz" in names
                    else f"no results.json, only {', '.join(names)}")
            unfinished[folder.resolve()] = (folder, f"unfinished: {what}")
    return {"runs": [found[k] for k in sorted(found)], "unreadable": [bad[k] for k in sorted(bad)],
            "unfinished": [unfinished[k] for k in sorted(unfinished)]}


def find_runs(dirs) -> list[tuple[Path, dict]]:
    """(path, results) of every finished experiments.mujoco run under the given folders that can be
    reported, sorted by path; ``scan_runs`` also lists the files left out and why."""
    return scan_runs(dirs)["runs"]


def run_key(res: dict) -> tuple:
    """(env, observe, noise, method, seed): what makes a run one of its kind."""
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


def late_score(res: dict) -> float | None:
    """A second score, for robustness: the mean return of the episodes of the last 10% of training
    steps (``summary.return_last10pct_steps``); None if the run has none or it is not finite."""
    v = res.get("summary", {}).get("return_last10pct_steps")
    return float(v) if v is not None and np.isfinite(v) else None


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


