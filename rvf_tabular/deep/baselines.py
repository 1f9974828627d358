"""The deep baselines by name: one config builder and one train call for each ``--algo``-style name.

  ppo_large        PPO with an H-H actor and critic, H chosen so the count is nearest R-PPO's
                   (``capacity.matching_ppo_width``), trained by ``ppo.train``
  gru_ppo_episode  recurrent-policy PPO, whole trajectories per update (``recurrent_policy``, variant "episode")
  gru_ppo_window   recurrent-policy PPO, PPO's buffer, gradient cut after 5 steps (variant "window")
  a2c, ra2c        A2C and R-A2C (``a2c``)

``baseline_config(algo, env_id, total_steps=..., noise=..., **overrides)`` builds the config and
``train_baseline(algo, env_id, cfg, seed, run_dir=None, **kwargs)`` calls the algorithm's train
function with the keyword arguments it shares with ``ppo.train`` (log, run_dir, checkpoint_every,
resume, eval_episodes; ``stop_after_iterations`` counts updates for A2C). With ``run_dir`` every
baseline checkpoints to RUN_DIR/checkpoint.npz, keeps RUN_DIR/curve.csv and episodes.csv current and
locks the folder, through the same ``resume.TrainingRun`` as ``ppo.train``.
"""
from __future__ import annotations

__all__ = ["BASELINES", "baseline_config", "train_baseline"]

BASELINES = ("ppo_large", "gru_ppo_episode", "gru_ppo_window", "a2c", "ra2c")


def _check(algo: str) -> None:
    if algo not in BASELINES:
        raise ValueError(f"algo must be one of {BASELINES}, got {algo!r}")


def baseline_config(algo: str, env_id: str, *, total_steps: int, noise: float = 0.0, **overrides):
    """The config of ``algo`` for ``env_id``: PPOConfig / RecurrentPPOConfig / A2CConfig with the
    baseline's defaults, ``total_steps``, ``noise`` and any other field in ``overrides``."""
    _check(algo)
    kw = {"total_steps": int(total_steps), "noise": float(noise), **overrides}
    if algo == "ppo_large":
        from . import capacity
        from .ppo import PPOConfig

        D, A = capacity.env_dims(env_id, kw.get("observe", "all"))
        H = capacity.matching_ppo_width(D, A, capacity.param_count(D, A, "rppo"))
        return PPOConfig(**{"hidden": (H, H), **kw})
    if algo.startswith("gru_ppo_"):
        from .recurrent_policy import RecurrentPPOConfig

        return RecurrentPPOConfig(**{"variant": algo[len("gru_ppo_"):], **kw})
    from .a2c import A2CConfig

    return A2CConfig(**kw)


def train_baseline(algo: str, env_id: str, cfg, seed: int, run_dir=None, **kwargs) -> dict:
    """Train ``algo`` with ``cfg`` (from ``baseline_config``); returns the algorithm's ``ppo.train``-shaped dict."""
    _check(algo)
    if algo == "ppo_large":
        from .ppo import train

        return train(env_id, cfg, seed, algo="ppo", run_dir=run_dir, **kwargs)
    if algo.startswith("gru_ppo_"):
        from .recurrent_policy import train_recurrent_ppo

        if cfg.variant != algo[len("gru_ppo_"):]:
            raise ValueError(f"cfg.variant must be {algo[len('gru_ppo_'):]!r} for algo {algo!r}, got {cfg.variant!r}")
        return train_recurrent_ppo(env_id, cfg, seed, run_dir=run_dir, **kwargs)
    from . import a2c

    if "stop_after_iterations" in kwargs:
        kwargs["stop_after_updates"] = kwargs.pop("stop_after_iterations")
    return (a2c.train_a2c if algo == "a2c" else a2c.train_ra2c)(env_id, cfg, seed, run_dir=run_dir, **kwargs)
