"""Method specs: ``name`` or ``name:key=value:key=value``, a registered learner with some settings
fixed, checked against the learner's declared settings and allowed values when it is parsed.

``method(spec)`` resolves a spec to a ``Method``: the learner, the settings fixed, the declared
``Variant`` it names (if any), and from them the one label, style, order and protocols every
experiment and report reads. ``EARLIER_NAMES`` (``registry``) maps the names of earlier versions onto
specs; ``resolve_alias`` says so once.
"""
from __future__ import annotations

import math
import sys
import zlib
from dataclasses import dataclass

from .registry import (EARLIER_NAMES, STYLE_CYCLE, Learner, Protocol, Style, Variant, fault, get_learner, style_of)
from .settings import check_settings

__all__ = ["Method", "method", "parse_method", "method_key", "method_label", "resolve_alias", "spec_value"]

_SAID: set = set()


def resolve_alias(text: str, *, context: str = "", note=None) -> str:
    """``text`` or, for an earlier name, the spec it now stands for, saying so once per name on
    stderr (or through ``note(message)``). ``context="tasks"``: the PTD comparison's ``td_lambda``
    (state-dependent lambda) is now ``td_lambda_sd``; ``td_lambda`` is TD(lambda) with one lambda."""
    new, meaning = EARLIER_NAMES.get(text, (None, None))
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


def spec_value(text: str):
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
    registered, every key one of its settings, given once, with a value it allows (``ValueError``
    naming what is allowed)."""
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
            raise ValueError(f"method {text!r}: {name} has no setting {key!r}; it has {sorted(learner.defaults)}")
        if key in fixed:
            raise ValueError(f"method {text!r}: {key!r} is given twice; give each setting once")
        fixed[key] = spec_value(val)
        if isinstance(fixed[key], float) and not math.isfinite(fixed[key]) and key in learner.allowed:
            try:                                         # 1e400 reads as inf: say what was written
                check_settings(text, learner.allowed, {key: fixed[key]})
            except ValueError as exc:
                raise ValueError(f"{exc} (written {val!r})") from None
    check_settings(text, learner.allowed, fixed)
    if learner.check is not None and fixed:
        try:
            learner.check({**learner.defaults, **fixed})
        except ValueError as exc:                    # the settings refused: a bad argument
            raise ValueError(f"method {text}: {exc}") from None
        except Exception as exc:  # noqa: BLE001      # the check itself broke: the learner's fault
            raise fault(name, "its check of the settings raised", exc) from exc
    return name, fixed


def method_key(name: str, fixed: dict) -> str:
    """The canonical spec of ``(name, fixed)``: ``name:key=value`` in the given order."""
    return ":".join([name] + [f"{k}={v}" for k, v in fixed.items()])


@dataclass(frozen=True)
class Method:
    """A resolved spec: the learner, the settings it fixes and the declared variant they name."""

    spec: str
    learner: Learner
    fixed: dict
    variant: Variant | None

    @property
    def name(self) -> str:
        """The learner's name."""
        return self.learner.name

    @property
    def label(self) -> str:
        """The variant's label, the learner's, or the learner's with the fixed settings."""
        if self.variant is not None:
            return self.variant.label
        return self.learner.label + "".join(f", {k}={v}" for k, v in self.fixed.items())

    @property
    def style(self) -> Style:
        """The variant's style, the learner's, or for other settings a dashed one of ``STYLE_CYCLE``."""
        if self.variant is not None and self.variant.style is not None:
            return self.variant.style
        base = style_of(self.learner)
        if not self.fixed or self.variant is not None:
            return base
        return Style(STYLE_CYCLE[zlib.crc32(self.spec.encode()) % len(STYLE_CYCLE)], base.marker, "--")

    @property
    def order(self) -> tuple:
        """The sort key of tables: the learner's order, then its declared variants in order."""
        names = [v.settings for v in self.learner.variants.values()]
        return (self.learner.order or 0, 1 + names.index(self.fixed) if self.fixed in names else
                (0 if not self.fixed else len(names) + 1), self.spec)

    def protocol(self, experiment: str) -> Protocol:
        """How ``experiment`` uses this method: the variant's protocol, else the learner's, else none."""
        if self.variant is not None and experiment in self.variant.protocols:
            return self.variant.protocols[experiment]
        return self.learner.protocols.get(experiment, Protocol())

    def grid(self, experiment: str | None = None) -> dict:
        """The settings searched in ``experiment`` (its protocol's grid, or the learner's own), less
        the ones the spec fixes."""
        p = self.protocol(experiment) if experiment else Protocol()
        grid = self.learner.grid if p.grid is None else dict(p.grid)
        return {k: v for k, v in grid.items() if k not in self.fixed}


def method(spec: str) -> Method:
    """The ``Method`` a spec names (``parse_method``'s checks); its ``spec`` is canonical."""
    name, fixed = parse_method(spec)
    learner = get_learner(name)
    return Method(method_key(name, fixed), learner, fixed, learner.variant(fixed) if fixed else None)


def method_label(spec: str) -> str:
    """Plain-text label of a spec (``Method.label``)."""
    return method(spec).label
