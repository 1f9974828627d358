"""Importing a user's plugin: a module (``pkg.mod``) or a ``.py`` file, once per process.

A plugin registers learners (``rvf_tabular.learners.register_learner``) or deep algorithms
(``rvf_tabular.deep.algos.register_critic`` / ``register_algorithm``) when it is imported; each
registry's ``load_plugin`` (the learners' is here) calls ``import_plugin`` and then looks at what the
import added. Every failure is one line (``PluginError``), whatever the plugin raised or printed.
"""
from __future__ import annotations

import importlib
import importlib.util
import sys
from pathlib import Path

from .registry import _ORIGINS, LEARNERS, is_builtin

__all__ = ["PluginError", "import_plugin", "is_file_plugin", "load_plugin"]


class PluginError(ValueError):
    """A plugin that cannot be imported, registers nothing, or clashes with a name already taken."""


def is_file_plugin(source: str) -> bool:
    """True if ``source`` names a file (ends in .py, has a path separator, or exists), not a module."""
    return source.endswith(".py") or "/" in source or Path(source).exists()


def _module_name(path: Path) -> str:
    """The ``sys.modules`` name of a file plugin: its stem plus a digest of its resolved path."""
    return f"rvf_plugin_{path.stem}_{abs(hash(str(path.resolve()))) % 10**8}"


def import_plugin(source: str):
    """Import ``source`` (a module name or a .py file) unless this process already has; returns
    ``(module, imported_now)``. PluginError (one line) if the file is missing or the import fails."""
    if not isinstance(source, str) or not source:
        raise PluginError(f"plugin must be a module name or a .py file, got {source!r}")
    try:
        if is_file_plugin(source):
            path = Path(source)
            if not path.is_file():
                raise PluginError(f"plugin {source!r}: no such file")
            name = _module_name(path)
            if name in sys.modules:
                return sys.modules[name], False
            spec = importlib.util.spec_from_file_location(name, path)
            if spec is None or spec.loader is None:
                raise PluginError(f"plugin {source!r}: not a Python file")
            module = importlib.util.module_from_spec(spec)
            module._rvf_source = source        # how it was given, for messages naming it
            sys.modules[name] = module
            try:
                spec.loader.exec_module(module)
            except BaseException:
                sys.modules.pop(name, None)
                raise
            return module, True
        already = source in sys.modules
        return importlib.import_module(source), not already
    except PluginError:
        raise
    except SystemExit as exc:
        raise PluginError(f"plugin {source!r} exited while importing (status {exc.code})") from None
    except Exception as exc:  # noqa: BLE001  (any import-time failure is the plugin's, reported in one line)
        detail = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise PluginError(f"plugin {source!r} failed to import: {type(exc).__name__}"
                          + (f": {detail}" if detail else "")) from None


def load_plugin(source: str) -> list[str]:
    """Import a module (``pkg.mod``) or a ``.py`` file that calls ``register_learner``; return the names
    it registered. ``PluginError`` (one line) if it fails to import, registers nothing, or registers a
    name that is built in. A plugin imported before (by ``load_plugin`` or a plain import) gives the
    learners it registered that are still registered; a module and a file are held to the same rule:
    a plugin with none is refused."""
    before = dict(LEARNERS)
    try:
        module, fresh = import_plugin(source)
    except PluginError:
        _restore(before)
        raise
    if fresh:
        new = [k for k in LEARNERS if k not in before or LEARNERS[k] is not before[k]]
        clash = [k for k in new if is_builtin(k)]
        if clash:
            _restore(before)
            raise PluginError(f"plugin {source!r} registers {clash}, the name of a built-in method; choose another name")
    else:
        mine = [k for k, m in _ORIGINS.items() if m == module.__name__]
        new = [k for k in dict.fromkeys(list(getattr(module, "_rvf_registered", [])) + mine) if k in LEARNERS]
    if not new:
        again = "" if fresh else " (it was imported before, and no learner it registered is registered now)"
        raise PluginError(f"plugin {source!r} registers no learner{again}; call rvf_tabular.learners.register_learner")
    module.__dict__["_rvf_registered"] = new
    return new


def _restore(before: dict) -> None:
    LEARNERS.clear()
    LEARNERS.update(before)
