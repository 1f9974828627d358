"""The learner registry: one table of every policy-evaluation method, and the drivers that run them.

Each method is a ``Learner``: its one name (API, command lines, ``results.json`` keys, table rows),
a plain-text label (figures, logs), its hyper-parameters with defaults, how it predicts (from a value
table, or along state paths), its search grid, the per-state parameters a task supplies, and its
drivers. ``evaluate``, ``linear.policy_eval`` and every experiment look methods up here only.

Built in:

    name                   label                               predicts  drivers
    td0                    TD(0)                               values    episodes, steps
    td_lambda              TD(lambda)                          values    episodes, steps
    true_online_td_lambda  true online TD(lambda)              values    episodes, steps
    lambda_return          lambda-return                       values    episodes
    rtd                    RTD                                 paths     episodes, steps (online view)
    ortd                   O-RTD                               paths     episodes, steps (online view)
    gru                    GRU                                 paths     episodes, streams
    ptd                    PTD                                 values    steps
    etd                    ETD(lambda)                         values    steps
    td_lambda_sd           TD(lambda), state-dependent lambda  values    steps
    lstd_lambda            LSTD(lambda)                        values    steps

Variants are hyper-parameters, never names: RTD's ``bootstrap`` (``"vbeta"`` or ``"v"``), ``lam``
(RTD(0) at 0) and ``view``; ETD's ``interest`` (on a task, ``"variable"`` or ``"fixed"``: the task's
``interest_variable`` / ``interest_fixed``). A method *spec* ``name:key=value:key=value`` (e.g.
``etd:interest=fixed``, ``rtd:lam=0.9``) names a method with some hyper-parameters fixed
(``parse_method``); ``ALIASES`` maps the names of earlier versions onto specs.

The learner protocol (what ``register_learner`` asks of your own method; give at least one driver):

* **step driver** (preferred) ``stream(hyper, B, gamma) -> (init, step)``: ``hyper`` holds the
  learner's hyper-parameters, step sizes as checked ``(B,)`` arrays and per-state parameters
  (``per_state``) as ``(B, n_states + 1)`` tables; ``init(theta0 (B, F), omega0 (B, F)) -> carry`` and
  ``step(carry, x, r, discount, x_next, start, active) -> carry`` for one transition of every row
  (``(B, F)`` features, ``(B,)`` rewards / discounts / episode-start / active flags). A step that
  declares the keywords ``s`` / ``s_next`` / ``end`` / ``t`` also gets the state indices of ``s_t``
  and ``s_{t+1}``, the flag of a transition that ends an episode, and the transition's index; a
  factory that declares ``states`` / ``starts`` / ``valid`` gets the rows' ``(B, T)`` arrays of them,
  to compute once what depends on them only (ETD's emphasis). ``carry`` has a ``theta``
  attribute (and ``omega`` if the learner has emphasis weights); the driver reads them at checkpoints
  and may overwrite rows of them in place (frozen diverged rows); a ``record`` dict attribute of
  ``(B,)`` arrays is kept per step in ``extras``. ``run_stream`` is the one driver of every step learner.
* **episodes driver** ``fn(episodes, phi, w0, *, on_divergence, **hyper) -> LearnerOutput``, for
  learners that need whole episodes (a fast index path, backpropagation through an episode):
  ``episodes`` an ``Episodes`` batch, ``phi`` the ``(n_states + 1, F)`` feature table (zero last row),
  ``w0`` the initial weights, ``hyper`` scalars or ``(B,)`` arrays. Return ``LearnerOutput(weights
  (B, E + 1, F), diverged_at (B,), extras)``. If ``fn`` declares ``gamma`` / ``mdp``, they are passed.
* **streams driver** ``stream_fn(stream, *, on_divergence, **hyper) -> LearnerOutput``: a whole
  ``TransitionStream`` with per-visit features at once (the GRU on noisy observations).
* **predictions**: ``predicts="values"``: the estimate of state ``s`` is ``weights @ phi[s]``.
  ``predicts="paths"``: the estimate depends on the path to ``s`` (RTD's V^beta, a recurrent network);
  ``fn`` then takes ``probe=`` (``sampling.Paths``) and returns ``extras["probe_predictions"]``.
* **search**: the grid an experiment tunes the learner on (``{name: values}``); default a grid over
  its step size ``alpha`` (``search_grid``).

Divergence: every driver applies the one rule of ``rvf_tabular.core.errors`` (non-finite, or beyond the
bound in effect) with the one default policy ``errors.DEFAULT_POLICY``.

Example::

    from rvf_tabular.learners import Learner, register_learner
    register_learner(Learner("mc", "every-visit MC", stream=mc_steps, defaults={"alpha": 0.1},
                             stream_hyper=("alpha",)))
    evaluate(mdp, "mc", episodes=50)            # and --plugin FILE --methods mc in the experiments
"""
from __future__ import annotations

import inspect
import sys
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from . import gru as _gru
from . import peers as _peers
from . import rtd as _rtd
from . import td as _td
from .plugins import PluginError, import_plugin
from ..core.errors import DEFAULT_POLICY, DivergenceError, DivergenceMonitor, check_policy
from ..core.rvf import BOOTSTRAPS, sigmoid
from ..processes.sampling import Episodes, TransitionStream
from .td import LearnerOutput, check_rate, dot

__all__ = ["Learner", "LearnerOutput", "LEARNERS", "ALIASES", "register_learner", "get_learner", "learner_names",
           "run_episodes", "run_stream", "run_stacked", "PREDICTS", "DEFAULT_GRID", "search_grid", "parse_method", "method_key",
           "method_label", "load_plugin", "PluginError", "resolve_alias"]

PREDICTS = ("values", "paths")
#: the search grid of a learner that declares none: its step size
DEFAULT_GRID = {"alpha": (0.01, 0.03, 0.1, 0.3, 1.0)}
_RATE_UPPER = {"lam": 1.0}   # upper bounds of per-row rates (alpha, alpha_beta: >= 0)


def _params_of(fn) -> tuple[set, bool]:
    params = inspect.signature(fn).parameters
    names = {k for k, p in params.items() if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)}
    return names, any(p.kind is p.VAR_KEYWORD for p in params.values())


