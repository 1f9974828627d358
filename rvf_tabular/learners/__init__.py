"""The learners: one registry record per method (``registry``), method specs (``specs``), allowed
settings (``settings``), plugins (``plugins``), the one driver and its input (``driver``, ``inputs``),
and the families: ``td`` (TD(0), TD(lambda), true online, the offline lambda-return), ``index`` (their
one-hot kernel), ``rtd`` (Recurrent TD), ``gru``, ``traces`` (PTD, ETD, state-dependent TD(lambda)),
``lstd``; ``builtin`` registers them."""
from .builtin import register_builtins
from .driver import run, run_stacked
from .inputs import LearnerInput
from .output import LearnerOutput
from .plugins import PluginError, load_plugin
from .registry import (DEFAULT_GRID, EARLIER_NAMES, LEARNERS, PREDICTS, Kernel, Learner, LearnerError, Protocol, Style,
                       Variant, episode_kernel, get_learner, is_builtin, learner_names, register_learner, style_of)
from .specs import Method, method, method_key, method_label, parse_method, resolve_alias

register_builtins()

__all__ = ["Learner", "Style", "Protocol", "Variant", "Kernel", "episode_kernel", "LearnerInput", "LearnerOutput", "LEARNERS",
           "EARLIER_NAMES", "register_learner", "get_learner", "learner_names", "is_builtin", "style_of", "run",
           "run_stacked", "PREDICTS", "DEFAULT_GRID", "parse_method", "method", "Method", "method_key",
           "method_label", "load_plugin", "PluginError", "LearnerError", "resolve_alias"]
