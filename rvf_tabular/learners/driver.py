"""The one driver of every learner: ``run(method, data, ...)``.

``data`` is an ``Episodes`` batch (a tabular process) or a ``TransitionStream`` (per-visit features,
a feature table indexed by state, or continuous states with a feature function). The driver builds
one ``LearnerInput``, then runs the first of the learner's kernels that accepts it, or else the
general path: the learner's step factory over the stream, one lock-step loop for every row, with the
checkpoints and the one divergence rule (``core.errors``) owned here::

    for each chunk of steps (time first, contiguous):
        for each step t:   carry = step(carry, x_t, r_t, discount_t, x_{t+1}, start_t, active_t)
                           snapshot the rows whose episode ends; every check_every steps, freeze
                           the rows that diverged at their last good snapshot

Kernels never call back into the registry; a kernel that cannot take the input says why, and a
learner with no step factory and no kernel that accepts it is one ``ValueError`` with the reasons.

What a learner's own code does is held to its contract here: a plugin's step factory, ``init``, step
or kernel that raises, or returns something other than the protocol asks (``(init, step)``, a carry
with ``theta (B, F)``, a ``LearnerOutput`` with weights ``(B, K, F)``), is a ``LearnerError`` naming
the learner, where it was registered and what was expected (the built-in learners' own errors pass
unchanged). A divergence is not a fault: ``DivergenceError`` passes through.
"""
from __future__ import annotations

import inspect
from dataclasses import dataclass

import numpy as np

from ..core.checks import PER_STATE_UPPER, check_features, check_rate, check_scalar, state_table
from ..core.errors import DEFAULT_POLICY, DivergenceMonitor, check_policy, restore_point
from ..processes.sampling import Episodes, Paths, TransitionStream
from .inputs import LearnerInput
from .output import LearnerOutput, checked_output
from .registry import LEARNERS, Learner, fault, get_learner, learner_fault
from .settings import check_settings
from .specs import parse_method
from .traces import stacked_trace

__all__ = ["run", "run_stacked", "pick_kernel", "takes_steps", "step_hyper", "drive_steps", "check_rows", "RATE_UPPER"]

RATE_UPPER = {"lam": 1.0}   # upper bounds of per-row rates (alpha, alpha_beta: >= 0)
#: the step keywords of off-policy data: the importance ratio, and the second sample of double sampling
OFF_POLICY_KEYWORDS = ("rho",)
SECOND_SAMPLE_KEYWORDS = ("x_next2", "r2", "discount2", "rho2")


