"""PPO, R-PPO and the deep baselines on a gymnasium MuJoCo task (or any continuous-control task),
with sensor noise, resume and fault handling.

    python -m experiments.mujoco --env Hopper-v4 --algo ppo --steps 1000000 --seed 0 \\
        [--out DIR] [--resume | --restart] [--eval-episodes K] [--noise SIGMA] [--checkpoint-every ITERS]
        [--observe all|positions|velocities] [--plugin MODULE_OR_FILE ...]

``--algo`` names an algorithm of the table ``rvf_tabular.deep.algos``; ``--plugin`` imports a module
or .py file first, which may register more (``algos.register_critic``). ``--env MODULE:ID`` or
``--env FILE.py:ID`` imports MODULE or FILE.py first (the importer of ``--plugin``), which registers
the gymnasium task ID.

Bad arguments are one line and exit status 2, before anything runs. A run that fails on its way is
one line and exit status 1: an env whose step or reset raises or returns what gymnasium's API does
not (another observation shape than its space's, None, a reward that is not a number, non-finite
numbers for a finite action), a plugin's algorithm or critic that raises or returns what training
cannot use (another shape or type, None, non-finite numbers from finite inputs), each named with the
method and what was expected; or a divergence. ``--debug`` shows the traceback before that line.

``--observe positions`` hides the joint velocities from the agent (the partially observable "-P"
tasks), ``--observe velocities`` shows only them (indices per task: ``rvf_tabular.deep.observe``);
sensor noise, if any, is added to what is observed.

Writes into DIR (default runs/mujoco/ENV_ALGO[_OBSERVE]_noiseSIGMA_seedS; OBSERVE only when not all):
  checkpoint.npz     full training state, rewritten atomically every --checkpoint-every iterations
  curve.csv          one row per iteration (steps, steps/s, recent return, losses, KL, clip fraction, ...)
  episodes.csv       every finished training episode (step, raw return, length)
  results.json       config, versions, curve, episodes, deterministic evaluation, summary numbers
  learning_curve.png episodic return and the update diagnostics against environment steps
Progress goes to stderr, one line per iteration with elapsed time and ETA. ``--resume`` continues a
killed run from its last checkpoint (at most one iteration lost with the default --checkpoint-every
1); MuJoCo tasks continue the very same episode (the simulator state is in the checkpoint), other
envs start a fresh one. ``--restart`` starts over: an intact checkpoint is replaced, a damaged
(unreadable) one is kept as checkpoint.npz.damaged (replacing an earlier damaged copy). A run folder
is locked (DIR/.lock) while a process trains it; the lock file goes when the run ends.

The defaults are the RVF authors' PPO setup (advantages normalised per rollout, time limits cut
the GAE recursion, one joint gradient clip); ``--adv-norm minibatch --truncation terminate`` gives
CleanRL's ppo_continuous_action exactly.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

from rvf_tabular.core.errors import DivergenceError
from rvf_tabular.deep import algos
from rvf_tabular.deep.blas import set_blas_threads
from rvf_tabular.deep.checkpoint import CheckpointError, CheckpointMismatch
from rvf_tabular.deep.common import ProtocolError, SettingError
from rvf_tabular.deep.envs import EnvError, EnvFault, check_env_id
from rvf_tabular.deep.losses import TRUNCATIONS
from rvf_tabular.deep.observe import OBSERVATIONS
from rvf_tabular.deep.optim import SCHEDULES
from rvf_tabular.deep.ppo import ADV_NORMS, MAX_TOTAL_STEPS
from rvf_tabular.deep.resume import RunLocked, set_aside_if_damaged
from rvf_tabular.deep.rppo import CLIPS, MAX_BACKPROP_STEPS
from rvf_tabular.deep.runs import check_settings, default_out, run_experiment
from rvf_tabular.toolkit.cli import OneLineParser, add_debug_argument, load_plugins, report_failure

ROLLOUT = 2048
MAX_STEPS = MAX_TOTAL_STEPS
CRITIC_FLAGS = ("backprop_steps", "beta_lr", "clip", "beta_max_grad_norm", "beta_lr_schedule")   # R-PPO's


# ------------------------------------------------------------------------------------ the CLI
def build_parser() -> OneLineParser:
    """The command line (module docstring): the run's arguments, then R-PPO's (``_add_rppo_arguments``)."""
    p = OneLineParser(
        prog="python -m experiments.mujoco",
        description="Train PPO (CleanRL's ppo_continuous_action, in NumPy), R-PPO or a baseline on a "
                    "continuous-control gymnasium task.")
    p.add_argument("--env", default="Hopper-v4",
                   help="gymnasium id of a continuous-action task, e.g. a MuJoCo task (v4 or v5), "
                        "Pendulum-v1, or MODULE:ID / FILE.py:ID for a task your own module or file "
                        "registers (imported first, as --plugin; default Hopper-v4)")
    p.add_argument("--algo", default="ppo", metavar="ALGO",
                   help="; ".join(f"{e.name}: {e.summary}" for e in map(algos.entry, algos.BUILT_IN))
                        + "; or a name a --plugin registers (default ppo)")
    p.add_argument("--plugin", action="append", default=[], metavar="MODULE_OR_FILE",
                   help="import this module (or FILE.py) first; it registers algorithms with "
                        "rvf_tabular.deep.algos.register_critic / register_algorithm (repeatable)")
    p.add_argument("--steps", type=int, default=1_000_000,
                   help=f"environment steps, rounded up to whole {ROLLOUT}-step rollouts (default 1000000)")
    p.add_argument("--seed", type=int, default=0, help="one integer seed for everything (default 0)")
    p.add_argument("--out", default=None, help="output folder (default runs/mujoco/ENV_ALGO_noiseS_seedN)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--resume", action="store_true", help="continue from DIR/checkpoint.npz if it exists")
    g.add_argument("--restart", action="store_true",
                   help="start over even if DIR holds a checkpoint: an intact one is replaced, a damaged "
                        "(unreadable) one is kept as checkpoint.npz.damaged (only the latest)")
    p.add_argument("--eval-episodes", type=int, default=10,
                   help="episodes of the deterministic policy after training (default 10; 0 = none)")
    p.add_argument("--noise", type=float, default=0.0,
                   help="sensor noise sigma added to the normalised observation (default 0; paper: 0.1)")
    p.add_argument("--observe", choices=OBSERVATIONS, default="all",
                   help="what the agent observes: all (default), positions (joint velocities hidden: "
                        "the partially observable task), or velocities only; composes with --noise")
    p.add_argument("--checkpoint-every", type=int, default=1, metavar="ITERS",
                   help=f"checkpoint every ITERS iterations of {ROLLOUT} steps (default 1)")
    p.add_argument("--adv-norm", choices=ADV_NORMS, default=None,
                   help="advantage normalisation: once over the rollout (default, the RVF authors' code) "
                        "or per minibatch (CleanRL); PPO-family algorithms only")
    p.add_argument("--truncation", choices=TRUNCATIONS, default=None,
                   help="time-limit truncation in GAE: cut the recursion, advantage 0 (default, the "
                        "authors'), bootstrap from V(final obs), or treat as termination (CleanRL)")
    add_debug_argument(p)
    _add_rppo_arguments(p)
    return p


def _add_rppo_arguments(p: OneLineParser) -> None:
    """R-PPO's critic settings (``rppo.RecurrentCritic``'s keyword arguments; None: its default)."""
    r = p.add_argument_group("R-PPO (only with --algo rppo)")
    r.add_argument("--backprop-steps", type=int, default=None, metavar="N",
                   help=f"truncation window N of the V^beta recursion in the update (default 5; "
                        f"<= {MAX_BACKPROP_STEPS})")
    r.add_argument("--beta-lr", type=float, default=None,
                   help="Adam learning rate of beta's parameter group (default 3e-4)")
    r.add_argument("--clip", choices=CLIPS, default=None,
                   help="gradient-norm clip: one joint clip over actor + V + beta (default, the "
                        "authors'), or actor + V and beta clipped separately")
    r.add_argument("--beta-max-grad-norm", type=float, default=None,
                   help="beta's own gradient-norm clip (only with --clip separate; default 0.5)")
    r.add_argument("--beta-lr-schedule", choices=SCHEDULES, default=None,
                   help="what the lr decay does to beta's rate: follow the main schedule (default, the "
                        "authors'), decay beta-lr itself (own), or keep it constant")


def check_args(p: OneLineParser, args) -> None:
    """Every check of the command line, once, before any computation (p.error exits 2 with one line)."""
    load_plugins(p, args.plugin, algos.load_plugin)
    if args.algo not in algos.names():
        p.error(f"--algo must be one of {', '.join(algos.names())} (or a name a --plugin registers), "
                f"got {args.algo!r}")
    try:
        check_env_id(args.env)
    except EnvError as e:
        p.error(f"--{e}")
    if not 0 <= args.eval_episodes <= 10_000:
        p.error(f"--eval-episodes must be in [0, 10000], got {args.eval_episodes}")
    if args.checkpoint_every < 1:
        p.error(f"--checkpoint-every must be >= 1, got {args.checkpoint_every}")
    _check_options(p, args)
    try:                                # the run's settings: the one check, which mujoco_reproduce makes too
        check_settings(args.algo, args.env, args.seed, args.noise, args.observe, args.steps, critic_kwargs(args))
    except SettingError as e:
        p.error(e.flag())
    _check_out(p, args)


def _check_options(p: OneLineParser, args) -> None:
    """The config options and critic flags apply to the algorithm; the critic flags not given take the
    critic's defaults (their ranges are ``runs.check_settings``'s to check)."""
    options = algos.entry(args.algo).options
    for k in algos.OPTIONS:
        if getattr(args, k) is not None and k not in options:
            p.error(f"--{k.replace('_', '-')} does not apply to --algo {args.algo}"
                    + (" (A2C does not normalise advantages)" if k == "adv_norm" else ""))
    defaults = algos.critic_defaults(args.algo)
    given = [k for k in CRITIC_FLAGS if getattr(args, k) is not None and k not in defaults]
    if given:
        users = [n for n in algos.names() if given[0] in algos.critic_defaults(n)]
        p.error(f"--{given[0].replace('_', '-')} applies only to --algo {' / '.join(users)}")
    if args.beta_max_grad_norm is not None and args.clip != "separate":
        p.error("--beta-max-grad-norm applies only with --clip separate")
    for k in CRITIC_FLAGS:
        if getattr(args, k) is None and k in defaults:
            setattr(args, k, defaults[k])


def _check_out(p: OneLineParser, args) -> None:
    """--out (default ``runs.default_out``) is a writable folder, holding a checkpoint only with
    --resume or --restart."""
    args.out = args.out or default_out(args.env, args.algo, args.noise, args.seed, args.observe)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        p.error(f"--out {args.out} exists and is not a folder")
    probe = out if out.exists() else next((q for q in out.parents if q.exists()), Path("."))
    if not os.access(probe, os.W_OK | os.X_OK):
        p.error(f"--out {args.out} cannot be written (no write permission on {probe})")
    if (out / "checkpoint.npz").exists() and not (args.resume or args.restart):
        p.error(f"--out {args.out} already holds a checkpoint; pass --resume to continue it, --restart "
                f"to start over, or choose another --out")


def make_config(args):
    """The algorithm's config from the command line (``algos.make_config``)."""
    kw = {"total_steps": args.steps, "noise": args.noise}
    if args.observe != "all":
        kw["observe"] = args.observe
    for k in algos.OPTIONS:
        if getattr(args, k) is not None:
            kw[k] = getattr(args, k)
    return algos.make_config(args.algo, **kw)


