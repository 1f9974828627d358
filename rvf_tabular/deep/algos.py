"""The deep algorithms by name: one table of what each is, and how to configure, rebuild and train it.

Each entry (``Entry``) names the algorithm's config class and the config fields it sets, the
builder of its ``loop.Algorithm``, its critic (PPO-family algorithms) with the critic's keyword
arguments and their defaults, and the config options a command line may set for it:

  ppo              PPO (``ppo.PPO``) with critic V (``critics.MLPCritic``)
  rppo             PPO with the recurrent value function critic V^beta (``rppo.RecurrentCritic``)
  ppo_large        PPO with an H-H actor and critic, H chosen so the count is nearest R-PPO's
                   (``capacity.matching_ppo_width``, from the dims of the run's own env); its
                   checkpoint signature says "ppo"
  gru_ppo_episode  GRU-policy PPO, whole trajectories per update (``recurrent_policy``, variant "episode")
  gru_ppo_window   GRU-policy PPO, PPO's buffer, gradient cut after 5 steps (variant "window")
  a2c, ra2c        A2C and R-A2C (``a2c.A2C``)

``make_config(algo, **fields)`` builds a config, ``config_from_signature(algo, signature)`` rebuilds
the one a run recorded, ``build(algo, env_id, cfg, seed)`` makes the ``loop.Algorithm`` and
``train_algo`` trains it with ``loop.train_loop``. ``register_critic(name, cls)`` adds a PPO with a
critic of your own (``critics.Critic``), ``register_algorithm(Entry(...))`` any algorithm;
``load_plugin(MODULE_OR_FILE)`` imports a module that registers some (``experiments.mujoco
--plugin``). Classes and builders may be given as "module:attribute" strings, imported on first use.
"""
from __future__ import annotations

import importlib
import inspect
from dataclasses import dataclass, field
from typing import Callable, Optional, Union

from ..learners.plugins import PluginError, import_plugin
from .common import stderr_log

__all__ = ["Entry", "OPTIONS", "names", "entry", "register_algorithm", "register_critic", "critic_class",
           "critic_defaults", "make_config", "config_from_signature", "build", "train_algo", "load_plugin", "PluginError"]

OPTIONS = ("adv_norm", "truncation")        # config fields a command line may set (besides steps, noise, observe)
Ref = Union[str, type, Callable]


@dataclass(frozen=True)
class Entry:
    """One algorithm of the table (module docstring).

    name             the ``--algo`` name (letters, digits, '_' or '-')
    summary          one line for a command line's help
    config           the config class (a dataclass with total_steps, noise, observe, ...)
    builder          (entry, env_id, cfg, seed, critic_kwargs) -> a ``loop.Algorithm``
    defaults         config fields the algorithm sets (e.g. the GRU variant)
    critic           the critic class of a PPO-family algorithm, else None; its constructor's keyword
                     arguments and their defaults (``critic_defaults``) are the algorithm's own
                     settings (command-line flags of the same names)
    options          which of ``OPTIONS`` apply
    """
    name: str
    summary: str
    config: Ref
    builder: Ref
    defaults: dict = field(default_factory=dict)
    critic: Optional[Ref] = None
    options: tuple = OPTIONS


def _load(ref):
    """A "module:attribute" string imported (other references as they are)."""
    if isinstance(ref, str):
        module, attr = ref.split(":")
        return getattr(importlib.import_module(module), attr)
    return ref


# --------------------------------------------------------------------------------- the builders
def build_ppo(e: Entry, env_id: str, cfg, seed: int, critic_kwargs: Optional[dict]):
    """``ppo.PPO`` with the entry's critic; the signature records the entry's name."""
    from .ppo import PPO

    return PPO(env_id, cfg, seed, algo=e.name, critic_cls=critic_class(e.name), critic_kwargs=critic_kwargs)