# ---- the front door -------------------------------------------------------------------------------------
def run(method: str, data, features=None, w0=0.0, *, gamma: float | None = None, checkpoints=None, rows=None,
        on_divergence: str = DEFAULT_POLICY, check_every: int = 16, probe=None, mdp=None, seed: int = 0,
        row_seeds=None, evaluation=None, kernels: bool = True, **hyper) -> LearnerOutput:
    """Run ``method`` (a registered name or spec ``name:key=value``) on every row of ``data``.

    Args:
        data: an ``Episodes`` batch, or a ``TransitionStream``.
        features: a ``(n_states + 1, F)`` feature table (zero last row) indexed by state; for a
            stream also a callable ``(..., d) -> (..., F)`` with ``n_features`` (continuous states,
            applied chunk by chunk), or None for a stream with per-visit features.
        w0: the initial weights (scalar or ``(F,)``).
        gamma: the discount in [0, 1] (default the stream's, or ``mdp``'s).
        checkpoints: None: the weights before the first episode and after each (``(B, E + 1, F)``,
            ``unit="episodes"``); or increasing transition counts in ``[0, T]``.
        rows: optional ``(R,)`` data row of each learner row, so that a grid of settings runs on shared
            data without copying it.
        on_divergence: ``"raise"`` a ``DivergenceError`` naming method, row and episode; ``"mark"`` the
            row (``diverged_at``) and freeze it at its last good checkpoint. The rule is checked every
            ``check_every`` transitions and at the end, or at every transition checkpoint.
        probe, mdp: state paths along which a path learner reports its predictions, and the process.
        seed, row_seeds: the integer seed of learners with random initial parameters, and the seed
            row of each learner row (default: ``rows``).
        evaluation: a callable giving a task's evaluation data (``evaluate.run_task`` passes it).
        kernels: False runs the general path (the step factory) even where a kernel accepts the input,
            e.g. to check that a kernel gives its floats.
        **hyper: the learner's settings (defaults: the learner's); rates may be one per row.

    Returns the ``LearnerOutput`` of the kernel or of the step path, checked (``checked_output``).
    """
    name, fixed = parse_method(method)
    learner = get_learner(name)
    inp = _input(learner, data, features, w0, gamma, checkpoints, rows, on_divergence, check_every, probe,
                 mdp, seed, row_seeds, evaluation, {**fixed, **hyper})
    kernel, reasons = pick_kernel(learner, inp) if kernels else (None, ["kernels=False"])
    if kernel is not None:
        try:
            out = kernel.run(inp if kernel.rows else inp.selected())
        except Exception as exc:  # noqa: BLE001  (a plugin's failure is named, below)
            raise fault(learner.name, f"its kernel {kernel.name!r} raised", exc) from exc
    elif learner.stream is not None:
        out = drive_steps(learner, inp)
    else:
        raise ValueError(f"method {name!r} cannot run on this input: " + "; ".join(reasons))
    F = _n_features(inp)
    return checked_output(name, learner.predicts, out, inp.n_rows, F, inp.probe)


def pick_kernel(learner: Learner, inp: LearnerInput):
    """``(kernel, reasons)``: the first of the learner's kernels that accepts ``inp`` (None if none),
    and why each of the others does not."""
    layout = "episodes" if inp.episodes is not None else "stream"
    off_policy = inp.episodes is None and inp.stream.off_policy
    reasons = []
    for k in learner.kernels:
        try:
            why = f"it takes {' or '.join(k.layouts)}" if layout not in k.layouts else \
                "it is on-policy (the stream carries importance ratios)" if off_policy and not k.off_policy else \
                k.accepts(inp)
        except Exception as exc:  # noqa: BLE001
            raise fault(learner.name, f"its kernel {k.name!r} accepts() raised", exc) from exc
        if why is None:
            return k, reasons
        if not isinstance(why, str):
            raise learner_fault(learner.name, f"its kernel {k.name!r} accepts() returned {type(why).__name__}; "
                                              "expected None (it runs the input) or a string (why not)")
        reasons.append(f"{k.name}: {why}")
    return None, reasons


def takes_steps(learner: Learner, stream: TransitionStream, hyper: dict) -> bool:
    """Whether ``learner`` with settings ``hyper`` runs its step path on ``stream`` (per-visit
    features): it has one, and none of its kernels takes the input."""
    if learner.stream is None:
        return False
    inp = LearnerInput(learner.name, stream, None, 1.0, {**learner.defaults, **hyper})
    return pick_kernel(learner, inp)[0] is None


def _check_given(learner, given: dict) -> None:
    """The settings a caller gives are the learner's and within what it allows (one line otherwise)."""
    unknown = sorted(set(given) - set(learner.defaults))
    if unknown:
        raise ValueError(f"method {learner.name!r} does not take {unknown}; it takes {sorted(learner.defaults)}")
    check_settings(learner.name, learner.allowed, given)