@dataclass(frozen=True)
class Learner:
    """One policy-evaluation method (module docstring: the protocol).

    Attributes:
        name: the one name of the method (no spaces, commas, slashes or colons).
        label: plain-text label for tables, figures and logs (a non-empty string).
        fn: the episodes driver, or None.
        defaults: hyper-parameter name -> default value (every hyper-parameter the drivers take).
        predicts: ``"values"`` or ``"paths"``.
        stream: the step-driver factory, or None.
        stream_hyper: the step sizes the step driver needs per row (a tuple of names; required
            when the step driver is called directly, filled from ``defaults`` by ``evaluate``).
        description: one line on the method and its target.
        per_state: hyper-parameters that may be per-state arrays (read at ``s_t`` of each step).
        task_params: on a task (``ptd_tasks.NoisyTask``), hyper-parameter -> the name of the task's
            parameter used unless one is given (PTD's ``beta``: the task's ``beta``).
        search: the grid experiments tune on (``{name: values}``), None for ``DEFAULT_GRID``.
        stream_fn: the streams driver, or None.
        trace: for a linear-trace learner (``td.trace_td_step``), its trace rule
            (``peers.ptd_trace``): rows of such learners can share one batch (``run_stacked``).
    """

    name: str
    label: str
    fn: Callable | None = None
    defaults: dict = field(default_factory=dict)
    predicts: str = "values"
    stream: Callable | None = None
    stream_hyper: tuple = ()
    description: str = ""
    per_state: tuple = ()
    task_params: dict = field(default_factory=dict)
    search: dict | None = None
    stream_fn: Callable | None = None
    trace: Callable | None = None

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name or any(c in self.name for c in " ,/:=") \
                or not self.name.isprintable():
            raise ValueError(f"name must be a non-empty string without spaces, commas, slashes, colons or '=', "
                             f"got {self.name!r}")
        if not isinstance(self.label, str) or not self.label.strip():
            raise ValueError(f"label must be a non-empty string, got {self.label!r}")
        for key in ("fn", "stream", "stream_fn", "trace"):
            v = getattr(self, key)
            if v is not None and not callable(v):
                raise TypeError(f"{key} must be callable or None, got {type(v).__name__}")
        if self.fn is None and self.stream is None and self.stream_fn is None:
            raise ValueError(f"learner {self.name!r} needs a driver: fn (episodes), stream (steps) or stream_fn")
        if self.predicts not in PREDICTS:
            raise ValueError(f"predicts must be one of {list(PREDICTS)}, got {self.predicts!r}")
        if not isinstance(self.defaults, dict) or not all(isinstance(k, str) for k in self.defaults):
            raise TypeError(f"defaults must be a dict of hyper-parameter name -> value, got {self.defaults!r:.80}")
        for key in ("stream_hyper", "per_state"):
            v = getattr(self, key)
            if not isinstance(v, (tuple, list)) or not all(isinstance(k, str) for k in v):
                raise TypeError(f"{key} must be a tuple of hyper-parameter names, got {v!r}")
            object.__setattr__(self, key, tuple(v))
        if not isinstance(self.task_params, dict):
            raise TypeError(f"task_params must be a dict, got {self.task_params!r:.80}")
        if self.search is not None and (not isinstance(self.search, dict) or not all(
                isinstance(k, str) and isinstance(v, (tuple, list)) and len(v) > 0 for k, v in self.search.items())):
            raise TypeError(f"search must be None or a dict of name -> non-empty tuple of values, got {self.search!r:.80}")
        if self.fn is not None:
            names, var_kw = _params_of(self.fn)
            if "on_divergence" not in names and not var_kw:
                raise TypeError(f"fn of learner {self.name!r} must take on_divergence= (the divergence policy)")
            missing = sorted(k for k in self.defaults if k not in names) if not var_kw else []
            if missing:
                raise ValueError(f"defaults name {missing}, which fn of learner {self.name!r} does not take")
        if self.stream is not None or self.stream_fn is not None:
            undeclared = sorted((set(self.stream_hyper) | set(self.per_state)) - set(self.defaults))
            if self.fn is None and undeclared:
                raise ValueError(f"stream_hyper / per_state name {undeclared}, which are not in defaults")

    @property
    def takes(self) -> set:
        """Keyword arguments the episodes driver accepts (``None`` entry when it takes ``**kwargs``)."""
        if self.fn is None:
            return set(self.defaults)
        names, var_kw = _params_of(self.fn)
        return names | ({None} if var_kw else set())

    @property
    def grid(self) -> dict:
        """The search grid (``search``, or ``DEFAULT_GRID`` over ``alpha`` if the learner takes it)."""
        return search_grid(self)


LEARNERS: dict[str, Learner] = {}
_BUILTIN: set = set()


def register_learner(learner: Learner, *, replace: bool = False) -> Learner:
    """Add ``learner`` to the registry (``replace=True`` to overwrite a name already taken)."""
    if not isinstance(learner, Learner):
        raise TypeError(f"learner must be a Learner, got {type(learner).__name__}")
    if not isinstance(replace, bool):
        raise TypeError(f"replace must be True or False, got {replace!r}")
    if learner.name in LEARNERS and not replace:
        raise ValueError(f"a learner named {learner.name!r} is already registered; pass replace=True")
    if learner.name in ALIASES:
        raise ValueError(f"{learner.name!r} is an earlier name of {ALIASES[learner.name][0]!r}; choose another name")
    LEARNERS[learner.name] = learner
    return learner


def get_learner(name: str) -> Learner:
    """The registered learner ``name``; ``ValueError`` listing the names otherwise."""
    if name not in LEARNERS:
        raise ValueError(f"method must be one of {sorted(LEARNERS)}, got {name!r}")
    return LEARNERS[name]


def learner_names(driver: str | None = None) -> list[str]:
    """Registered names in registration order; ``driver="stream"`` keeps those with a step driver,
    ``"episodes"`` those that run on a ``TabularMDP`` (all), ``"task"`` those that run on streams
    of per-visit features (a step or a streams driver)."""
    if driver not in (None, "episodes", "stream", "task"):
        raise ValueError(f"driver must be None, 'episodes', 'stream' or 'task', got {driver!r}")
    if driver == "stream":
        return [k for k, v in LEARNERS.items() if v.stream is not None]
    if driver == "task":
        return [k for k, v in LEARNERS.items() if v.stream is not None or v.stream_fn is not None]
    return list(LEARNERS)


def search_grid(learner: Learner) -> dict:
    """``learner.search``, or ``DEFAULT_GRID`` when it takes ``alpha`` (else an empty grid)."""
    if learner.search is not None:
        return dict(learner.search)
    return dict(DEFAULT_GRID) if "alpha" in learner.defaults else {}


