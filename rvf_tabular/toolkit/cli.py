"""Shared command-line plumbing: an argparse parser whose errors are one line and exit status 2,
argparse types for the usual ranges, list flags of one comma-separated word (``CommaList``), checks
of name and value lists (no empty name, none twice), and ``--debug``: a learner, plugin or env that
breaks while a command runs is one line and exit status 1 (``one_line_errors``, ``report_failure``),
or its traceback."""
from __future__ import annotations

import argparse
import functools
import math
import os
import sys
import tempfile
import traceback
from pathlib import Path

from ..learners import EARLIER_NAMES, LEARNERS, LearnerError, learner_names, method_key, parse_method, resolve_alias
from ..learners import settings as st
from ..learners.plugins import PluginError, is_file_plugin, load_plugin

__all__ = ["add_plugin_argument", "load_plugins", "plugin_sources", "clock_text", "OneLineParser", "CommaList", "add_debug_argument",
           "report_failure", "finite_float",
           "nonnegative_float", "unit_float", "positive_int", "nonnegative_int", "int_in", "name_list",
           "check_names", "check_distinct", "check_out_dir", "out_dir_problem", "parse_methods",
           "check_methods", "note_aliases", "setting_flag", "one_line_errors", "run_main", "EXIT_STATUS", "DEBUG_HELP"]

#: the exit statuses of every experiment, for its --help
EXIT_STATUS = ("exit status: 0 when the run is done; 1 when a learner or plugin broke its contract while it "
               "ran (one line naming it; --debug shows the traceback); 2 for a bad argument")
DEBUG_HELP = ("show the traceback of an error raised while the run goes (a learner, plugin or env that breaks, "
              "a divergence) instead of one line naming it")


class _Formatter(argparse.RawDescriptionHelpFormatter):
    """The description as written; a ``CommaList`` flag shown with its one word (``--envs ENVS``)."""

    def _format_args(self, action, default_metavar):  # argparse API
        if isinstance(action, CommaList):
            return self._metavar_formatter(action, default_metavar)(1)[0]
        return super()._format_args(action, default_metavar)