def _input(learner, data, features, w0, gamma, checkpoints, rows, on_divergence, check_every, probe, mdp, seed,
           row_seeds, evaluation, given) -> LearnerInput:
    """The checked ``LearnerInput`` of ``run``."""
    check_policy(on_divergence)
    if not isinstance(data, (Episodes, TransitionStream)):
        raise TypeError(f"data must be an Episodes batch or a TransitionStream, got {type(data).__name__}")
    _check_given(learner, given)
    if isinstance(data, Episodes):
        features = check_features("phi", features, data.n_states)
    gamma = (data.gamma if isinstance(data, TransitionStream) else None) if gamma is None else gamma
    gamma = mdp.gamma if gamma is None and mdp is not None else gamma
    if gamma is None:
        raise ValueError(f"method {learner.name!r} needs gamma= (or mdp=, or a stream that records it)")
    n = data.shape[0]
    rows = check_rows(rows, n)
    T = data.shape[1] if isinstance(data, TransitionStream) else None
    if checkpoints is not None:
        if T is None:
            raise ValueError("checkpoints count transitions of a TransitionStream; an Episodes batch "
                             "records per episode (checkpoints=None)")
        checkpoints = _checkpoints(checkpoints, T)
    if probe is not None and not isinstance(probe, Paths):
        raise TypeError(f"probe must be sampling.Paths, got {type(probe).__name__}")
    return LearnerInput(learner.name, data, features, check_scalar("gamma", gamma, 0.0, 1.0),
                        {**learner.defaults, **given}, rows, checkpoints, w0, on_divergence, int(check_every),
                        probe, mdp, int(seed), None if row_seeds is None else np.asarray(row_seeds), evaluation)


def check_rows(rows, n: int):
    """``rows`` (the data row of each learner row) checked against ``n`` data rows: a non-empty 1-d
    integer array in ``[0, n)`` as int64, or None for None or ``0 .. n - 1`` (every row once, in order)."""
    if rows is None:
        return None
    rows = np.asarray(rows)
    if rows.ndim != 1 or rows.size == 0 or not np.issubdtype(rows.dtype, np.integer) or rows.min() < 0 \
            or rows.max() >= n:
        raise ValueError(f"rows must be a non-empty 1-d integer array of data rows in [0, {n}), got {rows!r:.60}")
    rows = rows.astype(np.int64)
    return None if rows.size == n and np.array_equal(rows, np.arange(n)) else rows


def _checkpoints(checkpoints, T):
    c = np.asarray(checkpoints)
    if c.ndim != 1 or c.size == 0 or not np.issubdtype(c.dtype, np.integer) or c.min() < 0 or c.max() > T \
            or np.any(np.diff(c) <= 0):
        raise ValueError(f"checkpoints must be increasing integers in [0, {T}], got {checkpoints!r}")
    return c.astype(np.int64)


def _n_features(inp: LearnerInput) -> int:
    f = inp.features
    if f is None:
        return inp.stream.n_features
    return f.shape[1] if isinstance(f, np.ndarray) else int(f.n_features)


# ---- the step path ----------------------------------------------------------------------------------------
def step_hyper(learner: Learner, hyper: dict, B: int, n_states) -> dict:
    """The settings a step factory gets: its rates (``stream_hyper``) as checked ``(B,)`` arrays,
    per-state parameters as ``(B, n_states + 1)`` tables, the rest as given."""
    out = dict(hyper)
    for k in learner.stream_hyper:
        if out.get(k) is None:
            raise ValueError(f"{k} is required for {learner.name}")
        if k not in learner.per_state:
            out[k] = check_rate(k, out[k], B, upper=RATE_UPPER.get(k))
    for k in learner.per_state:
        if out.get(k) is None:
            continue
        if n_states is None:
            raise ValueError(f"{k} is a per-state parameter of {learner.name}, which needs a stream of state indices")
        out[k] = state_table(k, out[k], B, n_states, upper=PER_STATE_UPPER.get(k, 1.0))
    return out