# ---- method specs and earlier names -------------------------------------------------------------------
#: earlier names -> (spec they now stand for, what it means); ``resolve_alias`` says so once
ALIASES = {
    "etd_variable": ("etd:interest=variable", "ETD(lambda) with the task's variable interest"),
    "etd_fixed": ("etd:interest=fixed", "ETD(lambda) with the task's fixed interest"),
    "rtd_typed": ("rtd:beta_features=observation_type", "RTD with beta learned on the observation type "
                  "(searched at lam 0, RTD(0), like rtd)"),
    "true_online": ("true_online_td_lambda", "true online TD(lambda)"),
    "lstd": ("lstd_lambda", "LSTD(lambda)"),
}
_SAID: set = set()


def resolve_alias(text: str, *, context: str = "", note=None) -> str:
    """``text`` or, for an earlier name, the spec it now stands for, saying so once per name on
    stderr (or through ``note(message)``). ``context="tasks"``: the PTD comparison's ``td_lambda``
    (state-dependent lambda) is now ``td_lambda_sd``; ``td_lambda`` is TD(lambda) with one lambda."""
    new, meaning = ALIASES.get(text, (None, None))
    if new is None and context == "tasks" and text == "td_lambda":
        new, meaning = text, ("TD(lambda) with one constant lambda (the PTD paper's TD(lambda) with a "
                              "state-dependent lambda is td_lambda_sd)")
    if new is None:
        return text
    if text not in _SAID:
        _SAID.add(text)
        msg = f"note: {text!r} now means {new!r}: {meaning}"
        (note or (lambda m: print(m, file=sys.stderr)))(msg)
    return new


def _value(text: str):
    """A spec value: an int, a float, None/True/False, or the string itself."""
    low = text.lower()
    if low in ("none", "true", "false"):
        return {"none": None, "true": True, "false": False}[low]
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def parse_method(text: str) -> tuple[str, dict]:
    """``"name"`` or ``"name:key=value:key=value"`` -> ``(name, {key: value})``; the name must be
    registered and every key one of its hyper-parameters, given once (``ValueError`` naming what is
    allowed)."""
    if not isinstance(text, str) or not text:
        raise ValueError(f"method must be a non-empty string, got {text!r}")
    name, *parts = text.split(":")
    learner = get_learner(name)
    fixed = {}
    for part in parts:
        key, eq, val = part.partition("=")
        if not eq or not key:
            raise ValueError(f"method {text!r}: each setting must be key=value, got {part!r}")
        if key not in learner.defaults:
            raise ValueError(f"method {text!r}: {name} has no hyper-parameter {key!r}; it has {sorted(learner.defaults)}")
        if key in fixed:
            raise ValueError(f"method {text!r}: {key!r} is given twice; give each hyper-parameter once")
        fixed[key] = _value(val)
    return name, fixed


def method_key(name: str, fixed: dict) -> str:
    """The canonical spec of ``(name, fixed)``: ``name:key=value`` in the given order."""
    return ":".join([name] + [f"{k}={v}" for k, v in fixed.items()])


def method_label(spec: str) -> str:
    """Plain-text label of a spec: the learner's label with its fixed settings, e.g. ``ETD(lambda), interest=fixed``."""
    name, fixed = parse_method(spec)
    label = get_learner(name).label
    return label + "".join(f", {k}={v}" for k, v in fixed.items())


# ---- plugins ----------------------------------------------------------------------------------------
def load_plugin(source: str) -> list[str]:
    """Import a module (``pkg.mod``) or a ``.py`` file that calls ``register_learner``
    (``plugins.import_plugin``); return the names it registered. ``PluginError`` (one line) if it fails
    to import, registers nothing, or registers a name that is built in. A plugin imported before
    returns the names it registered then."""
    before = dict(LEARNERS)
    try:
        module, fresh = import_plugin(source)
    except PluginError:
        _restore(before)
        raise
    if not fresh:
        return _plugin_names(module)
    new = [k for k in LEARNERS if k not in before or LEARNERS[k] is not before[k]]
    clash = [k for k in new if k in _BUILTIN]
    if clash:
        _restore(before)
        raise PluginError(f"plugin {source!r} registers {clash}, the name of a built-in method; choose another name")
    if not new:
        raise PluginError(f"plugin {source!r} registers no learner (call rvf_tabular.learners.register_learner)")
    module.__dict__.setdefault("_rvf_registered", new)
    return new


def _plugin_names(module) -> list[str]:
    return list(getattr(module, "_rvf_registered", []))


def _restore(before: dict) -> None:
    LEARNERS.clear()
    LEARNERS.update(before)


# ---- the episodes driver ------------------------------------------------------------------------------
def run_episodes(name: str, episodes, phi, w0=0.0, *, mdp=None, probe=None, on_divergence=DEFAULT_POLICY,
                 **hyper) -> LearnerOutput:
    """Run learner ``name`` on an ``Episodes`` batch: its episodes driver, or else the step driver
    over the episodes laid end to end (``Episodes.as_streams``) with the feature table ``phi``.

    ``hyper`` overrides the learner's defaults (unknown names: ``ValueError`` listing the allowed);
    ``gamma`` / ``mdp`` are passed when the learner takes them (``gamma`` from ``mdp`` unless given);
    ``probe`` (state paths) is passed to ``predicts="paths"`` learners and ignored by the others,
    whose predictions come from their weights.
    """
    learner = get_learner(name)
    check_policy(on_divergence)
    if learner.fn is None:
        if not isinstance(episodes, Episodes):
            raise TypeError(f"episodes must be an Episodes batch, got {type(episodes).__name__}")
        gamma = hyper.pop("gamma", None)
        gamma = mdp.gamma if gamma is None and mdp is not None else gamma
        if gamma is None:
            raise ValueError(f"method {name!r} needs gamma= (or mdp=)")
        _check_known(learner, hyper)
        out = run_stream(name, episodes.as_streams(), _td.check_features("phi", phi, episodes.n_states), gamma=gamma,
                         w0=w0, on_divergence=on_divergence, **{**learner.defaults, **hyper})
        return _checked_output(learner, out, episodes.shape[0], np.asarray(phi).shape[1])
    takes = learner.takes
    kwargs = dict(learner.defaults)
    _check_known(learner, hyper)
    kwargs.update(hyper)
    if "gamma" in takes and "gamma" not in hyper:
        if mdp is None:
            raise ValueError(f"method {name!r} needs gamma= (or mdp=)")
        kwargs["gamma"] = mdp.gamma
    if "mdp" in takes:
        kwargs["mdp"] = mdp
    if learner.predicts == "paths" and probe is not None:
        kwargs["probe"] = probe
    out = learner.fn(episodes, phi, w0, on_divergence=on_divergence, **kwargs)
    if learner.predicts == "paths" and probe is not None and isinstance(out, LearnerOutput) \
            and "probe_predictions" not in out.extras:
        raise ValueError(f"learner {name!r} predicts along paths but returned no extras['probe_predictions']")
    rows = kwargs.get("rows")
    B = episodes.shape[0] if rows is None else int(np.asarray(rows).size)
    return _checked_output(learner, out, B, np.asarray(phi).shape[1])


