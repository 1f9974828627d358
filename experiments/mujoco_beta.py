"""The beta analysis (paper, "Qualitative interpretation of the emphasis function"): beta along one trajectory.

    python -m experiments.mujoco_beta --run DIR [--out DIR/beta_trajectory] [--seed 0] [--noise SIGMA]
                                      [--window 300]

``DIR`` is the output folder of a finished (or checkpointed) ``--algo rppo`` run of
``experiments.mujoco``: the agent, its observation statistics and its critic are restored from
``DIR/checkpoint.npz``. One episode of the deterministic policy a = clip(mu(s)) is played (sensor
noise as in training unless ``--noise`` says otherwise), and at every step we record beta(s_t), V(s_t),
V^beta_t (Eq. (value), reset at the start), and the gait from the MuJoCo simulator: which geoms touch
the floor (``MjData.contact``), the foot height and the torso height / angle. A step is *stance* when a
foot touches the floor and *flight* otherwise; take-off and landing are the switches between them.

The paper claims beta is high when the agent must make an important decision, at take-off and at
landing, and low in the air. The analysis reports, without any fitting: mean beta in stance and in
flight, mean beta within +-``--event-radius`` steps of a take-off or a landing against the rest, and the
mean beta as a function of the step relative to landings and take-offs (event-aligned averages over
+-``--aligned-radius`` steps, with the offsets of their maximum and minimum).

Writes ``OUT/beta_trajectory.json`` (per-step arrays and the summary) and ``OUT/beta_trajectory.png``
(beta against time with stance shaded and events marked, the foot and torso heights, V and V^beta,
and the event-aligned averages).
"""
from __future__ import annotations

import os
import sys

import numpy as np

from rvf_tabular.core.rvf import rvf_online, sigmoid
from rvf_tabular.deep.algos import restore_agent
from rvf_tabular.deep.blas import set_blas_threads
from rvf_tabular.deep.checkpoint import load_checkpoint
from rvf_tabular.deep.envs import is_mujoco_env, make_env
from rvf_tabular.deep.rollout import PolicyEpisode
from rvf_tabular.deep.runs import MAX_NOISE, check_noise
from rvf_tabular.toolkit import plotting
from rvf_tabular.toolkit.cli import OneLineParser, check_out_dir
from rvf_tabular.toolkit.output import run_header, save_figure_atomic, write_json_atomic


# ------------------------------------------------------------------------------------- gait
def floor_contacts(model, data, floor_id: int) -> set:
    """Ids of the geoms touching the floor geom in this simulator state (``MjData.contact``)."""
    out = set()
    for i in range(data.ncon):
        c = data.contact[i]
        g1, g2 = int(c.geom1), int(c.geom2)
        if g1 == floor_id:
            out.add(g2)
        elif g2 == floor_id:
            out.add(g1)
    return out