def _feature_source(stream: TransitionStream, features, rows):
    """``(F, chunk(t0, t1) -> (X, Xn))``: the features of steps ``t0 .. t1 - 1`` of every row, time
    first (``(t1 - t0, B, F)``, contiguous, so each step's features are one block): the stream's
    per-visit features, a feature table indexed by state, or a callable ``(..., d) -> (..., F)`` of
    continuous states (with ``n_features``)."""
    # time first: a view for features stored time first (the tasks' streams), else one copy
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


def _initial(name, value, B, F):
    arr = np.asarray(value, dtype=np.float64) if not isinstance(value, str) else None
    if arr is None or arr.ndim > 1 or (arr.ndim == 1 and arr.shape != (F,)) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be a finite scalar or have shape ({F},), got {value!r:.60}")
    return np.broadcast_to(arr, (B, F)).copy()


def _factory(learner: Learner, inp: LearnerInput):
    """``(init, step, wanted)``: the learner's step functions for ``inp``'s rows, and the keywords its
    step asks for (``s``, ``s_next``, ``end``, ``t``)."""
    stream, rows, B = inp.stream, inp.rows, inp.n_rows
    want = set(inspect.signature(learner.stream).parameters) & {"states", "starts", "valid"}
    ahead = {k: getattr(stream, k) if rows is None else getattr(stream, k)[rows] for k in want}
    settings = step_hyper(learner, inp.hyper, B, stream.n_states)
    try:
        made = learner.stream(settings, B, inp.gamma, **ahead)
    except Exception as exc:  # noqa: BLE001
        raise fault(learner.name, "its step factory raised", exc) from exc
    if not (isinstance(made, tuple) and len(made) == 2 and all(callable(f) for f in made)):
        got = type(made).__name__ + (f" of {len(made)}" if isinstance(made, tuple) else "")
        raise learner_fault(learner.name, f"its step factory returned {got}; expected (init, step), two functions")
    init, step = made
    try:
        asks = set(inspect.signature(step).parameters)
    except (TypeError, ValueError):
        asks = set()
    wanted = asks & {"s", "s_next", "end", "t", *OFF_POLICY_KEYWORDS, *SECOND_SAMPLE_KEYWORDS}
    _check_data_use(learner, stream, wanted)
    return init, step, wanted


def _check_data_use(learner: Learner, stream: TransitionStream, wanted) -> None:
    """An off-policy stream needs a step that takes ``rho``; a step that asks for the second sample needs
    a stream that carries one (one-line ``ValueError`` otherwise)."""
    if stream.off_policy and "rho" not in wanted:
        raise ValueError(f"method {learner.name!r} is on-policy (its step takes no importance ratio rho) and the "
                         f"stream is off-policy; use a method that corrects for the ratios")
    if wanted & set(SECOND_SAMPLE_KEYWORDS) and not stream.double_sampled:
        raise ValueError(f"method {learner.name!r} uses double sampling and the stream carries no second sample "
                         f"(next_states2, rewards2); sample it with one")


def _check_carry(learner: Learner, carry, B: int, F: int, what: str):
    """``carry`` if it has ``theta``, a ``(B, F)`` float array (and ``omega``, if any, ``(B, F_omega)``);
    else a ``LearnerError`` saying what ``what`` (``init``, the step) returned."""
    theta = getattr(carry, "theta", None)
    if not isinstance(theta, np.ndarray) or theta.shape != (B, F) or theta.dtype.kind != "f":
        got = "None" if carry is None else (f"a carry without theta ({type(carry).__name__})" if theta is None else
                                            f"theta {getattr(theta, 'dtype', type(theta).__name__)} of shape "
                                            f"{getattr(theta, 'shape', '?')}")
        raise learner_fault(learner.name, f"{what} returned {got}; expected the carry: an object whose theta is a "
                                          f"({B}, {F}) float array (rows, features)")
    omega = getattr(carry, "omega", None)
    if omega is not None and (not isinstance(omega, np.ndarray) or omega.ndim != 2 or omega.shape[0] != B):
        raise learner_fault(learner.name, f"{what} returned a carry whose omega has shape {getattr(omega, 'shape', '?')}; "
                                          f"expected ({B}, F_omega)")
    return carry


