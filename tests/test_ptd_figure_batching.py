"""ptd_figure's job batches its work over the chain lengths (the paper-rate runs, the searches and the
searched methods' runs at their chosen settings); every number is that of each length run alone."""
from __future__ import annotations

import json

import numpy as np
import pytest

from rvf_tabular.toolkit import jobs

METHODS = ["ptd", "ortd", "rtd", "rtd:lam=0.9:view=offline"]
ARGS = dict(methods=METHODS, seeds=3, seed=4, search_seeds=2, search_seed=5, episodes=6)


def floats(cells):
    """Every number of the cells, in order (json: the job returns plain lists and dicts)."""
    out = []

    def walk(o):
        if isinstance(o, dict):
            for k in sorted(o):
                walk(o[k])
        elif isinstance(o, (list, tuple)):
            for v in o:
                walk(v)
        elif isinstance(o, (int, float)) and not isinstance(o, bool):
            out.append(float(o))
    walk(json.loads(json.dumps(cells, default=lambda a: np.asarray(a).tolist())))
    return np.array(out)


@pytest.mark.bitwise
def test_ptd_figure_job_over_lengths_gives_each_length_alone(monkeypatch):
    batched = []
    real = jobs.run_task_batch

    def counting(items, method, **kw):
        batched.append((method if isinstance(method, str) else tuple(method), len(items)))
        return real(items, method, **kw)
    monkeypatch.setattr(jobs, "run_task_batch", counting)
    together = jobs.ptd_figure_job("ychain", [3, 5], **ARGS)
    assert ("ortd", 2) in batched or ("rtd", 2) in batched        # a searched method ran both lengths at once
    alone = [jobs.ptd_figure_job("ychain", [n], **ARGS)[0] for n in (3, 5)]
    a, b = floats(together), floats(alone)
    assert a.size == b.size and a.size > 100
    np.testing.assert_array_equal(a.view(np.int64), b.view(np.int64))
