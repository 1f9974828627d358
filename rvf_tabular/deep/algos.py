"""The deep algorithms by name: one table of what each is, how it is configured, trained, restored
and shown. A method is one registration here; nothing below this module knows the names.

Each entry (``Entry``) names the algorithm's config class and the config fields it sets, the
builder of its ``loop.Algorithm``, its critic (PPO-family algorithms) with the critic's keyword
arguments and their defaults, the config options a command line may set for it, and how figures
and tables show it (label, colour, marker). Named settings of its critic (``Variant``, e.g. R-PPO
with separately clipped gradients) are methods of their own in sweeps and reports. The table's order
is the order of methods in tables and figures (a variant right after its algorithm):

  ppo              PPO (``ppo.PPO``) with critic V (``critics.MLPCritic``)
  rppo             PPO with the recurrent value function critic V^beta (``rppo.RecurrentCritic``);
                   variant rppo-separate: beta's gradient clipped on its own
  ppo_large        PPO with an H-H actor and critic, H chosen so the count is nearest R-PPO's
                   (``capacity.large_ppo_config``, from the dims of the run's own env)
  gru_ppo_window   GRU-policy PPO, PPO's buffer, gradient cut after 5 steps (variant "window")
  gru_ppo_episode  GRU-policy PPO, whole trajectories per update (``recurrent_policy``, variant "episode")
  a2c, ra2c        A2C and R-A2C (``a2c.A2C``)

``make_config(algo, **fields)`` builds a config, ``config_from_signature(algo, signature)`` rebuilds
the one a run recorded, ``build(algo, env_id, cfg, seed)`` makes the ``loop.Algorithm`` and
``train`` (the one entry into training) runs it with ``loop.train_loop``; ``restore_agent`` rebuilds
a trained agent from its checkpoint; ``style(method)`` gives a method's label, colour and marker.
``register_critic(name, cls)`` adds a PPO with a critic of your own (``critics.Critic``),
``register_algorithm(Entry(...))`` any algorithm; ``load_plugin(MODULE_OR_FILE)`` imports a module
that registers some (``experiments.mujoco --plugin``). A plugin's classes and builders may be given
as "module:attribute" strings, imported on first use.
"""
from __future__ import annotations

import importlib
import inspect
import os
from dataclasses import dataclass, field
from typing import Callable, Optional, Union

import numpy as np

from ..core.errors import DivergenceError
from ..learners.plugins import PluginError, import_plugin
from .capacity import large_ppo_config
from .a2c import A2C, A2CConfig
from .checkpoint import CheckpointError, CheckpointMismatch, join_arrays, load_checkpoint
from .common import ProtocolError, frozen_normalizer, stderr_log
from .critics import MLPCritic
from .envs import EnvError, EnvFault, make_env
from .loop import train_loop
from .ppo import PPO, PPOConfig, make_agent
from .recurrent_policy import RecurrentPPO, RecurrentPPOConfig
from .resume import RunLocked
from .rppo import RecurrentCritic

__all__ = ["Entry", "Variant", "Style", "OPTIONS", "BUILT_IN", "names", "methods", "entry", "method_settings", "style",
           "register_algorithm", "register_critic", "critic_class", "critic_defaults", "make_config",
           "config_from_signature", "current_signature", "build", "train", "restore_agent", "load_plugin",
           "PluginError"]

OPTIONS = ("adv_norm", "truncation")        # config fields a command line may set (besides steps, noise, observe)
Ref = Union[str, type, Callable]


@dataclass(frozen=True)
class Style:
    """How figures and tables show a method: its label, matplotlib colour and marker (None: the
    figure's own choice)."""
    label: str
    color: Optional[str] = None
    marker: Optional[str] = None