class OneLineParser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` whose errors are a single stderr line and exit status 2.

    The stock ``error`` prints the multi-line usage first; here the usage stays on ``--help``, so a bad
    argument gives exactly ``prog: error: message (see --help)`` and no traceback.
    ``add_debug_argument(parser)`` adds ``--debug``, which ``one_line_errors`` reads. A ``CommaList``
    flag given as ``--flag=a b`` (its list continued after a space) is said to take commas too.
    """

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", _Formatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str):  # argparse API
        message = " ".join(str(message).split())
        sys.stderr.write(f"{self.prog}: error: {message} (see --help)\n")
        sys.exit(2)

    def parse_known_args(self, args=None, namespace=None):  # argparse API
        args = list(sys.argv[1:] if args is None else args)
        namespace, extras = super().parse_known_args(args, namespace)
        if extras:                         # "--flag=a b": argparse calls b unrecognised; say to use commas
            for i, word in enumerate(args[:-1]):
                flag, eq, value = word.partition("=")
                lists = [a for a in self._actions if isinstance(a, CommaList)
                         and any(s.startswith(flag) for s in a.option_strings)]
                if eq and flag.startswith("--") and len(lists) == 1 and args[i + 1] == extras[0]:
                    rest = []
                    for w in args[i + 1:]:
                        if w not in extras or w.startswith("-"):
                            break
                        rest.append(w)
                    lists[0].refuse(self, lists[0].option_strings[0], [value, *rest])
        return namespace, extras


class CommaList(argparse.Action):
    """A list flag of one word, its items separated by commas (``--envs Hopper-v4,Walker2d-v4``): the
    value is the list of the items, each converted by ``item`` (a function such as ``float``, or an
    argparse type). A list separated by spaces is one line (``parser.error``, exit status 2) saying to
    use commas, as are an empty item (``a,,b``) and an item ``item`` refuses. Give ``default`` as a list.

        p.add_argument("--noises", action=CommaList, item=float, default=[0.0, 0.1], metavar="SIGMAS")
    """

    def __init__(self, option_strings, dest, item=str, **kwargs):
        kwargs["nargs"] = "+"             # argparse gathers the words; more than one is refused
        super().__init__(option_strings, dest, **kwargs)
        self.item = item

    @staticmethod
    def refuse(parser, flag: str, words) -> None:
        parser.error(f"argument {flag}: takes one comma-separated list (use commas, not spaces): "
                     f"{flag} {','.join(words)}")

    def __call__(self, parser, namespace, values, option_string=None):  # argparse API
        flag = option_string or self.option_strings[0]
        if len(values) > 1:
            self.refuse(parser, flag, values)
        text = values[0]
        items = [x.strip() for x in text.split(",")]
        if any(not x for x in items):
            parser.error(f"argument {flag}: expected items separated by single commas, got an empty item in {text!r}")
        out = []
        for x in items:
            try:
                out.append(self.item(x))
            except argparse.ArgumentTypeError as exc:           # the item type's own one-line message
                parser.error(f"argument {flag}: {exc}" + (f" (in {text!r})" if len(items) > 1 else ""))
            except (ValueError, TypeError):
                what = getattr(self.item, "__name__", "item")
                parser.error(f"argument {flag}: expected comma-separated items of type {what}, got {x!r} in {text!r}")
        setattr(namespace, self.dest, out)


def add_debug_argument(parser) -> None:
    """``--debug`` (once) on ``parser``: an error raised while the run goes shows its traceback."""
    if not any("--debug" in a.option_strings for a in parser._actions):
        parser.add_argument("--debug", action="store_true", help=DEBUG_HELP)


def report_failure(exc: BaseException, debug: bool = False) -> int:
    """A run that failed on its way (not a bad argument): its traceback on stderr with ``debug``, then
    one line ``error: message``; returns exit status 1."""
    if debug:
        traceback.print_exception(exc)
    print(f"error: {_one_line(exc)}", file=sys.stderr, flush=True)
    return 1


def _one_line(exc: BaseException) -> str:
    """An exception's message on one line (its type's name if it has none)."""
    return " ".join(str(exc).split()) or type(exc).__name__


def _debug_asked(argv) -> bool:
    """Whether ``argv`` asks for ``--debug`` (or an abbreviation argparse accepts for it)."""
    return any(a == "--debug" or (len(a) >= 5 and "--debug".startswith(a)) for a in argv
               if isinstance(a, str) and a.startswith("--"))


def _prog(main) -> str:
    module = main.__module__
    if module == "__main__":
        spec = getattr(sys.modules.get("__main__"), "__spec__", None)
        module = spec.name if spec is not None else os.path.basename(sys.argv[0])
    return f"python -m {module}"


def one_line_errors(main):
    """Decorate an experiment's ``main(argv=None) -> int``: a ``LearnerError`` (a learner that broke its
    contract: it raised, or returned something other than the protocol asks) or a ``PluginError``
    raised while it runs becomes one stderr line ``prog: error: message`` and exit status 1, unless
    ``argv`` holds ``--debug`` (``add_debug_argument``; ``add_plugin_argument`` adds it), which lets the exception through with its traceback. Bad arguments stay exit status 2 (the
    parser's)."""
    @functools.wraps(main)
    def wrapped(argv=None):
        args = list(sys.argv[1:] if argv is None else argv)
        try:
            return main(argv)
        except (LearnerError, PluginError) as exc:
            if _debug_asked(args):
                raise
            sys.stderr.write(f"{_prog(main)}: error: {_one_line(exc)} (--debug shows the traceback)\n")
            return 1
    return wrapped


def run_main(main, argv=None) -> int:
    """``one_line_errors(main)(argv)``: ``sys.exit(run_main(main))`` under ``if __name__ == "__main__"``."""
    return one_line_errors(main)(argv)


def clock_text(seconds: float, hours: bool = False) -> str:
    """A duration as ``M:SS``, or ``H:MM:SS`` from one hour on (always with ``hours=True``)."""
    s = int(round(seconds))
    if hours or s >= 3600:
        return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"
    return f"{s // 60}:{s % 60:02d}"


def _number(text: str, kind):
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {'an integer' if kind is int else 'a number'}, got {text!r}") from None
    if kind is float and not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def finite_float(text: str) -> float:
    """argparse type: a finite float."""
    return _number(text, float)


def nonnegative_float(text: str) -> float:
    """argparse type: a finite float >= 0."""
    return _at_least(text, float, 0)


def unit_float(text: str) -> float:
    """argparse type: a float in [0, 1]."""
    value = _number(text, float)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1], got {text!r}")
    return value


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    return _at_least(text, int, 1)


def nonnegative_int(text: str) -> int:
    """argparse type: an integer >= 0."""
    return _at_least(text, int, 0)


def _at_least(text: str, kind, lo):
    """``text`` as a ``kind`` (int or finite float) >= ``lo``; the error quotes an integer's value and a
    float's text, as the flags always have."""
    value = _number(text, kind)
    if value < lo:
        what = "an integer" if kind is int else "a number"
        raise argparse.ArgumentTypeError(f"expected {what} >= {lo}, got {value if kind is int else repr(text)}")
    return value


def int_in(lo: int, hi: int):
    """argparse type factory: an integer in [lo, hi] (the bound keeps arrays to a size that fits)."""
    def parse(text: str) -> int:
        value = _number(text, int)
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"expected an integer in [{lo}, {hi}], got {text!r}")
        return value
    parse.__name__ = f"integer in [{lo}, {hi}]"
    return parse


def check_names(names, allowed, what: str = "names", sep: str = ",") -> list:
    """``names`` as a list, checked: no empty name, each one of ``allowed``, none twice (``sep`` joins
    them in a message: "," for a comma-separated flag, " " for an ``nargs`` one).

    Raises ``argparse.ArgumentTypeError`` with a one-line message (the caller names the flag: argparse
    does so for a ``type``, ``parser.error(f"argument --x: {exc}")`` otherwise).
    """
    names = list(names)
    if not names:
        raise argparse.ArgumentTypeError(f"expected at least one of the {what} ({','.join(allowed)})")
    if any(not n for n in names):
        how = " separated by single commas" if sep == "," else ""
        raise argparse.ArgumentTypeError(f"expected {what}{how}, got an empty name in {sep.join(names)!r}")
    bad = [n for n in names if n not in allowed]
    if bad:
        raise argparse.ArgumentTypeError(f"expected {what} from {sep.join(allowed)}, got {bad[0]!r}")
    dup = next((n for i, n in enumerate(names) if n in names[:i]), None)
    if dup is not None:
        raise argparse.ArgumentTypeError(f"{dup!r} is listed more than once: each of the {what} may appear once")
    return names


def name_list(allowed, aliases=None, what: str = "names"):
    """argparse type factory: a comma-separated list of distinct names from ``allowed`` (e.g. the
    ``--methods`` of an experiment), returned as a list.

    Spaces around a name are dropped; ``aliases`` maps earlier names to their current one before the
    check (so ``rtd0,rtd`` is one method twice). An empty name (``td0,,rtd``), an unknown name or a
    name given twice is a one-line error naming the flag.
    """
    aliases = dict(aliases or {})

    def parse(text: str) -> list:   # ``allowed`` is read now: a registry may have grown since the factory call
        names = [n.strip() for n in str(text).split(",")]
        return check_names([aliases.get(n, n) for n in names], tuple(allowed), what)
    parse.__name__ = f"comma-separated {what}"
    return parse


def check_distinct(parser, flag: str, values) -> list:
    """``values`` (of an ``nargs`` flag) as a list, or ``parser.error`` (one line, exit 2) naming ``flag``
    and the first value given more than once."""
    values = list(values)
    dup = next((v for i, v in enumerate(values) if v in values[:i]), None)
    if dup is not None:
        parser.error(f"argument {flag}: {dup!r} is listed more than once: each value may appear once")
    return values


def out_dir_problem(out, flag: str = "--out") -> str | None:
    """Why ``out`` cannot hold a run's results, as one line naming ``flag``, or None when it is, or
    could be created as, a folder this process can write into (it is created, and a file written
    and removed in it, to find out)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        return f"{flag} {out} exists and is not a folder"
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=out, prefix=".write-test.")
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        return f"{flag} {out} is not a writable folder: {exc.strerror or exc}"
    return None


def check_out_dir(parser, out, flag: str = "--out") -> Path:
    """Fail fast, before any computation (one line, exit 2 through ``parser.error``), unless ``out`` is,
    or can be created as, a folder this process can write into (``out_dir_problem``); returns it as a
    ``Path``."""
    problem = out_dir_problem(out, flag)
    if problem:
        parser.error(problem)
    return Path(out)


def add_plugin_argument(parser) -> None:
    """``--plugin MODULE_OR_FILE`` (repeatable), the same in every experiment, and ``--debug`` (a
    plugin's error with its traceback; ``OneLineParser.add_debug_argument``)."""
    parser.add_argument("--plugin", action="append", default=[], metavar="MODULE_OR_FILE",
                        help="import a Python module or .py file that registers learners "
                             "(rvf_tabular.learners.register_learner); their names then work in --methods "
                             "(repeatable)")
    if isinstance(parser, OneLineParser):
        add_debug_argument(parser)


def load_plugins(parser, plugins, load=None) -> list:
    """Load each ``--plugin`` with ``load`` (default ``learners.load_plugin``; the deep experiments pass
    ``deep.algos.load_plugin``); a failure is the parser's one-line error (exit 2). Returns the names
    the plugins registered."""
    load = load_plugin if load is None else load
    names = []
    for p in plugins or []:
        try:
            names += list(load(p))
        except PluginError as exc:
            parser.error(f"--plugin: {exc}")
    return names


def plugin_sources(plugins) -> list[str]:
    """The ``--plugin`` values as a job's worker loads them: a file by its absolute path (a worker may
    start in another folder), a module by its name."""
    return [str(Path(p).resolve()) if is_file_plugin(p) else p for p in plugins or []]


def check_methods(items, allowed, *, what: str = "methods", sep: str = ",",
                  why: str = "it has no step factory or kernel for it") -> list[str]:
    """Method specs ``name[:key=value...]`` (``items``: a list of strings) of learners in ``allowed``,
    each checked against its learner's settings and allowed values (``learners.parse_method``).
    Returns the canonical specs (``learners.method_key``) in the given order, or raises
    ``argparse.ArgumentTypeError`` with one line (the caller names the flag). An empty name, an
    unknown name, a learner not in ``allowed`` (``why`` it cannot run here), a bad setting, or a method
    given twice is refused;
    twice means the same canonical spec: an earlier name and its current spec (``etd_fixed`` and
    ``etd:interest=fixed``), or the same settings in another order or spelling
    (``rtd:lam=0.9:view=offline`` and ``rtd:view=offline:lam=0.90``)."""
    allowed = list(allowed)
    items = [str(t).strip() for t in items]
    canonical, by_content = {}, {}
    for t in items:
        if not t or t in canonical:
            continue                                   # empty or repeated: check_names says so below
        spec = EARLIER_NAMES[t][0] if t in EARLIER_NAMES else t    # the note waits until the list is good
        name = spec.split(":")[0]
        if name not in allowed:
            if name in LEARNERS:
                raise argparse.ArgumentTypeError(
                    f"{name!r} cannot run on this experiment's data ({why}); {what} here: {sep.join(allowed)}")
            raise argparse.ArgumentTypeError(f"expected {what} from {sep.join(allowed)} (optionally name:key=value), "
                                             f"got {t!r}")
        try:
            name, fixed = parse_method(spec)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
        key = method_key(name, fixed)
        # the same settings in another order are the same method: map both to the first one's spec
        content = method_key(name, dict(sorted(fixed.items())))
        canonical[t] = by_content.setdefault(content, key)
    return check_names([canonical.get(t, t) for t in items], tuple(allowed) + tuple(canonical.values()), what, sep)


def parse_methods(parser, text, *, driver: str = "task", allowed=None, what: str = "methods") -> list[str]:
    """``--methods``: comma-separated specs ``name[:key=value...]`` (or a list of them, an ``nargs``
    flag) of learners that run on the experiment's data (``learner_names(driver)``, or ``allowed``;
    call it after ``load_plugins``, so a plugin's names are allowed), checked by ``check_methods``.
    Returns the canonical specs in the given order; ``note_aliases`` then says what earlier names now
    mean. A bad list is ``parser.error`` (one line, exit 2) before anything runs."""
    items, sep = (str(text).split(","), ",") if isinstance(text, str) else (list(text), " ")
    try:
        return check_methods(items, learner_names(driver) if allowed is None else allowed, what=what, sep=sep)
    except argparse.ArgumentTypeError as exc:
        parser.error(f"argument --methods: {exc}")


def note_aliases(text: str, *, context: str = "tasks") -> None:
    """Say once, on stderr, what each earlier name in ``--methods`` now means (``learners.resolve_alias``);
    call it when every argument has been checked, so that a bad argument is the only line."""
    for t in str(text).split(","):
        resolve_alias(t.strip(), context=context)


def setting_flag(kind) -> dict:
    """argparse keywords (``type``, ``choices`` or ``action``) for one setting of a learner, from its
    declared allowed values (``learners.settings``): a number in its range, an integer, a choice, a
    flag for a boolean."""
    inner = kind.kind if isinstance(kind, st.Optional) else kind
    if isinstance(inner, st.Boolean):
        return dict(action=argparse.BooleanOptionalAction)
    if isinstance(inner, st.Choice):
        return dict(choices=inner.values)
    if isinstance(inner, st.Integer):
        return dict(type=int_in(inner.lo if inner.lo is not None else -2**31, inner.hi if inner.hi is not None else 2**31))
    if isinstance(inner, st.Real):
        def parse(text):
            value = _number(text, float)
            if not inner.allows(value):
                raise argparse.ArgumentTypeError(f"expected {inner.describe()}, got {text!r}")
            return value
        parse.__name__ = inner.describe()
        return dict(type=parse)
    return dict(type=str)