def _check_known(learner: Learner, hyper: dict) -> None:
    takes = learner.takes
    unknown = sorted(k for k in hyper if k not in learner.defaults and k not in takes)
    if unknown and None not in takes:
        allowed = sorted(set(learner.defaults) | {k for k in takes if k not in (
            "episodes", "phi", "w0", "on_divergence", "mdp", "probe", None)})
        raise ValueError(f"method {learner.name!r} does not take {unknown}; it takes {allowed}")


def _checked_output(learner: Learner, out, B: int, F: int) -> LearnerOutput:
    """A learner's output, checked: a ``LearnerOutput`` whose weights are ``(B, K, F)``; a row that is
    all NaN while the learner predicts from values and did not mark it is marked (episode 0)."""
    if not isinstance(out, LearnerOutput):
        raise TypeError(f"learner {learner.name!r} must return a LearnerOutput, got {type(out).__name__}")
    W = np.asarray(out.weights)
    if W.ndim != 3 or W.shape[0] != B or W.shape[2] != F:
        raise ValueError(f"learner {learner.name!r} returned weights of shape {W.shape}; expected ({B}, K, {F}) "
                         f"(rows, checkpoints, features)")
    d = np.asarray(out.diverged_at)
    if d.shape != (B,):
        raise ValueError(f"learner {learner.name!r} returned diverged_at of shape {d.shape}; expected ({B},)")
    if learner.predicts == "values":
        with np.errstate(invalid="ignore"):
            bad = ~np.isfinite(W).all(axis=(1, 2)) & (d < 0)
        if bad.any():
            first = np.argmax(~np.isfinite(W).all(axis=2), axis=1)
            out.diverged_at = np.where(bad, np.maximum(first - 1, 0), d)
    return out


# ---- the step driver ----------------------------------------------------------------------------------
def _checkpoints(checkpoints, T):
    c = np.asarray(checkpoints)
    if c.ndim != 1 or c.size == 0 or not np.issubdtype(c.dtype, np.integer) or c.min() < 0 or c.max() > T \
            or np.any(np.diff(c) <= 0):
        raise ValueError(f"checkpoints must be increasing integers in [0, {T}], got {checkpoints!r}")
    return c.astype(np.int64)


def _initial(name, value, B, F):
    arr = np.asarray(value, dtype=np.float64) if not isinstance(value, str) else None
    if arr is None or arr.ndim > 1 or (arr.ndim == 1 and arr.shape != (F,)) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be a finite scalar or have shape ({F},), got {value!r:.60}")
    return np.broadcast_to(arr, (B, F)).copy()


def _step_hyper(learner: Learner, hyper: dict, B: int, n_states) -> dict:
    """The learner's hyper-parameters for its step factory: the required step sizes as checked ``(B,)``
    arrays, per-state parameters as ``(B, n_states + 1)`` tables, the rest as given."""
    allowed = set(learner.defaults) | set(learner.stream_hyper)
    unknown = sorted(set(hyper) - allowed)
    if unknown:
        raise ValueError(f"method {learner.name!r} does not take {unknown}; it takes {sorted(allowed)}")
    out = {k: v for k, v in learner.defaults.items() if k not in learner.stream_hyper}
    for k in learner.stream_hyper:
        if hyper.get(k) is None:
            raise ValueError(f"{k} is required for {learner.name}")
    out.update(hyper)
    for k in learner.stream_hyper:
        if k not in learner.per_state:
            out[k] = check_rate(k, out[k], B, upper=_RATE_UPPER.get(k))
    for k in learner.per_state:
        if out.get(k) is None:
            continue
        if n_states is None:
            raise ValueError(f"{k} is a per-state parameter of {learner.name}, which needs a stream of state indices")
        out[k] = _peers.state_table(k, out[k], B, n_states, upper=_peers.PER_STATE_UPPER.get(k, 1.0))
    return out


def _feature_source(stream: TransitionStream, features, rows):
    """``(F, chunk(t0, t1) -> (X, Xn))``: the features of steps ``t0 .. t1 - 1`` of every row, time
    first (``(t1 - t0, B, F)``, contiguous, so each step's features are one block): the stream's
    per-visit features, a feature table indexed by state, or a callable ``(..., d) -> (..., F)`` of
    continuous states (with ``n_features``)."""
    # time first: a view for features stored time first (the PTD tasks' streams), else one copy
    tm = (lambda a: np.ascontiguousarray(a.transpose(1, 0, 2))) if rows is None else \
        (lambda a: np.take(a.transpose(1, 0, 2), rows, axis=1))  # noqa: E731
    if stream.x is not None:
        if features is not None:
            raise ValueError("the stream carries per-visit features (stream.x); give features=None")
        return stream.x.shape[2], lambda t0, t1: (tm(stream.x[:, t0:t1]), tm(stream.x_next[:, t0:t1]))
    if isinstance(features, np.ndarray):
        table = features
        if stream.n_states is None or table.ndim != 2 or table.shape[0] != stream.n_states + 1:
            raise ValueError(f"features: a table needs a stream of state indices and shape (n_states + 1, F), "
                             f"got {table.shape}")
        S = stream.states if rows is None else stream.states[rows]
        S1 = stream.next_states if rows is None else stream.next_states[rows]
        return table.shape[1], lambda t0, t1: (table[S[:, t0:t1].T], table[S1[:, t0:t1].T])
    if features is None or not callable(features):
        raise ValueError("features must be a feature table, a callable with n_features, or None for a stream "
                         "with per-visit features")
    F = int(features.n_features)

    def chunk(t0, t1):
        X = features(stream.states[:, t0:t1])
        Xn = np.where(stream.terminated[:, t0:t1, None], 0.0, features(stream.next_states[:, t0:t1]))
        return tm(X), tm(Xn)
    return F, chunk