class _Snapshots:
    """The weights (and emphasis weights omega) at the checkpoints, and the divergence rule applied to them."""

    def __init__(self, learner, inp, carry, theta0, n_ck):
        B, F = theta0.shape
        self.inp, self.theta0 = inp, theta0
        omega = getattr(carry, "omega", None)
        self.has_omega = omega is not None and omega.shape[-1] > 0
        self.W = np.empty((B, n_ck, F))
        self.Om = np.empty((B, n_ck, carry.omega.shape[1])) if self.has_omega else None
        self.monitor = DivergenceMonitor(learner.name, B, inp.on_divergence)

    def take(self, carry, idx, where=slice(None)):
        """Store the rows ``where`` of ``carry`` as checkpoint ``idx``."""
        self.W[where, idx] = carry.theta[where]
        if self.has_omega:
            self.Om[where, idx] = carry.omega[where]

    def bad(self, carry) -> np.ndarray:
        """Rows alive whose weights break the rule (omega: non-finite)."""
        bad = self.monitor.bad_rows(carry.theta)
        if self.has_omega:
            bad |= ~np.isfinite(carry.omega).all(axis=1)
        return bad & self.monitor.alive

    def bad_snapshots(self, b, upto) -> np.ndarray:
        """Which of row ``b``'s episode snapshots 1 .. upto break the rule."""
        snaps = self.monitor.bad_rows(self.W[b, 1:upto + 1])
        if self.has_omega:
            snaps |= ~np.isfinite(self.Om[b, 1:upto + 1]).all(axis=1)
        return snaps

    def freeze(self, carry, b, j, when, by_episode):
        """Row ``b`` diverged in checkpoint interval ``j`` (after ``when``): back to snapshot ``j - 1``."""
        inp = self.inp
        if self.monitor.policy == "raise":
            row = int(b if inp.rows is None else inp.rows[b])
            ep = int(when) if by_episode else int(np.cumsum(inp.stream.starts[row])[max(int(when) - 1, 0)] - 1)
            raise self.monitor.step_error(int(b), ep)
        self.monitor.diverged_at[b] = j - 1 if by_episode else when
        carry.theta[b] = self.W[b, j - 1] if j > 0 else self.theta0[b]
        if self.has_omega:
            carry.omega[b] = self.Om[b, j - 1]
        if by_episode:
            self.W[b, j:] = self.W[b, j - 1]
            if self.has_omega:
                self.Om[b, j:] = self.Om[b, j - 1]


def _time_first(a, t0, t1, rows):
    """Steps ``t0 .. t1 - 1`` of the learner rows of ``a`` (data rows), time first and contiguous."""
    v = np.swapaxes(a[:, t0:t1], 0, 1)
    return np.ascontiguousarray(v) if rows is None else np.take(v, rows, axis=1)


@dataclass
class _Chunk:
    """One chunk of steps of every learner row, time first: features, rewards, discounts, flags."""

    X: np.ndarray
    Xn: np.ndarray
    R: np.ndarray
    D: np.ndarray
    start: np.ndarray
    valid: np.ndarray
    last: np.ndarray
    ends: np.ndarray
    S: np.ndarray | None
    S1: np.ndarray | None
    rho: np.ndarray | None = None
    second: tuple | None = None   # (Xn2, R2, D2, rho2), time first