def critic_kwargs(args) -> dict:
    """The critic's settings from the command line (the flags ``algos.critic_defaults`` names)."""
    return {k: getattr(args, k) for k in CRITIC_FLAGS if k in algos.critic_defaults(args.algo)}


def main(argv=None) -> int:
    p = build_parser()
    args = p.parse_args(argv)
    check_args(p, args)
    cfg = make_config(args)
    if cfg.steps_trained != args.steps:
        print(f"note: --steps {args.steps} is not a whole number of rollouts; "
              f"training {cfg.steps_trained} steps", file=sys.stderr)
    ckpt = Path(args.out) / "checkpoint.npz"
    damaged = set_aside_if_damaged(ckpt) if args.restart else None
    if damaged is not None:
        print(f"note: --restart: the damaged checkpoint is kept as {damaged}", file=sys.stderr)
    elif args.restart and ckpt.exists():
        print("note: --restart: the run starts over and replaces the existing checkpoint", file=sys.stderr)
    set_blas_threads(1)      # small matrices: a BLAS thread pool only slows them down (see blas.py)
    try:
        res = run_experiment(args.env, args.algo, cfg, args.seed, args.out, critic_kwargs=critic_kwargs(args),
                             resume=args.resume, eval_episodes=args.eval_episodes,
                             checkpoint_every=args.checkpoint_every, argv=argv)
    except CheckpointError as e:
        p.error(f"{e}; rerun with --restart to start the run over (the file is kept aside)")
    except (DivergenceError, EnvFault, ProtocolError) as e:    # the run failed: the env's, a plugin's, or diverged
        return report_failure(e, args.debug)
    except (CheckpointMismatch, RunLocked, EnvError) as e:
        p.error(str(e))
    s = res["summary"]
    fmt = lambda x: "n/a" if x is None else f"{x:.1f}"
    print(f"{args.algo} {args.env} seed {args.seed}: return(last10) {fmt(s['return_last10'])}, "
          f"eval {fmt(s['eval_mean'])} +- {fmt(s['eval_std'])}; wrote "
          f"{os.path.join(res['out'], 'results.json')} and {res['png']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