def run_stream(method: str, stream: TransitionStream, features=None, *, gamma: float | None = None,
               checkpoints=None, w0=0.0, omega0=None, rows=None, on_divergence: str = DEFAULT_POLICY,
               check_every: int = 16, bootstrap=None, **hyper) -> LearnerOutput:
    """The one driver of the step learners: run ``method`` over the rows of a batch of streams.

    Args:
        method: a registered learner with a step driver (or a streams driver, ``stream_fn``).
        stream: a ``TransitionStream``: per-visit features (``stream.x``), or states that ``features``
            maps to features.
        features: None (per-visit features), a ``(n_states + 1, F)`` table (zero last row) indexed by
            the stream's states, or a callable ``(..., d) -> (..., F)`` with ``n_features``, applied
            chunk by chunk (a stream of 40 x 5000 CartPole states never needs all its feature vectors).
        gamma: discount in [0, 1] (default the stream's).
        checkpoints: None: the weights before the first episode and after each (``(B, E + 1, F)``,
            ``unit="episodes"``); or increasing transition counts in ``[0, T]``.
        w0, omega0: initial theta (scalar or ``(F,)``) and, for learners with an ``omega0``
            hyper-parameter, its initial value.
        rows: optional ``(R,)`` stream row of each learner row (default one learner row per stream row),
            so a grid of hyper-parameters runs on shared streams without copying them.
        on_divergence: the policy of the one divergence rule (``rvf_tabular.core.errors``): ``"raise"`` a
            ``DivergenceError`` naming method, row and episode; ``"mark"`` the row (``diverged_at``:
            its episode, or the transition count) and freeze it at its last good checkpoint. The rule
            is checked every ``check_every`` transitions and at the end (per-episode checkpoints), or
            at every checkpoint (transition checkpoints).
        bootstrap: RTD's target, ``"vbeta"`` or ``"v"`` (default the learner's); ignored by learners without it.
        **hyper: the learner's hyper-parameters; the step sizes it lists in ``stream_hyper`` are
            required (scalars or one per row), the others default to ``defaults``.

    Returns ``LearnerOutput(weights, diverged_at, extras, checkpoints, unit)``; ``extras``: ``omega``
    at the checkpoints for learners with emphasis weights, and each ``record`` entry per step ``(B, T)``.
    """
    learner = get_learner(method)
    if learner.stream is None and learner.stream_fn is None:
        raise ValueError(f"method must be one of {learner_names('task')} (learners with a step or streams driver), "
                         f"got {method!r}")
    if not isinstance(stream, TransitionStream):
        raise TypeError(f"stream must be a TransitionStream, got {type(stream).__name__}")
    check_policy(on_divergence)
    gamma = stream.gamma if gamma is None else gamma
    if gamma is None:
        raise ValueError("gamma is required (the stream records none)")
    gamma_f = _td.check_scalar("gamma", gamma, 0.0, 1.0)
    if bootstrap is not None:
        if "bootstrap" in learner.defaults:
            if bootstrap not in BOOTSTRAPS:
                raise ValueError(f"bootstrap must be one of {list(BOOTSTRAPS)}, got {bootstrap!r}")
            hyper["bootstrap"] = bootstrap
    if omega0 is not None and "omega0" in learner.defaults:
        hyper["omega0"] = omega0
    n_samples, T = stream.shape
    if rows is not None:
        rows = np.asarray(rows, dtype=np.int64)
        if rows.ndim != 1 or rows.size == 0 or rows.min() < 0 or rows.max() >= n_samples:
            raise ValueError(f"rows must be a non-empty 1-d array of stream rows in [0, {n_samples}), got {rows!r:.60}")
        if rows.size == n_samples and np.array_equal(rows, np.arange(n_samples)):
            rows = None
    if learner.stream is None or (learner.stream_fn is not None and _needs_episodes(hyper)):
        # a whole-stream learner (the GRU), or RTD with an option only whole episodes allow
        if features is not None:
            if not isinstance(features, np.ndarray):
                raise ValueError(f"method {method!r} needs per-visit features or a feature table")
            X = features[stream.states]
            Xn = np.where(stream.terminated[..., None], 0.0, features[stream.next_states])
            stream = TransitionStream(stream.states, stream.next_states, stream.rewards, stream.terminated,
                                      stream.starts, stream.valid, stream.discounts, X, Xn, stream.n_states, gamma_f)
        if rows is not None:
            stream = stream.select(rows)
        if checkpoints is not None:
            raise ValueError(f"method {method!r} records per episode only (checkpoints=None)")
        kw = {**learner.defaults, **hyper}
        if "gamma" in inspect.signature(learner.stream_fn).parameters or learner.stream_fn is _rtd.rtd_stream:
            kw["gamma"] = gamma_f
        if not (isinstance(w0, (int, float)) and w0 == 0.0):
            kw["w0"] = w0
        out = learner.stream_fn(stream, on_divergence=on_divergence, **kw)
        return _checked_output(learner, out, stream.shape[0], stream.n_features)
    return _drive(learner, stream, features, gamma_f, checkpoints, w0, rows, on_divergence, check_every, hyper)