def _chunk(stream, D, chunk_of, t0, t1, rows, wanted, second_of=None) -> _Chunk:
    X, Xn = chunk_of(t0, t1)
    valid = _time_first(stream.valid, t0, t1, rows)
    last = valid & _time_first(stream.terminated, t0, t1, rows)
    rho = None
    if "rho" in wanted:
        rho = _time_first(stream.rho, t0, t1, rows) if stream.off_policy else np.ones(valid.shape)
    return _Chunk(X, Xn, _time_first(stream.rewards, t0, t1, rows), _time_first(D, t0, t1, rows),
                  _time_first(stream.starts, t0, t1, rows), valid, last, last.any(axis=1),
                  _time_first(stream.states, t0, t1, rows) if "s" in wanted else None,
                  _time_first(stream.next_states, t0, t1, rows) if "s_next" in wanted else None,
                  rho, second_of(t0, t1) if second_of is not None else None)


def _second_source(stream: TransitionStream, features, rows, gamma):
    """``chunk(t0, t1) -> (Xn2, R2, D2, rho2)``, time first: the second sample's next-state features (a
    table indexed by state, or a function of continuous states), reward, discount (``discounts2``, else
    ``gamma`` unless the second next state is terminal) and ratio (1 on on-policy data)."""
    S2 = stream.next_states2
    if stream.discounts2 is not None:
        D2 = stream.discounts2
    elif stream.n_states is not None:
        D2 = gamma * (S2 != stream.n_states)
    else:
        D2 = np.full(stream.shape, float(gamma))
    rho2 = stream.rho2 if stream.rho2 is not None else np.ones(stream.shape)

    def chunk(t0, t1):
        if isinstance(features, np.ndarray):
            Xn2 = features[(S2 if rows is None else S2[rows])[:, t0:t1].T]
        else:
            Xn2 = _time_first(features(S2[:, t0:t1]), 0, t1 - t0, rows)
        return (Xn2, _time_first(stream.rewards2, t0, t1, rows), _time_first(D2, t0, t1, rows),
                _time_first(rho2, t0, t1, rows))
    return chunk


def _keyword_rows(c: _Chunk, wanted) -> list:
    """``[(name, (n, ...) array)]``: the step keywords of the chunk's rows, read at each step (``t``,
    the transition count, is the caller's)."""
    rows = [("s", c.S), ("s_next", c.S1), ("end", c.last if "end" in wanted else None), ("rho", c.rho)]
    if c.second is not None:
        rows += [(name, a) for name, a in zip(SECOND_SAMPLE_KEYWORDS, c.second) if name in wanted]
    return [(name, a) for name, a in rows if a is not None]


def _start(learner: Learner, inp: LearnerInput, init, B: int, F: int, ck: np.ndarray, by_episode: bool):
    """``(carry, snapshots, k_ck)``: the learner's first carry (checked), the snapshot store with the
    initial weights taken, and the index of the next transition checkpoint."""
    theta0 = _initial("w0", inp.w0, B, F)
    try:
        carry = init(theta0.copy(), np.zeros((B, F)))
    except Exception as exc:  # noqa: BLE001
        raise fault(learner.name, "its init raised", exc) from exc
    _check_carry(learner, carry, B, F, "its init")
    snaps = _Snapshots(learner, inp, carry, theta0, ck.size)
    snaps.take(carry, 0)
    k_ck = 0
    if not by_episode:
        k_ck = 1 if ck[0] == 0 else 0
        if ck[0] != 0:
            snaps.W[:, 0] = np.nan  # overwritten at the first checkpoint
    return carry, snaps, k_ck


