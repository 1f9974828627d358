"""Environment helpers for the deep experiments: validated construction and exact state snapshots.

A MuJoCo task's whole simulator state (the ``MjData`` struct, including derived quantities that some
rewards read, e.g. Ant's body positions), the TimeLimit step counter and the env's random generator
are enough to continue an episode bit for bit. ``env_state`` / ``set_env_state`` capture and restore
them, so a resumed training run continues the same episode instead of starting a fresh one. For a
non-MuJoCo env ``env_state`` returns None and a resume starts a fresh episode.

The ``MjData`` struct is serialised with pickle (MuJoCo's own serialisation); a checkpoint is
therefore a trusted file, like a ``torch.save`` file.
"""
from __future__ import annotations

import numbers
import pickle
import warnings
from typing import Optional

import gymnasium as gym
import numpy as np
from gymnasium.wrappers import TimeLimit

from ..learners.plugins import PluginError, import_plugin, is_file_plugin
from .observe import check_observe, select_observation

__all__ = ["make_env", "check_env_id", "env_state", "set_env_state", "is_mujoco_env", "EnvError", "EnvFault",
           "describe", "env_fault", "checked_observation", "checked_step", "checked_reset"]


class EnvError(ValueError):
    """An environment id that cannot be made, or an env that is not continuous control."""


class EnvFault(RuntimeError):
    """An env that failed while a run used it: its ``step`` or ``reset`` raised, or returned what a run
    cannot use (not the tuple gymnasium's API asks for, an observation of another shape than its
    observation space's or not numbers, a reward that is not a number, a non-finite observation or
    reward for a finite action). One line naming the env, the method and what was expected: the
    env's fault, not the command line's."""


def describe(x) -> str:
    """A returned value as a message shows it: None, an array's shape and dtype, a sequence's length,
    or a value's type and (short) repr."""
    if x is None:
        return "None"
    if isinstance(x, np.ndarray):
        return f"an array of shape {x.shape} and dtype {x.dtype}"
    if isinstance(x, (list, tuple)):
        return f"a {type(x).__name__} of length {len(x)}"
    text = repr(x)
    return f"{type(x).__name__} {text if len(text) <= 40 else text[:37] + '...'}"


def env_fault(env_id: str, method: str, exc: BaseException) -> EnvFault:
    """The EnvFault of ``env_id``'s ``method`` raising ``exc`` (its first line)."""
    msg = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    return EnvFault(f"env {env_id!r}: {method} raised {type(exc).__name__}" + (f": {msg}" if msg else ""))


def checked_observation(env_id: str, method: str, obs, shape: tuple) -> np.ndarray:
    """``obs`` as an array of ``shape`` (the observation space's) of real numbers; EnvFault naming the
    env and ``method`` otherwise (a wrong size would otherwise broadcast, or fail deep in the
    normaliser)."""
    arr = obs
    if not isinstance(obs, np.ndarray):
        try:
            arr = None if obs is None else np.asarray(obs)
        except (ValueError, TypeError):                  # ragged, or not array-like
            arr = None
    if arr is None or arr.shape != tuple(shape) or arr.dtype.kind not in "biuf":
        raise EnvFault(f"env {env_id!r}: {method} returned an observation that is {describe(obs)}, expected "
                       f"{shape[0]} real numbers (an array of shape {tuple(shape)}, its observation_space)")
    return arr


def _is_number(x, kinds: str) -> bool:
    """A Python or NumPy scalar (or a 0-d array) of one of the dtype ``kinds``."""
    if isinstance(x, (bool, np.bool_)):
        return "b" in kinds
    if isinstance(x, np.ndarray):
        return x.shape == () and x.dtype.kind in kinds
    return isinstance(x, numbers.Real) and ("b" in kinds and isinstance(x, numbers.Integral) or "f" in kinds)


def checked_step(env_id: str, out, shape: tuple) -> tuple:
    """(observation, reward, terminated, truncated) of what an env's ``step`` returned, checked
    against gymnasium's API (``(observation, reward, terminated, truncated, info)``): the observation
    by ``checked_observation``, the reward a real number, the flags booleans; EnvFault naming the env
    otherwise. The values are returned as they came."""
    if not (isinstance(out, tuple) and len(out) == 5):
        raise EnvFault(f"env {env_id!r}: step returned {describe(out)}, expected a tuple (observation, reward, "
                       f"terminated, truncated, info)")
    obs, r, te, tr, _ = out
    obs = checked_observation(env_id, "step", obs, shape)
    if not _is_number(r, "biuf"):
        raise EnvFault(f"env {env_id!r}: step returned a reward that is {describe(r)}, expected a real number")
    for what, flag in (("terminated", te), ("truncated", tr)):
        if not _is_number(flag, "b"):
            raise EnvFault(f"env {env_id!r}: step returned {what} that is {describe(flag)}, expected a bool")
    return obs, r, te, tr


def checked_reset(env_id: str, out, shape: tuple) -> np.ndarray:
    """The observation of what an env's ``reset`` returned (``(observation, info)``), checked by
    ``checked_observation``; EnvFault naming the env otherwise."""
    if not (isinstance(out, tuple) and len(out) == 2):
        raise EnvFault(f"env {env_id!r}: reset returned {describe(out)}, expected a tuple (observation, info)")
    return checked_observation(env_id, "reset", out[0], shape)


