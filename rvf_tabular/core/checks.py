"""Checks of array arguments shared by every layer: one-line ``ValueError`` naming the argument and
what is allowed, and the checked value back in the form the callers compute with."""
from __future__ import annotations

import numpy as np

__all__ = ["numbers", "check_scalar", "check_int", "check_rate", "check_features", "state_table", "PER_STATE_UPPER"]

#: the largest value each per-state parameter may take (None: no upper limit)
PER_STATE_UPPER = {"beta": 1.0, "lam": 1.0, "interest": None}


def numbers(name: str, value) -> np.ndarray:
    """``value`` as a float array; strings, None, booleans and non-numbers are one ``ValueError`` naming ``name``."""
    bad = value is None or isinstance(value, (str, bytes, bool, np.bool_))
    if not bad:
        try:
            arr = np.asarray(value)
        except (TypeError, ValueError):
            bad = True
        else:
            bad = arr.dtype.kind not in "iuf"
    if bad:
        raise ValueError(f"{name} must be a number or an array of numbers, got {value!r:.60}")
    return arr.astype(np.float64)


def check_scalar(name: str, value, lo: float, hi: float | None = None, *, open_interval: bool = False) -> float:
    """A finite number in ``[lo, hi]`` (``open_interval``: in ``(lo, hi)``); one ``ValueError`` naming
    ``name`` otherwise."""
    arr = numbers(name, value)
    if arr.ndim != 0 or not np.isfinite(arr) or (arr <= lo if open_interval else arr < lo) \
            or (hi is not None and (arr >= hi if open_interval else arr > hi)):
        if hi is None:
            allowed = f"> {lo:g}" if open_interval else f">= {lo:g}"
        else:
            allowed = f"in ({lo:g}, {hi:g})" if open_interval else f"in [{lo:g}, {hi:g}]"
        raise ValueError(f"{name} must be a number {allowed}, got {value!r:.60}")
    return float(arr)


def check_int(name: str, value, lo: int | None = None, hi: int | None = None) -> int:
    """An integer (a Python or NumPy integer, not a bool) in ``[lo, hi]`` (either bound may be None);
    one ``ValueError`` naming ``name`` and what is allowed otherwise."""
    ok = isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
    if not ok or (lo is not None and value < lo) or (hi is not None and value > hi):
        if lo is not None and hi is not None:
            allowed = f"in [{lo}, {hi}]"
        else:
            allowed = f">= {lo}" if lo is not None else (f"<= {hi}" if hi is not None else "")
        raise ValueError(f"{name} must be an integer {allowed}".rstrip() + f", got {value!r:.60}")
    return int(value)


def check_rate(name: str, value, batch: int, upper: float | None = None) -> np.ndarray:
    """Validate a step size / trace parameter (scalar or ``(batch,)``); return it as ``(batch,)``."""
    arr = numbers(name, value)
    if arr.ndim > 1 or (arr.ndim == 1 and arr.shape[0] != batch):
        raise ValueError(f"{name} must be a scalar or have shape ({batch},), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0.0) or (upper is not None and np.any(arr > upper)):
        allowed = f"[0, {upper}]" if upper is not None else ">= 0"
        raise ValueError(f"{name} must be {allowed}, got {value!r}")
    return np.broadcast_to(arr, (batch,)).copy()


def check_features(name: str, phi, n_states: int) -> np.ndarray:
    """A finite ``(n_states + 1, F)`` feature table with ``F >= 1`` and a zero last row (terminal)."""
    arr = np.asarray(phi, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[0] != n_states + 1 or arr.shape[1] < 1:
        raise ValueError(f"{name} must have shape (n_states + 1, F) = ({n_states + 1}, F) with F >= 1, "
                         f"got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        rows = sorted(set(np.nonzero(~np.isfinite(arr))[0].tolist()))
        raise ValueError(f"{name} must be finite, got NaN or inf in rows {rows[:5]}")
    if np.any(arr[-1] != 0.0):
        raise ValueError(f"{name}'s last row (the terminal state) must be all zeros, got {arr[-1].tolist()[:5]}")
    return arr


def state_table(name: str, value, batch: int, n_states: int, upper: float | None = 1.0) -> np.ndarray:
    """A per-state parameter as a ``(batch, n_states + 1)`` table (last column, the terminal / padding
    state, 0). ``value``: scalar, ``(n_states,)``, ``(batch, n_states)`` or ``(batch, 1)`` (one constant
    per row), finite, >= 0, <= ``upper``."""
    arr = numbers(name, value)
    if arr.shape not in ((), (n_states,), (batch, n_states), (batch, 1)):
        raise ValueError(f"{name} must be a scalar, shape ({n_states},), ({batch}, {n_states}) or ({batch}, 1), "
                         f"got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0) or (upper is not None and np.any(arr > upper)):
        allowed = f"[0, {upper:g}]" if upper is not None else ">= 0"
        raise ValueError(f"{name} must hold values in {allowed}, got {np.asarray(value).tolist()!r}")
    out = np.zeros((batch, n_states + 1))
    out[:, :n_states] = np.broadcast_to(arr, (batch, n_states))
    return out