def drive_steps(learner: Learner, inp: LearnerInput) -> LearnerOutput:
    """The general path: ``learner``'s step over every transition of every row (module docstring)."""
    stream, rows, B = inp.stream, inp.rows, inp.n_rows
    T, E = stream.shape[1], stream.n_episodes
    F, chunk_of = _feature_source(stream, inp.features, rows)
    init, step, wanted = _factory(learner, inp)
    by_episode = inp.checkpoints is None
    ck = np.arange(E + 1) if by_episode else inp.checkpoints
    carry, snaps, k_ck = _start(learner, inp, init, B, F, ck, by_episode)
    D = stream.discounts if stream.discounts is not None else inp.gamma * ~stream.terminated
    second_of = _second_source(stream, inp.features, rows, inp.gamma) if wanted & set(SECOND_SAMPLE_KEYWORDS) else None
    done = np.zeros(B, dtype=np.int64)   # the episodes each row has finished
    chunk = int(max(1, min(250, 2**22 // max(1, B * F))))
    records = _Records(learner.name, T, B, chunk)
    alive = np.ones(B, dtype=bool)
    want_t, every = "t" in wanted, inp.check_every
    with np.errstate(over="ignore", invalid="ignore"):
        for t0 in range(0, T, chunk):
            c = _chunk(stream, D, chunk_of, t0, min(T, t0 + chunk), rows, wanted, second_of)
            keywords = _keyword_rows(c, wanted)
            ends = {int(j): np.flatnonzero(c.last[j]) for j in np.flatnonzero(c.ends)} if by_episode else {}
            X, Xn, R, Dc, start, valid = c.X, c.Xn, c.R, c.D, c.start, c.valid
            for j in range(R.shape[0]):
                t = t0 + j
                kw = {name: a[j] for name, a in keywords}
                if want_t:
                    kw["t"] = t
                try:
                    carry = step(carry, X[j], R[j], Dc[j], Xn[j], start[j], valid[j] & alive, **kw)
                except Exception as exc:  # noqa: BLE001
                    raise fault(learner.name, "its step raised", exc, f" at transition {t}") from exc
                if t == 0 or carry is None:
                    _check_carry(learner, carry, B, F, f"its step (transition {t})")
                records.keep(carry, j)
                if by_episode:
                    ending = ends.get(j)
                    if ending is not None:      # snapshot the rows whose episode ends at this step
                        snaps.take(carry, done[ending] + 1, ending)
                        done[ending] += 1
                    if (t + 1) % every == 0 or t + 1 == T:
                        _check_episodes(snaps, carry, c, j, done, alive, E)
                else:
                    k_ck = _check_transitions(snaps, carry, ck, k_ck, t, alive)
            records.end_chunk(t0, valid)
    extras = {"omega": snaps.Om} if snaps.has_omega else {}
    extras.update(records.out)
    return LearnerOutput(snaps.W, snaps.monitor.diverged_at, extras, checkpoints=None if by_episode else ck,
                         unit="episodes" if by_episode else "transitions")


class _Records:
    """The steps' ``carry.record`` values (``(B, T)`` each, 0 on padding), kept in a ``(chunk, B)``
    block per name (time first) and written out, transposed, at the end of each chunk."""

    def __init__(self, learner: str, T: int, B: int, chunk: int):
        self.learner, self.T, self.B, self.chunk = learner, T, B, chunk
        self.out, self.block = {}, {}

    def keep(self, carry, j):
        """Keep the step's ``carry.record`` values (a dict of ``(B,)`` numbers) at step ``j`` of the chunk."""
        rec = getattr(carry, "record", None)
        if rec:
            if not isinstance(rec, dict):
                raise learner_fault(self.learner, f"its step's carry.record is a {type(rec).__name__}; expected a "
                                                  f"dict of ({self.B},) arrays")
            for name, v in rec.items():
                block = self.block.get(name)
                if block is None:
                    block = self._new(name, v)
                block[j] = v

    def _new(self, name, v):
        if np.shape(v) not in ((self.B,), ()) or np.asarray(v).dtype.kind not in "biuf":
            raise learner_fault(self.learner, f"its step's carry.record[{name!r}] has shape {np.shape(v)}; "
                                              f"expected ({self.B},) numbers")
        self.out[name] = np.zeros((self.B, self.T))
        self.block[name] = np.zeros((self.chunk, self.B))
        return self.block[name]

    def end_chunk(self, t0, valid):
        """Write the chunk's blocks out (0 on padding, ``valid (n, B)``) and clear them."""
        n = valid.shape[0]
        for name, block in self.block.items():
            b = block[:n]
            b[~valid] = 0.0
            self.out[name][:, t0:t0 + n] = b.T
            b[...] = 0.0


def _check_episodes(snaps, carry, c, j, done, alive, E):
    """The divergence rule at step ``j``: a bad row is frozen at its first bad episode snapshot."""
    bad = snaps.bad(carry)
    for b in np.flatnonzero(bad):   # cur: the episode of step t (the last one past the end)
        cur = int(done[b] - c.last[j, b]) if c.valid[j, b] else E - 1
        jj = restore_point(snaps.bad_snapshots(b, cur))
        snaps.freeze(carry, b, jj, jj - 1, True)
    alive &= ~bad


def _check_transitions(snaps, carry, ck, k_ck, t, alive) -> int:
    """At each transition checkpoint reached after step ``t``: the rule, then the snapshot."""
    while k_ck < ck.size and ck[k_ck] == t + 1:
        bad = snaps.bad(carry)
        for b in np.flatnonzero(bad):
            snaps.freeze(carry, b, k_ck, t + 1, False)
        alive &= ~bad
        snaps.take(carry, k_ck)
        k_ck += 1
    return k_ck


# ---- linear-trace learners stacked in one batch -------------------------------------------------------------
def run_stacked(parts, stream: TransitionStream, features=None, *, gamma: float | None = None, rows=None,
                records: bool = False, on_divergence: str = DEFAULT_POLICY, check_every: int = 16) -> LearnerOutput:
    """Several linear-trace learners (``Learner.trace``: PTD, ETD(lambda), TD(lambda) with a
    state-dependent lambda) in one lock-step batch, by the step path.

    ``parts``: a list of ``(method, hyper, n_rows)`` covering the learner rows in order (``hyper``
    as for ``run``, per-row values for that part's rows); ``rows``: the stream row of each learner
    row; ``features``: None for the stream's per-visit features, or a ``(n_states + 1, F)`` table.
    Each row computes exactly what ``run`` of its method computes on that row alone (the trace rules
    of ``learners.traces``, one ``trace_td_step`` for all rows). Returns the ``LearnerOutput`` of
    all rows; with ``records``, a learner's per-step records (ETD's ``emphasis``), 0 on the others'.
    """
    if not isinstance(stream, TransitionStream):
        raise TypeError(f"stream must be a TransitionStream, got {type(stream).__name__}")
    if not parts:
        raise ValueError("parts must hold at least one (method, hyper, n_rows)")
    learners = [get_learner(m) for m, _, _ in parts]
    plain = [lr.name for lr in learners if lr.trace is None]
    if plain:
        traced = [n for n in LEARNERS if LEARNERS[n].trace is not None]
        raise ValueError(f"run_stacked takes linear-trace learners ({','.join(traced)}), got {plain[0]!r}")
    for lr, (_, h, _) in zip(learners, parts):
        _check_given(lr, h)
    sizes = [n for _, _, n in parts]
    rows = check_rows(rows, stream.shape[0])
    n_rows = stream.shape[0] if rows is None else rows.size
    if any(isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1 for n in sizes) \
            or sum(sizes) != n_rows:
        raise ValueError(f"the parts' row counts must be positive and sum to the {n_rows} learner rows, "
                         f"got {sizes}")
    built = [(lr.trace, step_hyper(lr, {**lr.defaults, **h}, int(n), stream.n_states), int(n))
             for lr, (_, h, n) in zip(learners, parts)]
    group = Learner("+".join(dict.fromkeys(lr.name for lr in learners)), "stacked linear-trace learners",
                    stream=stacked_trace(built, records=records))
    g = check_scalar("gamma", stream.gamma if gamma is None else gamma, 0.0, 1.0)
    inp = LearnerInput(group.name, stream, features, g, {}, rows, None, 0.0, on_divergence, check_every)
    check_policy(on_divergence)
    return drive_steps(group, inp)