def _import_prefix(env_id: str, module: str) -> None:
    """Import the MODULE or FILE.py of a MODULE:ID / FILE.py:ID env id (``plugins.import_plugin``, as
    ``--plugin``); EnvError (one line) if it cannot be imported."""
    try:
        import_plugin(module)
    except PluginError as e:
        msg, prefix = str(e), f"plugin {module!r}"
        reason = msg[len(prefix):].lstrip(": ") if msg.startswith(prefix) else msg
        raise EnvError(f"env {env_id!r}: module {module!r} cannot be imported ({reason})") from None


def check_env_id(env_id: str) -> None:
    """EnvError (one line) unless ``env_id`` is a registered gymnasium id, or MODULE:ID or FILE.py:ID
    whose module or file imports (the importer of ``--plugin``, ``plugins.import_plugin``) and
    registers ID. Does not build the env (``make_env`` checks its spaces)."""
    if not isinstance(env_id, str) or not env_id:
        raise EnvError(f"env must be a gymnasium environment id such as 'Hopper-v4', got {env_id!r}")
    module, _, name = env_id.rpartition(":")
    if module:
        _import_prefix(env_id, module)
    if name not in gym.registry:
        where = f" ({module} registers no {name})" if module else ""
        raise EnvError(f"env must be a registered gymnasium id such as Hopper-v4, MODULE:ID or FILE.py:ID{where}, "
                       f"got {env_id!r}")


def make_env(env_id: str, observe: str = "all"):
    """gymnasium.make(env_id) with its default wrappers (FILE.py:ID: the file imported, then ID made);
    ValueError (one line) if it cannot be used.

    Requires a Box observation space of rank 1 and a bounded Box action space (continuous control).
    ``observe`` other than "all" wraps the env to observe only its joint positions or velocities
    (``observe.select_observation``).
    """
    if not isinstance(env_id, str) or not env_id:
        raise EnvError(f"env must be a gymnasium environment id such as 'Hopper-v4', got {env_id!r}")
    try:
        check_observe(observe, env_id)
    except ValueError as e:
        raise EnvError(str(e)) from None
    module, _, name = env_id.rpartition(":")
    if module and is_file_plugin(module):             # FILE.py:ID: gymnasium imports modules only
        _import_prefix(env_id, module)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")           # "Hopper-v4 is out of date": v4 is deliberate
            # without gymnasium's passive checker: the runner checks every observation's shape itself
            # and stops on a wrong one (the checker only warns, then the normaliser fails); the
            # checker passes every value through unchanged, so the numbers are the same
            env = gym.make(name if module and is_file_plugin(module) else env_id, disable_env_checker=True)
    except Exception as e:                           # NameNotFound, VersionNotFound, missing mujoco...
        msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise EnvError(f"env must be a registered gymnasium environment id, got {env_id!r} ({msg})") from None
    obs_sp, act_sp = env.observation_space, env.action_space
    if not (isinstance(obs_sp, gym.spaces.Box) and len(obs_sp.shape) == 1):
        env.close()
        raise EnvError(f"env must have a 1-D Box observation space, got {env_id!r} with {obs_sp}")
    if not (isinstance(act_sp, gym.spaces.Box) and len(act_sp.shape) == 1
            and np.all(np.isfinite(act_sp.low)) and np.all(np.isfinite(act_sp.high))):
        env.close()
        raise EnvError(f"env must have a bounded 1-D Box action space (continuous control), "
                         f"got {env_id!r} with {act_sp}")
    try:
        return select_observation(env, env_id, observe)
    except ValueError as e:
        env.close()
        raise EnvError(str(e)) from None


def is_mujoco_env(env) -> bool:
    """True if ``env`` is a MuJoCo task (its unwrapped env has a model and an ``MjData``)."""
    u = env.unwrapped
    return hasattr(u, "model") and hasattr(u, "data") and type(u.data).__name__ == "MjData"


def _time_limit(env):
    """The env's TimeLimit wrapper, or None."""
    e = env
    while True:
        if isinstance(e, TimeLimit):
            return e
        if not hasattr(e, "env"):
            return None
        e = e.env


def env_state(env) -> Optional[tuple[dict, np.ndarray]]:
    """Snapshot (meta, blob) of a MuJoCo env mid-episode, or None if the env is not MuJoCo."""
    if not is_mujoco_env(env):
        return None
    u = env.unwrapped
    tl = _time_limit(env)
    meta = {"elapsed_steps": None if tl is None else tl._elapsed_steps,
            "np_random": u.np_random.bit_generator.state}
    blob = np.frombuffer(pickle.dumps(u.data, protocol=pickle.HIGHEST_PROTOCOL), dtype=np.uint8)
    return meta, blob


def set_env_state(env, meta: dict, blob: np.ndarray) -> None:
    """Restore a snapshot from ``env_state`` into an env of the same id (after one reset)."""
    import mujoco      # lazily: an optional package, slow to import, needed only for a MuJoCo env

    u = env.unwrapped
    data = pickle.loads(np.asarray(blob, dtype=np.uint8).tobytes())
    mujoco.mj_copyData(u.data, u.model, data)
    tl = _time_limit(env)
    if tl is not None:
        tl._elapsed_steps = meta["elapsed_steps"]
    u.np_random.bit_generator.state = meta["np_random"]