def build_ppo_large(e: Entry, env_id: str, cfg, seed: int, critic_kwargs: Optional[dict]):
    """``ppo.PPO`` whose hidden widths are set from the run's env to R-PPO's parameter count."""
    import dataclasses

    from . import capacity
    from .ppo import PPO

    def matched(cfg, obs_dim: int, act_dim: int):
        H = capacity.matching_ppo_width(obs_dim, act_dim, capacity.param_count(obs_dim, act_dim, "rppo"))
        return dataclasses.replace(cfg, hidden=(H, H))

    return PPO(env_id, cfg, seed, algo="ppo", name=e.name, fit_config=matched)


def build_recurrent_ppo(e: Entry, env_id: str, cfg, seed: int, critic_kwargs: Optional[dict]):
    """``recurrent_policy.RecurrentPPO``; the config's variant must be the entry's."""
    from .recurrent_policy import RecurrentPPO

    want = e.defaults["variant"]
    if getattr(cfg, "variant", want) != want:
        raise ValueError(f"cfg.variant must be {want!r} for algo {e.name!r}, got {cfg.variant!r}")
    return RecurrentPPO(env_id, cfg, seed)


def build_a2c(e: Entry, env_id: str, cfg, seed: int, critic_kwargs: Optional[dict]):
    """``a2c.A2C``, with the recurrent critic V^beta for ra2c."""
    from .a2c import A2C

    return A2C(env_id, cfg, seed, recurrent=e.name == "ra2c")


# ------------------------------------------------------------------------------------ the table
_PPO = "rvf_tabular.deep.ppo:PPOConfig"
_GRU = "rvf_tabular.deep.recurrent_policy:RecurrentPPOConfig"
_A2C = "rvf_tabular.deep.a2c:A2CConfig"
_TABLE: dict[str, Entry] = {e.name: e for e in (
    Entry("ppo", "PPO (CleanRL's ppo_continuous_action, in NumPy)", _PPO, build_ppo,
          critic="rvf_tabular.deep.critics:MLPCritic"),
    Entry("rppo", "PPO with the recurrent value function critic V^beta", _PPO, build_ppo,
          critic="rvf_tabular.deep.rppo:RecurrentCritic"),
    Entry("ppo_large", "PPO with about R-PPO's parameter count", _PPO, build_ppo_large),
    Entry("gru_ppo_episode", "GRU-policy PPO on whole trajectories", _GRU, build_recurrent_ppo,
          defaults={"variant": "episode"}),
    Entry("gru_ppo_window", "GRU-policy PPO with a 5-step truncated gradient", _GRU, build_recurrent_ppo,
          defaults={"variant": "window"}),
    Entry("a2c", "A2C (16 envs, 5-step returns, RMSprop)", _A2C, build_a2c, options=("truncation",)),
    Entry("ra2c", "A2C with the recurrent value function critic V^beta", _A2C, build_a2c,
          options=("truncation",)),
)}
BUILT_IN = tuple(_TABLE)


def names() -> tuple:
    """Every algorithm name, the built-in ones first, then the registered ones in order."""
    return tuple(_TABLE)


def entry(algo: str) -> Entry:
    """The table's entry of ``algo`` (ValueError naming the allowed names otherwise)."""
    if algo not in _TABLE:
        raise ValueError(f"algo must be one of {names()}, got {algo!r}")
    return _TABLE[algo]


def register_algorithm(e: Entry) -> None:
    """Add an algorithm of your own under a new name (ValueError if the name is taken or malformed)."""
    if not isinstance(e, Entry):
        raise TypeError(f"register_algorithm needs an algos.Entry, got {type(e).__name__}")
    if not isinstance(e.name, str) or not e.name.replace("-", "_").isidentifier():
        raise ValueError(f"algo must be a name of letters, digits, '_' or '-', got {e.name!r}")
    if e.name in _TABLE:
        raise ValueError(f"algo {e.name!r} is already registered")
    bad = [o for o in e.options if o not in OPTIONS]
    if bad:
        raise ValueError(f"options of algo {e.name!r} must be among {OPTIONS}, got {bad[0]!r}")
    _TABLE[e.name] = e