def run_stacked(parts, stream: TransitionStream, features=None, *, gamma: float | None = None, rows=None,
                records: bool = False, on_divergence: str = DEFAULT_POLICY, check_every: int = 16) -> LearnerOutput:
    """Several linear-trace learners (``Learner.trace``: PTD, ETD(lambda), TD(lambda) with a
    state-dependent lambda) in one lock-step batch, by the one step driver.

    ``parts``: a list of ``(method, hyper, n_rows)`` covering the learner rows in order (``hyper``
    as for ``run_stream``, per-row values for that part's rows); ``rows``: the stream row of each
    learner row, as in ``run_stream`` (default one learner row per stream row); ``features``: None
    for the stream's per-visit features, or a ``(n_states + 1, F)`` table (``run_stream``'s). Each row
    computes exactly what
    ``run_stream`` of its method computes on that row alone (the trace rules of
    ``rvf_tabular.learners.peers``, one ``td.trace_td_step`` for all rows); the divergence rule and
    per-episode checkpoints are ``run_stream``'s. Returns the ``LearnerOutput`` of all rows; with
    ``records``, a learner's per-step records (ETD's ``emphasis``), 0 on the rows of the others.
    """
    if not isinstance(stream, TransitionStream):
        raise TypeError(f"stream must be a TransitionStream, got {type(stream).__name__}")
    check_policy(on_divergence)
    if not parts:
        raise ValueError("parts must hold at least one (method, hyper, n_rows)")
    learners = [get_learner(m) for m, _, _ in parts]
    plain = [lr.name for lr in learners if lr.trace is None]
    if plain:
        traced = [n for n in LEARNERS if LEARNERS[n].trace is not None]
        raise ValueError(f"run_stacked takes linear-trace learners ({','.join(traced)}), got {plain[0]!r}")
    sizes = [n for _, _, n in parts]
    if rows is not None:
        rows = np.asarray(rows, dtype=np.int64)
        if rows.ndim != 1 or rows.size == 0 or rows.min() < 0 or rows.max() >= stream.shape[0]:
            raise ValueError(f"rows must be a non-empty 1-d array of stream rows in [0, {stream.shape[0]}), "
                             f"got {rows!r:.60}")
    n_rows = stream.shape[0] if rows is None else rows.size
    if any(isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1 for n in sizes) \
            or sum(sizes) != n_rows:
        raise ValueError(f"the parts' row counts must be positive and sum to the {n_rows} learner rows, "
                         f"got {sizes}")
    gamma_f = _td.check_scalar("gamma", stream.gamma if gamma is None else gamma, 0.0, 1.0)
    built = [(lr.trace, _step_hyper(lr, dict(h), int(n), stream.n_states), int(n))
             for lr, (_, h, n) in zip(learners, parts)]
    group = Learner("+".join(dict.fromkeys(lr.name for lr in learners)), "stacked linear-trace learners",
                    stream=_peers.stacked_trace(built, records=records))
    return _drive(group, stream, features, gamma_f, None, 0.0, rows, on_divergence, check_every, {})


def _needs_episodes(hyper: dict) -> bool:
    """RTD options that need whole episodes (``rtd.rtd_stream``): the forward view, the exact gradient,
    the threshold C, the reward-adjusted recursion."""
    return (hyper.get("view") == "offline" or hyper.get("grad") == "exact"
            or float(hyper.get("threshold") or 0.0) > 0.0 or bool(hyper.get("reward_adjust", False)))