@dataclass(frozen=True)
class Variant:
    """A named setting of an algorithm's critic, a method of its own in sweeps and reports: a run of
    the algorithm whose critic was built with ``settings`` (a subset of its keyword arguments)."""
    name: str
    settings: dict
    style: Style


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
    style            label, colour and marker in figures and tables (default: the name, the
                     figure's colour and marker)
    variants         named settings of its critic (``Variant``)
    """
    name: str
    summary: str
    config: Ref
    builder: Ref
    defaults: dict = field(default_factory=dict)
    critic: Optional[Ref] = None
    options: tuple = OPTIONS
    style: Optional[Style] = None
    variants: tuple = ()


def _load(ref):
    """A plugin's "module:attribute" reference imported (other references as they are)."""
    if isinstance(ref, str):
        module, attr = ref.split(":")
        return getattr(importlib.import_module(module), attr)
    return ref


# --------------------------------------------------------------------------------- the builders
def build_ppo(e: Entry, env_id: str, cfg, seed: int, critic_kwargs: Optional[dict]):
    """``ppo.PPO`` with the entry's critic, named (and recorded) as the entry."""
    return PPO(env_id, cfg, seed, name=e.name, critic_cls=critic_class(e.name), critic_kwargs=critic_kwargs)


def build_ppo_large(e: Entry, env_id: str, cfg, seed: int, critic_kwargs: Optional[dict]):
    """``ppo.PPO`` whose hidden widths are set from the run's env to R-PPO's parameter count."""
    return PPO(env_id, cfg, seed, name=e.name, critic_cls=critic_class(e.name), fit_config=large_ppo_config)


def build_recurrent_ppo(e: Entry, env_id: str, cfg, seed: int, critic_kwargs: Optional[dict]):
    """``recurrent_policy.RecurrentPPO``; the config's variant must be the entry's."""
    want = e.defaults["variant"]
    if getattr(cfg, "variant", want) != want:
        raise ValueError(f"cfg.variant must be {want!r} for algo {e.name!r}, got {cfg.variant!r}")
    return RecurrentPPO(env_id, cfg, seed, name=e.name)


def build_a2c(e: Entry, env_id: str, cfg, seed: int, critic_kwargs: Optional[dict]):
    """``a2c.A2C`` with the critic V."""
    return A2C(env_id, cfg, seed, name=e.name)


def build_ra2c(e: Entry, env_id: str, cfg, seed: int, critic_kwargs: Optional[dict]):
    """``a2c.A2C`` with the recurrent critic V^beta (R-A2C)."""
    return A2C(env_id, cfg, seed, name=e.name, recurrent=True)


# ------------------------------------------------------------------------------------ the table
_TABLE: dict[str, Entry] = {e.name: e for e in (
    Entry("ppo", "PPO (CleanRL's ppo_continuous_action, in NumPy)", PPOConfig, build_ppo, critic=MLPCritic,
          style=Style("PPO", "tab:blue", "o")),
    Entry("rppo", "PPO with the recurrent value function critic V^beta", PPOConfig, build_ppo,
          critic=RecurrentCritic, style=Style("R-PPO", "tab:red", "s"),
          variants=(Variant("rppo-separate", {"clip": "separate"},
                            Style("R-PPO (separate clip)", "tab:orange", "D")),)),
    Entry("ppo_large", "PPO with about R-PPO's parameter count", PPOConfig, build_ppo_large, critic=MLPCritic,
          style=Style("PPO (larger net)", "tab:cyan", "^")),
    Entry("gru_ppo_window", "GRU-policy PPO with a 5-step truncated gradient", RecurrentPPOConfig,
          build_recurrent_ppo, defaults={"variant": "window"},
          style=Style("GRU-policy PPO (5-step BPTT)", "tab:brown", "x")),
    Entry("gru_ppo_episode", "GRU-policy PPO on whole trajectories", RecurrentPPOConfig, build_recurrent_ppo,
          defaults={"variant": "episode"}, style=Style("GRU-policy PPO (whole episodes)", "tab:pink", "+")),
    Entry("a2c", "A2C (16 envs, 5-step returns, RMSprop)", A2CConfig, build_a2c, options=("truncation",),
          style=Style("A2C", "tab:gray", "v")),
    Entry("ra2c", "A2C with the recurrent value function critic V^beta", A2CConfig, build_ra2c,
          options=("truncation",), style=Style("R-A2C", "tab:purple", "P")),
)}
BUILT_IN = tuple(_TABLE)


def names() -> tuple:
    """Every algorithm name, the built-in ones first, then the registered ones in order."""
    return tuple(_TABLE)


def methods() -> tuple:
    """Every method name in the table's order: each algorithm, then its variants."""
    return tuple(m for e in _TABLE.values() for m in (e.name, *(v.name for v in e.variants)))


def entry(algo: str) -> Entry:
    """The table's entry of ``algo`` (ValueError naming the allowed names otherwise)."""
    if algo not in _TABLE:
        raise ValueError(f"algo must be one of {names()}, got {algo!r}")
    return _TABLE[algo]


def method_settings(method: str) -> tuple[str, dict]:
    """(algorithm, critic settings) of a method: an algorithm with none, or a ``Variant``'s
    (ValueError naming the allowed methods otherwise)."""
    for e in _TABLE.values():
        if method == e.name:
            return e.name, {}
        for v in e.variants:
            if method == v.name:
                return e.name, dict(v.settings)
    raise ValueError(f"method must be one of {methods()}, got {method!r}")


def style(method: str) -> Style:
    """How figures and tables show ``method`` (an algorithm or a variant); a method the table does
    not know (e.g. a refinement such as "ppo-128x128") is shown by its name, in the figure's own
    colour and marker."""
    for e in _TABLE.values():
        if method == e.name:
            return e.style or Style(e.name)
        for v in e.variants:
            if method == v.name:
                return v.style
    return Style(method)


def register_algorithm(e: Entry) -> None:
    """Add an algorithm of your own under a new name (ValueError if the name is taken or malformed)."""
    if not isinstance(e, Entry):
        raise TypeError(f"register_algorithm needs an algos.Entry, got {type(e).__name__}")
    if not isinstance(e.name, str) or not e.name.replace("-", "_").isidentifier():
        raise ValueError(f"algo must be a name of letters, digits, '_' or '-', got {e.name!r}")
    if e.name in methods() or any(v.name in methods() for v in e.variants):
        raise ValueError(f"algo {e.name!r} is already registered")
    bad = [o for o in e.options if o not in OPTIONS]
    if bad:
        raise ValueError(f"options of algo {e.name!r} must be among {OPTIONS}, got {bad[0]!r}")
    _TABLE[e.name] = e


def register_critic(algo: str, cls, *, summary: str = "", style: Optional[Style] = None) -> None:
    """Make ``algo`` (a new name) train PPO with critic class ``cls`` (``critics.Critic``): usable with
    ``train``, ``experiments.mujoco --algo NAME`` and the sweep."""
    register_algorithm(Entry(algo, summary or f"PPO with the critic {getattr(cls, '__name__', cls)}", PPOConfig,
                             build_ppo, critic=cls, style=style))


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
    params = list(inspect.signature(_load(e.critic).__init__).parameters.values())
    return {p.name: p.default for p in params[4:]                      # after self, layout, obs_dim, cfg
            if p.default is not inspect.Parameter.empty}


def make_config(algo: str, **fields):
    """``algo``'s config: its config class with the entry's ``defaults``, overridden by ``fields``."""
    e = entry(algo)
    return _load(e.config)(**{**e.defaults, **fields})


# The larger PPO's runs recorded "ppo" as their signature's algorithm before it recorded its own
# name. This is the one place that maps those signatures to this version's, on load (a summary's
# signature read by ``experiments.mujoco_reproduce``; ``config_from_signature``).
RECORDED_AS = {"ppo_large": "ppo"}


def current_signature(algo: str, signature: dict) -> dict:
    """A run signature of ``algo`` as this version records it (``RECORDED_AS``: an earlier larger-PPO
    run's "ppo" becomes "ppo_large"); other signatures unchanged."""
    if isinstance(signature, dict) and algo in RECORDED_AS and signature.get("algo") == RECORDED_AS[algo]:
        return {**signature, "algo": algo}
    return signature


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


def train(algo: str, env_id: str, cfg, seed: int, *, critic_kwargs: Optional[dict] = None, run_dir=None,
          resume: bool = False, checkpoint_every: int = 1, eval_episodes: int = 0,
          log: Optional[Callable[[str], None]] = stderr_log, stop_after: Optional[int] = None) -> dict:
    """Train ``algo`` on ``env_id`` with its config: ``loop.train_loop(build(...))``, the one entry
    into training; returns ``common.training_result``'s dict.

    With ``run_dir`` the run checkpoints into RUN_DIR/checkpoint.npz every ``checkpoint_every`` curve
    rows and at the end, keeps RUN_DIR/curve.csv and episodes.csv current and holds the folder's
    lock; ``resume`` continues from the checkpoint bit for bit (CheckpointMismatch for another
    configuration). ``eval_episodes`` episodes of the deterministic policy follow a finished run.
    ``stop_after`` ends after that many of the loop's updates (rollouts; for A2C, updates of 80 steps),
    as if killed (updates after the last checkpoint are lost).
    """
    try:
        return train_loop(build(algo, env_id, cfg, seed, critic_kwargs), run_dir=run_dir, resume=resume,
                          checkpoint_every=checkpoint_every, eval_episodes=eval_episodes, log=log,
                          stop_after=stop_after)
    except ProtocolError as e:                          # name the algorithm, and the plugin it came from
        raise ProtocolError(f"{_who(algo)}: {e}") from e
    except _NOT_A_PLUGINS_FAULT:
        raise
    except Exception as e:                              # a registered algorithm's own code failed
        if algo in BUILT_IN:
            raise
        raise ProtocolError(f"{_who(algo)}: {_where(algo, e)}") from e


# what training raises on its own account, whatever the algorithm: passed on as it is
_NOT_A_PLUGINS_FAULT = (DivergenceError, EnvFault, EnvError, CheckpointError, CheckpointMismatch, RunLocked)


def _who(algo: str) -> str:
    """"algo NAME", with the plugin that registered it."""
    plugin = _PLUGIN_OF.get(algo)
    return f"algo {algo!r}" + (f" of plugin {plugin!r}" if plugin else "")


def _user_files(algo: str) -> set:
    """The source files of ``algo``'s own code: its plugin's, and those of its config, builder and
    critic outside this library."""
    files = set(filter(None, [_PLUGIN_FILE.get(algo)]))
    e = _TABLE.get(algo)
    for ref in (() if e is None else (e.config, e.builder, e.critic)):
        try:
            path = inspect.getsourcefile(_load(ref)) if ref is not None else None
        except (TypeError, ValueError, ImportError, AttributeError):
            path = None
        if path and not os.path.realpath(path).startswith(_LIBRARY + os.sep):
            files.add(os.path.realpath(path))
    return files


def _where(algo: str, exc: BaseException) -> str:
    """Where in ``algo``'s code ``exc`` was raised, and what: "Class.method raised TYPE: message" for
    the innermost frame of the algorithm's own files (``_user_files``); else the library function it
    failed in, with what that means (the algorithm or its critic gave training what it cannot use)."""
    mine, theirs, tb = _user_files(algo), None, exc.__traceback__
    ours = None
    while tb is not None:
        code = tb.tb_frame.f_code
        path = os.path.realpath(code.co_filename)
        name = getattr(code, "co_qualname", code.co_name)
        if path in mine:
            theirs = name
        elif path.startswith(_LIBRARY + os.sep) and (ours is None or not name.split(".")[-1].startswith("_")):
            ours = name                                # the innermost public function of the library
        tb = tb.tb_next
    msg = " ".join(str(exc).split())
    what = type(exc).__name__ + (f": {msg}" if msg else "")
    if theirs is not None:
        return f"{theirs} raised {what}"
    return (f"training failed in {ours or 'training'} with {what} (the algorithm or its critic gave it what "
            f"it cannot use: see loop.Algorithm and critics.Critic)")


def restore_agent(checkpoint_path: str):
    """(agent, obs_normaliser, meta) rebuilt from a checkpoint of a PPO-family run (``ppo.Agent``), e.g.
    to analyse a trained policy.

    The env id, config, algorithm (hence critic class) and critic arguments come from the
    checkpoint's signature; the normaliser is frozen (update=False). CheckpointError if the file
    cannot be read or is not of a PPO-family run.
    """
    meta, arrays = load_checkpoint(checkpoint_path, required=("params", "obs_mean", "obs_var"))
    try:
        sig = meta["signature"]
        cfg = config_from_signature(sig["algo"], sig)
        critic_cls, critic_kwargs = critic_class(sig["algo"]), sig["critic"]
        env = make_env(sig["env_id"], cfg.observe)
    except (KeyError, TypeError, ValueError) as e:
        raise CheckpointError(f"checkpoint {checkpoint_path} cannot be read ({type(e).__name__}: {e})") from None
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    env.close()
    agent = make_agent(obs_dim, act_dim, cfg, np.random.default_rng(0), critic_cls, **critic_kwargs)
    agent.params.data[...] = arrays["params"]
    agent.critic.load(join_arrays(meta.get("critic_state", {}), arrays, "state_"))
    agent.fused.refresh()
    norm = frozen_normalizer({"mean": arrays["obs_mean"], "var": arrays["obs_var"],
                              "count": meta["runner"]["obs_count"]}, cfg.obs_clip)
    return agent, norm, meta


# ------------------------------------------------------------------------------------ plugins
_PLUGINS: dict[int, tuple] = {}     # id(module) -> the names it registered
_PLUGIN_OF: dict[str, str] = {}     # name -> the plugin that registered it
_PLUGIN_FILE: dict[str, str] = {}   # name -> that plugin's source file
_LIBRARY = os.path.dirname(os.path.dirname(os.path.realpath(__file__)))   # the rvf_tabular package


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
    _PLUGIN_OF.update(dict.fromkeys(added, spec))
    if getattr(module, "__file__", None):
        _PLUGIN_FILE.update(dict.fromkeys(added, os.path.realpath(module.__file__)))
    return added
