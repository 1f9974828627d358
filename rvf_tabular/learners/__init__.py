"""The learners: the registry of every policy-evaluation method, method specs, plugins, the driver
and the families of learners (``registry`` documents the protocol)."""
from .registry import (ALIASES, DEFAULT_GRID, LEARNERS, PREDICTS, Learner, LearnerOutput, PluginError,
                       get_learner, learner_names, load_plugin, method_key, method_label, parse_method,
                       register_learner, resolve_alias, run_episodes, run_stacked, run_stream, search_grid)

__all__ = ["Learner", "LearnerOutput", "LEARNERS", "ALIASES", "register_learner", "get_learner", "learner_names",
           "run_episodes", "run_stream", "run_stacked", "PREDICTS", "DEFAULT_GRID", "search_grid", "parse_method",
           "method_key", "method_label", "load_plugin", "PluginError", "resolve_alias"]