def _drive(learner, stream, features, gamma, checkpoints, w0, rows, on_divergence, check_every, hyper):
    n_samples, T = stream.shape
    B = n_samples if rows is None else rows.size
    F, chunk_of = _feature_source(stream, features, rows)
    # a factory may ask for the rows' states, episode starts and valid flags, to compute ahead what
    # depends on them only
    want = set(inspect.signature(learner.stream).parameters) & {"states", "starts", "valid"}
    ahead = {k: getattr(stream, k) if rows is None else getattr(stream, k)[rows] for k in want}
    init, step = learner.stream(_step_hyper(learner, hyper, B, stream.n_states), B, gamma, **ahead)
    wanted = set(inspect.signature(step).parameters) & {"s", "s_next", "end", "t"}
    by_episode = checkpoints is None
    E = stream.n_episodes
    ck = np.arange(E + 1) if by_episode else _checkpoints(checkpoints, T)
    theta0 = _initial("w0", w0, B, F)
    carry = init(theta0.copy(), np.zeros((B, F)))
    omega = getattr(carry, "omega", None)
    has_omega = omega is not None and omega.shape[-1] > 0
    W = np.empty((B, ck.size, F))
    Om = np.empty((B, ck.size, carry.omega.shape[1])) if has_omega else None
    monitor = DivergenceMonitor(learner.name, B, on_divergence)
    records: dict = {}
    chunk = int(max(1, min(250, 2**22 // max(1, B * F))))
    D = stream.discounts if stream.discounts is not None else gamma * ~stream.terminated
    done = np.zeros(B, dtype=np.int64)   # the episodes each row has finished
    k_ck = 0

    def time_first(a, t0, t1):
        """Steps ``t0 .. t1 - 1`` of the learner rows of ``a`` (stream rows), time first and contiguous."""
        v = np.swapaxes(a[:, t0:t1], 0, 1)
        return np.ascontiguousarray(v) if rows is None else np.take(v, rows, axis=1)

    def snapshot(idx, where):
        W[where, idx] = carry.theta[where]
        if has_omega:
            Om[where, idx] = carry.omega[where]

    def bad_now():
        bad = monitor.bad_rows(carry.theta)
        if has_omega:
            bad |= ~np.isfinite(carry.omega).all(axis=1)
        return bad & monitor.alive

    def freeze(b, j, when):
        """Row ``b`` diverged in checkpoint interval ``j`` (after ``when``): back to snapshot ``j - 1``."""
        if monitor.policy == "raise":
            row = int(b if rows is None else rows[b])
            ep = int(when) if by_episode else int(np.cumsum(stream.starts[row])[max(int(when) - 1, 0)] - 1)
            raise DivergenceError(learner.name, int(b), ep,   # the learner row, as the index path names it
                                  f"values non-finite or above the bound {monitor.bound:g}; try a smaller learning rate")
        monitor.diverged_at[b] = j - 1 if by_episode else when
        carry.theta[b] = W[b, j - 1] if j > 0 else theta0[b]
        if has_omega:
            carry.omega[b] = Om[b, j - 1]
        if by_episode:
            W[b, j:] = W[b, j - 1]
            if has_omega:
                Om[b, j:] = Om[b, j - 1]

    snapshot(0, slice(None))
    if not by_episode:
        k_ck = 1 if ck[0] == 0 else 0
        if ck[0] != 0:
            W[:, 0] = np.nan  # overwritten at the first checkpoint
    alive = np.ones(B, dtype=bool)
    with np.errstate(over="ignore", invalid="ignore"):
        for t0 in range(0, T, chunk):
            t1 = min(T, t0 + chunk)
            X, Xn = chunk_of(t0, t1)
            # this chunk's per-step arrays, time first: each step reads one contiguous block
            Rc, Dc = time_first(stream.rewards, t0, t1), time_first(D, t0, t1)
            start_c, valid_c = time_first(stream.starts, t0, t1), time_first(stream.valid, t0, t1)
            last_c = valid_c & time_first(stream.terminated, t0, t1)
            ends_c = last_c.any(axis=1)
            Sc = time_first(stream.states, t0, t1) if "s" in wanted else None
            S1c = time_first(stream.next_states, t0, t1) if "s_next" in wanted else None
            for j in range(t1 - t0):
                t = t0 + j
                kw = {}
                if Sc is not None:
                    kw["s"] = Sc[j]
                if S1c is not None:
                    kw["s_next"] = S1c[j]
                if "end" in wanted:
                    kw["end"] = last_c[j]
                if "t" in wanted:
                    kw["t"] = t
                carry = step(carry, X[j], Rc[j], Dc[j], Xn[j], start_c[j], valid_c[j] & alive, **kw)
                rec = getattr(carry, "record", None)
                if rec:
                    for name, v in rec.items():
                        if name not in records:
                            records[name] = np.zeros((T, B))
                        records[name][t] = np.where(valid_c[j], v, 0.0)
                if by_episode:
                    ending = np.flatnonzero(last_c[j]) if ends_c[j] else ()
                    if len(ending):
                        W[ending, done[ending] + 1] = carry.theta[ending]
                        if has_omega:
                            Om[ending, done[ending] + 1] = carry.omega[ending]
                        done[ending] += 1
                    if (t + 1) % check_every == 0 or t + 1 == T:
                        bad = bad_now()
                        for b in np.flatnonzero(bad):   # cur: the episode of step t (the last one past the end)
                            cur = int(done[b] - last_c[j, b]) if valid_c[j, b] else E - 1
                            snaps = monitor.bad_rows(W[b, 1:cur + 1])
                            if has_omega:
                                snaps |= ~np.isfinite(Om[b, 1:cur + 1]).all(axis=1)
                            jj = int(np.argmax(snaps)) + 1 if snaps.any() else cur + 1
                            freeze(b, jj, jj - 1)
                        alive &= ~bad
                else:
                    while k_ck < ck.size and ck[k_ck] == t + 1:
                        bad = bad_now()
                        for b in np.flatnonzero(bad):
                            freeze(b, k_ck, t + 1)
                        alive &= ~bad
                        snapshot(k_ck, slice(None))
                        k_ck += 1
    extras = {"omega": Om} if has_omega else {}
    extras.update({name: np.ascontiguousarray(v.T) for name, v in records.items()})
    return LearnerOutput(W, monitor.diverged_at, extras, checkpoints=None if by_episode else ck,
                         unit="episodes" if by_episode else "transitions")


# ---- step factories of the built-in learners ----------------------------------------------------------
@dataclass
class _Carry:
    theta: np.ndarray
    omega: np.ndarray | None = None
    z: np.ndarray | None = None
    v_old: np.ndarray | None = None


def _td0_stream(hyper, B, gamma):
    alpha = hyper["alpha"]

    def step(c, x, r, d, xn, start, active):
        c.theta = _td.td0_step(c.theta, x, r, d, xn, alpha, active)
        return c
    return (lambda th, om: _Carry(th)), step


def _td_lambda_stream(hyper, B, gamma):
    alpha, decay = hyper["alpha"], gamma * hyper["lam"]
    trace = hyper.get("trace", "accumulating")
    if trace not in ("accumulating", "replacing"):
        raise ValueError(f"trace must be 'accumulating' or 'replacing', got {trace!r}")
    replacing = trace == "replacing"

    def step(c, x, r, d, xn, start, active):
        z = np.where(start[:, None], 0.0, c.z)
        c.theta, c.z = _td.td_lambda_step(c.theta, z, x, r, d, xn, alpha, decay, active, replacing=replacing)
        return c
    return (lambda th, om: _Carry(th, z=np.zeros_like(th))), step


def _true_online_stream(hyper, B, gamma):
    alpha, decay = hyper["alpha"], gamma * hyper["lam"]

    def step(c, x, r, d, xn, start, active):
        z = np.where(start[:, None], 0.0, c.z)
        v_old = np.where(start, 0.0, c.v_old)
        c.theta, c.z, c.v_old = _td.true_online_td_lambda_step(c.theta, z, v_old, x, r, d, xn, alpha, decay, active)
        return c
    return (lambda th, om: _Carry(th, z=np.zeros_like(th), v_old=np.zeros(B))), step


@dataclass
class _RTDCarry:
    s: object
    record: dict = field(default_factory=dict)

    @property
    def theta(self):
        return self.s.theta

    @property
    def omega(self):
        return self.s.omega


def _rtd_stream(hyper, B, gamma):
    """RTD / O-RTD over streams: ``rtd.rtd_step`` (Algorithm 1, online view) with ``V = theta . x``
    and ``beta = sigmoid(omega . x_beta)`` learned (``x_beta``: the value's features at this visit,
    or the per-state table ``beta_features``), or ``beta`` given per state (O-RTD). ``lam`` is the
    target (0: TD(0)'s, > 0: the lambda-return by the backward view). Records ``beta`` and ``vbeta``."""
    if _needs_episodes(hyper):
        raise ValueError("RTD's step driver runs the online view (grad='trace', view='online', threshold 0, "
                         "no reward adjustment); run_stream sends the other options to rtd.rtd_stream")
    fixed = hyper.get("beta")
    table = hyper.get("beta_features")
    if fixed is not None and table is not None:
        raise ValueError("beta_features only applies to a learned beta; got a fixed beta as well")
    if table is not None:
        table = _rtd._feature_table("beta_features", table, np.asarray(table).shape[0] - 1)
    cfg = _rtd.RTDConfig(alpha=hyper["alpha"], alpha_beta=hyper.get("alpha_beta", 0.0) if fixed is None else 0.0,
                         lam=hyper["lam"], gamma=gamma, bootstrap=hyper.get("bootstrap", "vbeta"),
                         beta=None if fixed is None else "per-state", beta_reg=hyper.get("beta_reg", 0.0)).for_batch(B)
    zeros, r_ = np.zeros(B), np.arange(B)

    def init(th, om):
        Fb = 0 if fixed is not None else (th.shape[1] if table is None else table.shape[1])
        o = np.asarray(hyper.get("omega0", 0.0), dtype=np.float64)
        if o.ndim > 1 or (o.ndim == 1 and o.shape != (Fb,)) or not np.all(np.isfinite(o)):
            raise ValueError(f"omega0 must be a finite scalar or have shape ({Fb},), got {hyper.get('omega0')!r:.60}")
        return _RTDCarry(_rtd.RTDState.start(th, np.broadcast_to(o, (B, Fb)).copy()))

    def step(c, x, r, d, xn, start, active, s, s_next):
        st = c.s
        if fixed is not None:
            xb = xbn = np.zeros((B, 0))
            b, b1 = fixed[r_, s], fixed[r_, s_next]
        else:
            xb, xbn = (x, xn) if table is None else (table[s], table[s_next])
            b, b1 = sigmoid(dot(st.omega, xb)), sigmoid(dot(st.omega, xbn))
        new, bt, _ = _rtd.rtd_step(st, _rtd.RTDStepInput(x, xb, b, xn, b1, r, zeros, d, start, active), cfg)
        c.s = new
        c.record = {"beta": bt, "vbeta": new.vbeta}
        return c
    return init, step


def _ortd_stream(hyper, B, gamma):
    """O-RTD over streams: ``_rtd_stream`` with ``beta`` given per state (required)."""
    if hyper.get("beta") is None:
        raise ValueError("beta must be given for ortd: the fixed emphasis of each state (scalar or (n_states,) "
                         "in [0, 1]; on a task, its beta)")
    return _rtd_stream(hyper, B, gamma)


def _register_builtins():
    grid_td = {"alpha": (0.01, 0.03, 0.1, 0.3, 1.0)}
    register_learner(Learner("td0", "TD(0)", _td.td0, {"alpha": 0.1}, stream=_td0_stream, stream_hyper=("alpha",),
                             description="semi-gradient TD(0), one-step target r + gamma V(s')", search=grid_td))
    register_learner(Learner("td_lambda", "TD(lambda)", _td.td_lambda,
                             {"alpha": 0.1, "lam": 0.9, "trace": "accumulating"}, stream=_td_lambda_stream,
                             stream_hyper=("alpha", "lam"),
                             description="online TD(lambda) with one constant lambda and eligibility traces",
                             search={"alpha": (0.003, 0.01, 0.03, 0.1, 0.3), "lam": (0.5, 0.9)}))
    register_learner(Learner("true_online_td_lambda", "true online TD(lambda)", _td.true_online_td_lambda,
                             {"alpha": 0.1, "lam": 0.9}, stream=_true_online_stream, stream_hyper=("alpha", "lam"),
                             description="true online TD(lambda), dutch traces",
                             search={"alpha": (0.003, 0.01, 0.03, 0.1, 0.3), "lam": (0.5, 0.9)}))
    register_learner(Learner("lambda_return", "lambda-return", _td.lambda_return, {"alpha": 0.1, "lam": 0.9},
                             description="offline lambda-return algorithm"))
    rtd_defaults = {k: getattr(_rtd.RTDConfig(), k) for k in _rtd.OPTIONS if k not in ("gamma", "beta")}
    rtd_defaults.update(alpha=0.5, lam=0.9, beta_features=None)
    register_learner(Learner("rtd", "RTD", _rtd.rtd, rtd_defaults, predicts="paths", stream=_rtd_stream,
                             stream_fn=_rtd.rtd_stream,
                             stream_hyper=("alpha", "alpha_beta", "lam"),
                             description="Recurrent TD (Algorithm 1), learned beta; prediction V^beta",
                             search={"alpha": (0.03, 0.1, 0.3), "alpha_beta": (0.1, 1.0, 3.0, 10.0),
                                     "bootstrap": ("v", "vbeta"), "lam": (0.0,)}))
    ortd_defaults = {k: v for k, v in rtd_defaults.items() if k not in ("alpha_beta", "omega0", "beta_reg",
                                                                         "beta_features")}
    register_learner(Learner("ortd", "O-RTD", _rtd.ortd, dict(ortd_defaults, beta=None), predicts="paths",
                             stream=_ortd_stream, stream_fn=_rtd.rtd_stream, stream_hyper=("alpha", "lam"),
                             per_state=("beta",),
                             task_params={"beta": "beta"},
                             description="RTD with beta fixed (per observation on an MDP, per state on a stream); "
                                         "prediction V^beta",
                             search={"alpha": (0.01, 0.03, 0.1, 0.3, 1.0), "bootstrap": ("v", "vbeta"), "lam": (0.0,)}))
    register_learner(Learner("gru", "GRU", _gru.gru, {"alpha": 0.5, "lam": 0.9, "hidden": 10, "loss": "mean"},
                             predicts="paths", stream_fn=_gru.gru_stream,
                             description="GRU value network trained by BPTT on lambda-returns",
                             search={"alpha": (0.03, 0.1, 0.3, 1.0), "lam": (0.9,)}))
    register_learner(Learner("ptd", "PTD", defaults={"alpha": 0.1, "beta": 1.0}, stream=_peers.trace_stream(_peers.ptd_trace), trace=_peers.ptd_trace,
                             stream_hyper=("alpha",), per_state=("beta",), task_params={"beta": "beta"},
                             description="Preferential TD: preference beta(s) weights the update and the target",
                             search={"alpha": (0.01, 0.03, 0.1, 0.3, 1.0)}))
    register_learner(Learner("etd", "ETD(lambda)", defaults={"alpha": 0.1, "lam": 0.9, "interest": 1.0},
                             stream=_peers.trace_stream(_peers.etd_trace), trace=_peers.etd_trace, stream_hyper=("alpha",), per_state=("lam", "interest"),
                             task_params={"lam": "lam_etd", "interest": "interest_variable"},
                             description="on-policy emphatic TD(lambda): interest, follow-on trace, emphasis",
                             search={"alpha": (0.001, 0.003, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0)}))
    register_learner(Learner("td_lambda_sd", "TD(lambda), state-dependent lambda", defaults={"alpha": 0.05, "lam": 0.9},
                             stream=_peers.trace_stream(_peers.td_lambda_sd_trace),
                             trace=_peers.td_lambda_sd_trace, stream_hyper=("alpha",), per_state=("lam",),
                             task_params={"lam": "lam_td"}, description="TD(lambda) with lambda(s)",
                             search={"alpha": (0.001, 0.003, 0.01, 0.03, 0.1, 0.3)}))
    register_learner(Learner("lstd_lambda", "LSTD(lambda)", defaults={"lam": 0.9}, stream=_peers.lstd_lambda_stream,
                             per_state=("lam",), task_params={"lam": "lam_td"},
                             description="least-squares TD(lambda), solved after each episode", search={}))
    _BUILTIN.update(LEARNERS)


_register_builtins()