def gait_events(contact: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(take-off steps, landing steps) of a boolean stance sequence: t where contact switches off / on."""
    c = np.asarray(contact, dtype=bool)
    sw = np.flatnonzero(c[1:] != c[:-1]) + 1
    return sw[~c[sw]], sw[c[sw]]


def event_aligned_mean(x: np.ndarray, events: np.ndarray, radius: int):
    """Mean (and count) of x[e + k] over events e, for k = -radius..radius (out-of-range terms skipped)."""
    ks = np.arange(-radius, radius + 1)
    sums, counts = np.zeros(ks.size), np.zeros(ks.size, dtype=int)
    for e in events:
        idx = e + ks
        ok = (idx >= 0) & (idx < x.size)
        sums[ok] += x[idx[ok]]
        counts[ok] += 1
    with np.errstate(invalid="ignore"):
        return ks, np.where(counts > 0, sums / np.maximum(counts, 1), np.nan), counts


def near_events(n: int, events: np.ndarray, radius: int) -> np.ndarray:
    """Boolean mask of the steps within +-radius of any event."""
    m = np.zeros(n, dtype=bool)
    for e in events:
        m[max(0, e - radius):min(n, e + radius + 1)] = True
    return m


# ------------------------------------------------------------------------------------- rollout
def _legged_env(run_dir: str):
    """(checkpoint path, its signature, the run's env, floor geom id, foot geom ids, geom names) of an
    R-PPO run on a legged MuJoCo task; ValueError (one line) otherwise."""
    ckpt = os.path.join(run_dir, "checkpoint.npz")
    if not os.path.isfile(ckpt):
        raise ValueError(f"--run must be an experiments.mujoco output folder with checkpoint.npz, got {run_dir!r}")
    meta, _ = load_checkpoint(ckpt)
    sig = meta.get("signature", {})
    if sig.get("algo") != "rppo":
        raise ValueError(f"--run must be an --algo rppo run, got {sig.get('algo')!r} in {run_dir!r}")
    env_id = sig["env_id"]
    env = make_env(env_id, sig.get("config", {}).get("observe", "all"))
    if not is_mujoco_env(env):
        env.close()
        raise ValueError(f"--run must be on a MuJoCo task, got {env_id!r}")
    import mujoco      # lazily: an optional package, slow to import (the run's env needed it already)

    model = env.unwrapped.model
    geoms = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, i) or f"geom{i}" for i in range(model.ngeom)]
    feet = [i for i, g in enumerate(geoms) if "foot" in g]
    if "floor" not in geoms or not feet:
        env.close()
        raise ValueError(f"--run must be on a legged task with a floor and feet (Hopper, Walker2d, "
                         f"HalfCheetah), got {env_id!r}")
    return ckpt, sig, env, geoms.index("floor"), feet, geoms


def play_episode(run_dir: str, seed: int = 0, noise=None, max_steps: int = 1000) -> dict:
    """One deterministic episode of a trained R-PPO agent, with beta, V, V^beta and the gait per step.

    Works on any legged MuJoCo task whose model has a geom named "floor" and geoms whose names
    contain "foot" (Hopper, Walker2d, HalfCheetah); ValueError (one line) for another task. The
    episode is ``rollout.PolicyEpisode`` (noise as in training); V^beta follows Eq. (value) from
    V^beta_0 = V_0.
    """
    ckpt, sig, env, floor_id, feet, geoms = _legged_env(run_dir)
    model, data = env.unwrapped.model, env.unwrapped.data
    agent, norm, meta = restore_agent(ckpt)
    sigma = float(sig["config"]["noise"]) if noise is None else float(noise)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 7]))
    rec = {k: [] for k in ("beta", "v", "vbeta", "reward", "contact", "foot_height", "torso_height",
                           "torso_angle", "contact_geoms")}
    ep = PolicyEpisode(env, agent, norm, seed, sigma, rng, max_steps=max_steps)
    for t, _z, _mu, heads in ep:                      # heads: V, then beta's logit
        touching = floor_contacts(model, data, floor_id)
        rec["beta"].append(float(sigmoid(np.float64(heads[1]))))
        rec["v"].append(float(heads[0]))
        rec["contact"].append(bool(touching & set(feet)))
        rec["contact_geoms"].append(sorted(geoms[i] for i in touching))
        rec["foot_height"].append(float(min(data.geom_xpos[i, 2] - model.geom_size[i, 0] for i in feet)))
        rec["torso_height"].append(float(data.qpos[1]))
        rec["torso_angle"].append(float(data.qpos[2]))
    rec["reward"] = ep.rewards
    starts = np.arange(len(rec["v"])) == 0
    rec["vbeta"] = rvf_online(rec["v"], rec["beta"], starts, 0.0).tolist()     # Eq. (value), V^beta_0 = V_0
    env.close()
    rec.update(env_id=sig["env_id"], noise=sigma, seed=int(seed), episode_return=float(ep.total),
               length=ep.length, terminated=ep.terminated, geoms=geoms,
               feet=[geoms[i] for i in feet], checkpoint_iteration=int(meta["iteration"]),
               checkpoint_step=int(meta["global_step"]))
    return rec


def analyse(rec: dict, radius: int, aligned_radius: int = 30) -> dict:
    """Summary numbers of beta against the gait (see the module docstring).

    ``radius``: steps around an event that count as "near" it; ``aligned_radius``: the offsets of the
    event-aligned averages.
    """
    beta = np.asarray(rec["beta"])
    contact = np.asarray(rec["contact"], dtype=bool)
    take_off, landing = gait_events(contact)
    near = near_events(beta.size, np.r_[take_off, landing].astype(int), radius)

    def stat(mask):
        return {"mean": float(beta[mask].mean()) if mask.any() else None, "n": int(mask.sum())}

    ks, to_mean, to_n = event_aligned_mean(beta, take_off, aligned_radius)
    _, la_mean, la_n = event_aligned_mean(beta, landing, aligned_radius)
    ks_arr = np.asarray(ks)
    peak = lambda m: (int(ks_arr[np.nanargmax(m)]) if np.isfinite(m).any() else None)
    # the hop period: median distance between consecutive landings
    period = float(np.median(np.diff(landing))) if landing.size > 1 else None
    corr = (float(np.corrcoef(beta, contact.astype(float))[0, 1])
            if 0 < contact.sum() < contact.size and beta.std() > 0 else None)
    return {
        "beta_mean": float(beta.mean()), "beta_std": float(beta.std()),
        "beta_min": float(beta.min()), "beta_max": float(beta.max()),
        "stance": stat(contact), "flight": stat(~contact),
        "near_events": stat(near), "away_from_events": stat(~near), "event_radius": int(radius),
        "n_take_offs": int(take_off.size), "n_landings": int(landing.size), "hop_period_steps": period,
        "corr_beta_contact": corr,
        "take_off_aligned": {"offset": ks.tolist(), "beta_mean": to_mean.tolist(), "n": to_n.tolist(),
                             "argmax_offset": peak(to_mean), "argmin_offset": peak(-to_mean)},
        "landing_aligned": {"offset": ks.tolist(), "beta_mean": la_mean.tolist(), "n": la_n.tolist(),
                            "argmax_offset": peak(la_mean), "argmin_offset": peak(-la_mean)},
        "take_off_steps": take_off.tolist(), "landing_steps": landing.tolist(),
    }


def _shade(ax, contact: np.ndarray, summary: dict, w: int) -> None:
    """Stance shaded, take-offs (green dashed) and landings (red dotted) marked, over the first w steps."""
    sw = np.flatnonzero(np.diff(np.r_[0, contact[:w].astype(int), 0]))
    for a, b in zip(sw[::2], sw[1::2]):
        ax.axvspan(a - 0.5, b - 0.5, color="tab:brown", alpha=0.18, lw=0)
    for s in summary["take_off_steps"]:
        if s < w:
            ax.axvline(s - 0.5, color="tab:green", lw=0.8, ls="--")
    for s in summary["landing_steps"]:
        if s < w:
            ax.axvline(s - 0.5, color="tab:red", lw=0.8, ls=":")


def _beta_panel(ax, rec: dict, summary: dict, w: int) -> None:
    """beta against time over the first w steps, the gait shaded, the summary in the title."""
    beta, T = np.asarray(rec["beta"]), len(rec["beta"])
    _shade(ax, np.asarray(rec["contact"], dtype=bool), summary, w)
    ax.plot(np.arange(w), beta[:w], color="k", lw=1.2, label="beta(s_t)")
    ax.set_ylabel("beta")
    ax.set_ylim(-0.02, 1.02)
    st, fl = summary["stance"]["mean"], summary["flight"]["mean"]
    fmt = lambda x: "n/a" if x is None else f"{x:.3f}"          # noqa: E731
    ax.set_title(f"{rec['env_id']}: beta along one deterministic episode (noise {rec['noise']:g}, return "
                 f"{rec['episode_return']:.0f}, {T} steps; first {w} shown). Shaded: foot on the ground; "
                 f"green dashed: take-off, red dotted: landing.\nmean beta stance {fmt(st)}, flight {fmt(fl)}; "
                 f"within +-{summary['event_radius']} steps of an event {fmt(summary['near_events']['mean'])}, "
                 f"elsewhere {fmt(summary['away_from_events']['mean'])}", fontsize=9)


def _aligned_panel(ax, summary: dict) -> None:
    """The event-aligned mean of beta around take-offs and landings, and the episode's mean."""
    for key, col, lab in (("take_off_aligned", "tab:green", "take-off"), ("landing_aligned", "tab:red", "landing")):
        d = summary[key]
        ax.plot(d["offset"], d["beta_mean"], color=col, marker=".", label=f"around {lab} (n={max(d['n'], default=0)})")
    ax.axvline(0, color="gray", lw=0.8)
    ax.axhline(summary["beta_mean"], color="k", lw=0.8, ls="--", label="episode mean")
    ax.set_xlabel("steps relative to the event")
    ax.set_ylabel("mean beta")
    ax.legend(fontsize=8)
    ax.set_title("event-aligned mean of beta", fontsize=9)


def plot(rec: dict, summary: dict, path: str, window: int) -> str:
    """beta_trajectory.png: beta against time (gait shaded), foot and torso heights, V and V^beta over
    the first ``window`` steps (0: all), and the event-aligned means; returns its path."""
    plt = plotting.pyplot()
    T = len(rec["beta"])
    w = min(window, T) if window > 0 else T
    t = np.arange(T)
    fig = plt.figure(figsize=(14, 10))
    gs = fig.add_gridspec(3, 2, height_ratios=[1.3, 1, 1])
    ax_b = fig.add_subplot(gs[0, :])
    ax_h = fig.add_subplot(gs[1, :], sharex=ax_b)
    ax_v = fig.add_subplot(gs[2, 0])
    ax_e = fig.add_subplot(gs[2, 1])
    _beta_panel(ax_b, rec, summary, w)
    _shade(ax_h, np.asarray(rec["contact"], dtype=bool), summary, w)
    ax_h.plot(t[:w], np.asarray(rec["foot_height"])[:w], label="foot height (m)")
    ax_h.plot(t[:w], np.asarray(rec["torso_height"])[:w], label="torso height (m)")
    ax_h.plot(t[:w], np.asarray(rec["torso_angle"])[:w], label="torso angle (rad)", alpha=0.7)
    ax_h.legend(loc="upper right", fontsize=8)
    ax_h.set_xlabel("time step")
    ax_v.plot(t[:w], np.asarray(rec["v"])[:w], label="V(s_t)")
    ax_v.plot(t[:w], np.asarray(rec["vbeta"])[:w], label="V^beta_t")
    ax_v.legend(fontsize=8)
    ax_v.set_xlabel("time step")
    ax_v.set_title("value (normalised-reward units)", fontsize=9)
    _aligned_panel(ax_e, summary)
    fig.tight_layout()
    out = save_figure_atomic(fig, path, dpi=100)
    plt.close(fig)
    return str(out)


def build_parser() -> OneLineParser:
    """The command line (module docstring)."""
    p = OneLineParser(prog="python -m experiments.mujoco_beta", description=__doc__)
    p.add_argument("--run", required=True, help="output folder of an experiments.mujoco --algo rppo run")
    p.add_argument("--out", default=None, help="output folder (default RUN/beta_trajectory)")
    p.add_argument("--seed", type=int, default=0, help="seed of the evaluation episode and its noise (default 0)")
    p.add_argument("--noise", type=float, default=None,
                   help=f"sensor noise sigma in [0, {MAX_NOISE:g}], as in experiments.mujoco (default: the run's)")
    p.add_argument("--window", type=int, default=300, help="steps shown in the time plots (default 300; 0 = all)")
    p.add_argument("--event-radius", type=int, default=3, help="steps around take-off/landing counted as near (default 3)")
    p.add_argument("--aligned-radius", type=int, default=30,
                   help="offsets -R..R of the event-aligned averages of beta (default 30)")
    p.add_argument("--max-steps", type=int, default=1000, help="episode length cap (default 1000)")
    return p


def _valid_noise(noise: float) -> bool:
    """True if a run may have this sensor noise (``runs.check_noise``, experiments.mujoco's check)."""
    try:
        check_noise(noise)
    except ValueError:
        return False
    return True


def main(argv=None) -> int:
    p = build_parser()
    args = p.parse_args(argv)
    if args.seed < 0:
        p.error(f"--seed must be >= 0, got {args.seed}")
    if args.noise is not None and not _valid_noise(args.noise):
        p.error(f"--noise must be a finite sigma in [0, {MAX_NOISE:g}] (as in experiments.mujoco), got {args.noise}")
    for name in ("window", "event_radius", "aligned_radius"):
        if getattr(args, name) < 0:
            p.error(f"--{name.replace('_', '-')} must be >= 0, got {getattr(args, name)}")
    if not 2 <= args.max_steps <= 100_000:
        p.error(f"--max-steps must be in [2, 100000], got {args.max_steps}")
    if args.aligned_radius > args.max_steps or args.event_radius > args.max_steps:
        p.error(f"--aligned-radius and --event-radius must be <= --max-steps ({args.max_steps})")
    out = args.out or os.path.join(args.run, "beta_trajectory")
    check_out_dir(p, out)
    set_blas_threads(1)
    try:
        rec = play_episode(args.run, args.seed, args.noise, args.max_steps)
    except ValueError as e:
        p.error(str(e))
    summary = analyse(rec, args.event_radius, args.aligned_radius)
    os.makedirs(out, exist_ok=True)
    png = plot(rec, summary, os.path.join(out, "beta_trajectory.png"), args.window)
    js = write_json_atomic(os.path.join(out, "beta_trajectory.json"),
                           {**run_header("experiments.mujoco_beta", argv, args.seed),
                            "experiment": "mujoco_beta", "run": os.path.relpath(args.run),
                            "summary": summary, "trajectory": rec,
                            "config": {k: v for k, v in vars(args).items()}})
    fmt = lambda x: "n/a" if x is None else f"{x:.3f}"
    off = lambda x: "n/a" if x is None else f"{x:+d}"
    print(f"{rec['env_id']} return {rec['episode_return']:.1f} over {rec['length']} steps: mean beta "
          f"{summary['beta_mean']:.3f} (std {summary['beta_std']:.3f}); stance {fmt(summary['stance']['mean'])} "
          f"(n={summary['stance']['n']}), flight {fmt(summary['flight']['mean'])} (n={summary['flight']['n']}); "
          f"near take-off/landing {fmt(summary['near_events']['mean'])}, elsewhere "
          f"{fmt(summary['away_from_events']['mean'])}; aligned peak of beta at landing "
          f"{off(summary['landing_aligned']['argmax_offset'])} and take-off {off(summary['take_off_aligned']['argmax_offset'])} "
          f"steps (minimum at landing {off(summary['landing_aligned']['argmin_offset'])}); wrote {js} and {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