def register_critic(algo: str, cls, *, summary: str = "") -> None:
    """Make ``algo`` (a new name) train PPO with critic class ``cls`` (``critics.Critic``): usable with
    ``train_algo``, ``ppo.train(..., algo=NAME)``, ``experiments.mujoco --algo NAME`` and the sweep."""
    register_algorithm(Entry(algo, summary or f"PPO with the critic {getattr(cls, '__name__', cls)}", _PPO,
                             build_ppo, critic=cls))


def critic_class(algo: str):
    """The critic class of the PPO-family algorithm ``algo`` (ValueError otherwise)."""
    e = entry(algo)
    if e.critic is None:
        raise ValueError(f"algo {algo!r} has no critic class of its own (not a PPO-with-critic algorithm)")
    return _load(e.critic)


def critic_defaults(algo: str) -> dict:
    """The keyword arguments of ``algo``'s critic and their defaults (empty without a critic of its own)."""
    e = entry(algo)
    if e.critic is None:
        return {}
    params = list(inspect.signature(_load(e.critic).__init__).parameters.values())[4:]   # after self, layout, obs_dim, cfg
    return {p.name: p.default for p in params if p.default is not inspect.Parameter.empty}


def make_config(algo: str, **fields):
    """``algo``'s config: its config class with the entry's ``defaults``, then ``fields``."""
    e = entry(algo)
    return _load(e.config)(**{**e.defaults, **fields})


def config_from_signature(algo: str, signature: dict):
    """The config a run of ``algo`` recorded in its signature (lists back to tuples).

    ValueError (one line) if the signature does not make a config of this version.
    """
    try:
        kw = {k: tuple(v) if isinstance(v, list) else v for k, v in signature["config"].items()}
        return make_config(algo, **kw)
    except (KeyError, TypeError, AttributeError, ValueError) as e:
        raise ValueError(f"the recorded configuration does not make a config of this version "
                         f"({type(e).__name__}: {e})") from None


def build(algo: str, env_id: str, cfg, seed: int, critic_kwargs: Optional[dict] = None):
    """The ``loop.Algorithm`` of ``algo`` for one run (its env runner built once, here)."""
    e = entry(algo)
    cls = _load(e.config)
    if not isinstance(cfg, cls):
        raise TypeError(f"cfg must be a {cls.__name__} for algo {algo!r}, got {type(cfg).__name__}")
    return _load(e.builder)(e, env_id, cfg, int(seed), critic_kwargs)


def train_algo(algo: str, env_id: str, cfg, seed: int, *, critic_kwargs: Optional[dict] = None, run_dir=None,
               resume: bool = False, checkpoint_every: int = 1, eval_episodes: int = 0,
               log: Optional[Callable[[str], None]] = stderr_log, stop_after_iterations: Optional[int] = None) -> dict:
    """Train ``algo`` with its config: ``loop.train_loop(build(...))``; returns ``common.training_result``.

    ``stop_after_iterations`` counts the loop's updates (rollouts; for A2C, updates of 80 steps).
    """
    from .loop import train_loop

    return train_loop(build(algo, env_id, cfg, seed, critic_kwargs), run_dir=run_dir, resume=resume,
                      checkpoint_every=checkpoint_every, eval_episodes=eval_episodes, log=log,
                      stop_after=stop_after_iterations)


# ------------------------------------------------------------------------------------ plugins
_PLUGINS: dict[int, tuple] = {}     # id(module) -> the names it registered


def load_plugin(spec: str) -> tuple:
    """Import MODULE or FILE.py (``plugins.import_plugin``), which registers algorithms
    (``register_critic`` / ``register_algorithm``).

    Returns the names it registered; loading the same plugin again returns them without importing
    it twice. PluginError (one line) if it fails to import, registers nothing, or a registration
    fails (e.g. a name already taken).
    """
    before = set(_TABLE)
    module, _ = import_plugin(spec)
    if id(module) in _PLUGINS:
        return _PLUGINS[id(module)]
    added = tuple(n for n in _TABLE if n not in before)
    if not added:
        raise PluginError(f"plugin {spec!r} registers no algorithm (call algos.register_critic or "
                          f"algos.register_algorithm in it)")
    _PLUGINS[id(module)] = added
    return added
