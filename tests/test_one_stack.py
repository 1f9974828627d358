"""One registry, one stream type, one step driver, one divergence rule, and your own learner from the
command line in every experiment."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rvf_tabular import LEARNERS, evaluate
from rvf_tabular.processes.envs import random_walk
from rvf_tabular.learners import Learner, episode_kernel, learner_names, register_learner
from rvf_tabular.processes.tasks import make_task
from rvf_tabular.learners import LearnerError, LearnerOutput

ROOT = Path(__file__).resolve().parents[1]
MC = str(ROOT / "examples" / "every_visit_mc.py")

LAMBDA_PLUGIN = '''
import numpy as np
from dataclasses import dataclass
from rvf_tabular.learners import Learner, register_learner
from rvf_tabular.learners.td import td_lambda_step

@dataclass
class C:
    theta: np.ndarray
    z: np.ndarray

def steps(hyper, B, gamma):
    alpha, decay = hyper["alpha"], gamma * hyper["lam"]
    def step(c, x, r, d, xn, start, active):
        z = np.where(start[:, None], 0.0, c.z)
        c.theta, c.z = td_lambda_step(c.theta, z, x, r, d, xn, alpha, decay, active)
        return c
    return (lambda th, om: C(th, np.zeros_like(th))), step

register_learner(Learner("my_td_lambda", "my TD(lambda)", stream=steps, defaults={"alpha": 0.1, "lam": 0.9},
                         stream_hyper=("alpha", "lam")))
'''


def test_grep_finds_one_learner_table_and_one_stream_type():
    for path in list((ROOT / "rvf_tabular").rglob("*.py")) + list((ROOT / "experiments").glob("*.py")):
        text = path.read_text()
        assert "class FeatureStreams" not in text and "peers.LEARNERS" not in text, path
        if path != ROOT / "rvf_tabular" / "learners" / "registry.py":
            assert "LEARNERS = {" not in text and "LEARNERS: dict" not in text, path
    assert not (ROOT / "rvf_tabular" / "linear" / "learners.py").exists()


@pytest.mark.parametrize("name", learner_names("task") + ["etd:interest=fixed", "rtd:lam=0.9:view=offline",
                                                          "ortd:lam=0.9:view=offline"])
def test_evaluate_and_the_suite_give_the_same_final_errors(name, tmp_path):
    from experiments import suite
    assert suite.main(["--tasks", "ychain:5", "--methods", name, "--seeds", "3", "--search-seeds", "2",
                       "--episodes", "6", "--out", str(tmp_path)]) == 0
    row = json.loads((tmp_path / "results.json").read_text())["rows"][0]
    task = make_task("ychain", 5)
    res = evaluate(task, name, seeds=3, seed=0, episodes=6, on_divergence="mark", **row["hyper"])
    ok = res.diverged_at < 0
    final = res.rms_error(states=list(task.observed))[ok, -1] ** 2
    assert row["seeds"] == int(ok.sum())
    np.testing.assert_allclose(final.mean(), row["final_mean"], rtol=1e-10, err_msg=name)


def test_the_mc_example_is_a_plugin_of_the_suite_from_a_fresh_shell(tmp_path):
    cmd = [sys.executable, "-m", "experiments.suite", "--plugin", "examples/every_visit_mc.py", "--methods",
           "mc,ptd,rtd", "--tasks", "ychain:5", "--seeds", "3", "--out", str(tmp_path)]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "| ychain:5 | every-visit MC |" in proc.stdout
    rows = json.loads((tmp_path / "results.json").read_text())["rows"]
    mc = next(r for r in rows if r["method"] == "mc")
    assert mc["seeds"] == 3 and mc["final_mean"] is not None and "alpha" in mc["hyper"]
    assert "mc" in json.loads((tmp_path / "results.json").read_text())["searches"]["ychain:5"]


def test_every_visit_mc_is_the_offline_monte_carlo_update(clean_registry):
    import importlib.util
    from rvf_tabular.learners import run
    from rvf_tabular.processes.sampling import sample_episodes, seed_streams
    spec = importlib.util.spec_from_file_location("rvf_plugin_mc_test", MC)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["rvf_plugin_mc_test"] = mod
    spec.loader.exec_module(mod)
    mdp = random_walk(5)
    ep, phi = sample_episodes(mdp, seed_streams(0, 2), 40), mdp.one_hot_features()
    out = run("mc", ep.as_streams(), phi, gamma=mdp.gamma, alpha=0.02)
    for b in range(2):                       # w <- w + alpha sum_t (G_t - w . x_t) x_t once per episode
        w = np.zeros(5)
        for e in range(40):
            L = ep.lengths[b, e]
            S, G = ep.states[b, e, :L], np.cumsum(ep.rewards[b, e, :L][::-1])[::-1]
            w = w + 0.02 * sum((G[t] - w[S[t]]) * phi[S[t]] for t in range(L))
            np.testing.assert_allclose(out.weights[b, e + 1], w, atol=1e-12)
    res = evaluate(mdp, "mc", episodes=1000, seeds=4, alpha=0.002)
    assert res.rms_error()[:, -1].max() < 0.12 and res.rms_error()[:, 0].min() > 0.3


@pytest.mark.parametrize("module,args", [
    ("ychain", ["--seeds", "2", "--episodes", "3", "--methods", "td0,mc", "--no-plot"]),
    ("ptd_figure", ["--tasks", "ychain", "--lengths", "5", "--methods", "ptd,mc", "--seeds", "2",
                    "--search-seeds", "2", "--episodes", "4"]),
    ("suite", ["--tasks", "ychain:5", "--methods", "mc", "--seeds", "2", "--search-seeds", "2", "--episodes", "4"]),
    ("cartpole", ["--samples", "2", "--transitions", "100", "--gt-states", "20", "--rollouts", "5",
                  "--eval-every", "50", "--vbeta-every", "100", "--features", "fourier", "--order", "1",
                  "--methods", "td0,mc"]),
    ("cartpole_po", ["--samples", "2", "--transitions", "100", "--gt-states", "20", "--rollouts", "5",
                     "--features", "fourier", "--window", "4", "--noises", "0.3", "--methods", "td0,mc"]),
])
def test_plugin_works_in_every_experiment(module, args, tmp_path, clean_registry):
    import importlib
    mod = importlib.import_module(f"experiments.{module}")
    assert mod.main(["--plugin", MC] + args + ["--out", str(tmp_path)]) == 0
    text = json.dumps(json.loads((tmp_path / "results.json").read_text()))
    assert '"mc' in text


def test_plugin_works_in_the_random_walk(tmp_path, clean_registry):
    from experiments import random_walk as rw
    plugin = tmp_path / "my_td.py"
    plugin.write_text(LAMBDA_PLUGIN)
    assert rw.main(["--plugin", str(plugin), "--methods", "my_td_lambda", "--runs", "2", "--alphas", "3",
                    "--lambdas", "0", "0.9", "--episodes", "3", "--out", str(tmp_path / "rw")]) == 0
    res = json.loads((tmp_path / "rw" / "results.json").read_text())
    assert "my_td_lambda" in json.dumps(res)


@pytest.mark.parametrize("body,message", [
    ("raise ImportError('no such thing')", "failed to import: ImportError: no such thing"),
    ("x = 1", "registers no learner"),
    ("from rvf_tabular.learners import Learner, register_learner, LEARNERS\n"
     "register_learner(Learner('td0', 'mine', stream=LEARNERS['td0'].stream, defaults={'alpha': 0.1}), replace=True)",
     "the name of a built-in method"),
])
def test_a_bad_plugin_is_a_one_line_error(body, message, tmp_path, capsys, clean_registry):
    from experiments import suite
    plugin = tmp_path / "bad.py"
    plugin.write_text(body + "\n")
    with pytest.raises(SystemExit) as exc:
        suite.main(["--plugin", str(plugin), "--out", str(tmp_path / "o")])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert LEARNERS["td0"].label == "TD(0)"                     # a clash leaves the built-in in place


def test_a_missing_plugin_file_or_module_is_a_one_line_error(tmp_path, capsys):
    from experiments import ychain
    for source in (str(tmp_path / "nope.py"), "no_such_module_xyz"):
        with pytest.raises(SystemExit) as exc:
            ychain.main(["--plugin", source, "--out", str(tmp_path / "o")])
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--plugin" in err[0]


def test_earlier_names_say_once_what_they_now_mean(tmp_path, capsys):
    from experiments import suite
    from rvf_tabular.learners import specs
    specs._SAID.discard("etd_fixed")
    for run in ("a", "b"):                       # twice in one process: the note comes the first time only
        assert suite.main(["--tasks", "ychain:5", "--methods", "etd_fixed", "--seeds", "2",
                           "--search-seeds", "2", "--episodes", "3", "--out", str(tmp_path / run)]) == 0
    err = capsys.readouterr().err
    assert err.count("note: 'etd_fixed' now means 'etd:interest=fixed'") == 1
    rows = json.loads((tmp_path / "b" / "results.json").read_text())["rows"]
    assert [r["method"] for r in rows] == ["etd:interest=fixed"]


def test_mark_catches_a_finite_blow_up_by_the_one_bound():
    mdp = random_walk(19)
    res = evaluate(mdp, "td_lambda", alpha=1.0, lam=1.0, episodes=100, seeds=10, on_divergence="mark")
    big = np.abs(res.values).max(axis=(1, 2)) > 1e3
    assert res.diverged_at.max() >= 0
    assert np.all(res.diverged_at[big] >= 0)           # no seed runs away unflagged
    ok = res.diverged_at < 0
    assert np.all(np.isfinite(res.rms_error()[ok]))


def _nan_learner(episodes, phi, w0=0.0, *, alpha=0.1, on_divergence="raise"):
    B, E, _ = episodes.shape
    return LearnerOutput(np.full((B, E + 1, phi.shape[1]), np.nan), np.full(B, -1))


def _wrong_shape(episodes, phi, w0=0.0, *, alpha=0.1, on_divergence="raise"):
    B, E, _ = episodes.shape
    return LearnerOutput(np.zeros((B, E + 1, phi.shape[1] + 2)), np.full(B, -1))


def test_nan_weights_are_flagged_and_a_wrong_shape_is_one_line(clean_registry):
    register_learner(Learner("nan_td", "NaN", kernels=(episode_kernel(_nan_learner),), defaults={"alpha": 0.1}))
    register_learner(Learner("wide_td", "wide", kernels=(episode_kernel(_wrong_shape),), defaults={"alpha": 0.1}))
    res = evaluate(random_walk(5), "nan_td", episodes=3, seeds=2, on_divergence="mark")
    assert np.all(res.diverged_at >= 0)
    with pytest.raises(LearnerError, match=r"learner 'wide_td' \(registered by [\w.]*test_one_stack\): returned "
                                           r"float64 weights of shape \(2, 4, 7\); expected \(2, K, 5\)"):
        evaluate(random_walk(5), "wide_td", episodes=3, seeds=2)


def test_rtd_lambda_forward_view_on_streams_is_the_episode_driver_s():
    from rvf_tabular.processes.envs import y_chain
    from rvf_tabular.learners import run
    from rvf_tabular.learners.rtd import ortd, rtd
    from rvf_tabular.processes.sampling import sample_episodes, seed_streams
    mdp = y_chain(0.9)
    ep, phi = sample_episodes(mdp, seed_streams(3, 3), 10), mdp.one_hot_features()
    for boot in ("v", "vbeta"):
        a = rtd(ep, phi, alpha=0.3, alpha_beta=0.5, lam=0.9, gamma=mdp.gamma, view="offline", bootstrap=boot)
        b = run("rtd", ep.as_streams(), phi, gamma=mdp.gamma, alpha=0.3, alpha_beta=0.5, lam=0.9,
                       view="offline", bootstrap=boot)
        np.testing.assert_array_equal(a.weights, b.weights)
        np.testing.assert_array_equal(a.extras["omega"], b.extras["omega"])
    beta_obs = np.linspace(0.2, 1.0, mdp.n_obs)
    a = ortd(ep, phi, alpha=0.3, lam=0.9, gamma=mdp.gamma, view="offline", beta=beta_obs)
    b = run("ortd", ep.as_streams(), phi, gamma=mdp.gamma, alpha=0.3, lam=0.9, view="offline",
                   beta=beta_obs[mdp.obs])
    np.testing.assert_array_equal(a.weights, b.weights)


def test_ptd_figure_has_rtd_lambda_rows_with_given_and_learned_beta(tmp_path):
    from experiments import ptd_figure
    specs = "ortd:lam=0.9:view=offline,rtd:lam=0.9:view=offline"
    assert ptd_figure.main(["--tasks", "ychain,elevator", "--lengths", "5", "--methods", specs, "--seeds", "2",
                            "--search-seeds", "2", "--episodes", "4", "--out", str(tmp_path)]) == 0
    data = json.loads((tmp_path / "results.json").read_text())
    rows = {(r["task"], r["method"]) for r in data["rows"] if r["final_mean"] is not None}
    assert rows == {(t, m) for t in ("ychain", "elevator") for m in specs.split(",")}
    assert "alpha_beta" in data["searches"]["elevator"]["5"]["rtd:lam=0.9:view=offline"]["best"]["setting"]


def test_a_lock_step_batch_over_lengths_gives_each_length_s_numbers():
    from rvf_tabular.evaluate import run_task, run_task_batch
    from rvf_tabular.processes.tasks import sample_feature_streams
    for name in ("ychain", "elevator"):
        tasks = [make_task(name, n) for n in (5, 10, 15)]
        streams = [sample_feature_streams(t, seed=0, seeds=3, episodes=12) for t in tasks]
        for method, hyper in [("ptd", {"alpha": 0.1}), ("etd", {"alpha": 50.0, "interest": "fixed"}),
                              ("td_lambda_sd", {"alpha": 0.05}), ("lstd_lambda", {}),
                              ("rtd", {"alpha": 0.1, "alpha_beta": 1.0, "lam": 0.0}), ("gru", {"alpha": 0.1})]:
            items = [(t, s, hyper) for t, s in zip(tasks, streams)]
            for (t, s, h), (out, err) in zip(items, run_task_batch(items, method)):
                ref, ref_err = run_task(t, method, s, h)
                np.testing.assert_array_equal(out.weights, ref.weights)
                np.testing.assert_array_equal(err, ref_err)
                np.testing.assert_array_equal(out.diverged_at, ref.diverged_at)


def _trace_specs(task):
    p = task.params
    return [("ptd", dict(alpha=np.array([0.1, 0.3, 0.1, 0.3]), beta=p["beta"])),
            ("etd", dict(alpha=np.array([0.05, 3.0, 0.05, 3.0]), lam=p["lam_etd"], interest=p["interest_variable"])),
            ("td_lambda_sd", dict(alpha=0.05, lam=p["lam_td"]))]


def test_stacked_linear_trace_learners_give_every_row_its_own_run():
    """PTD, ETD(lambda) and TD(lambda) with a state-dependent lambda in one batch, sharing stream rows:
    each row's weights, divergence mark and ETD's emphasis are those of its learner run alone (ETD at
    alpha 3 diverges beyond the task's bound, so the rule's freezing is exercised on stacked rows too)."""
    from rvf_tabular.core.errors import divergence_bound
    from rvf_tabular.learners import run_stacked, run
    from rvf_tabular.processes.tasks import sample_feature_streams
    task = make_task("elevator", 4)
    st = sample_feature_streams(task, seed=5, seeds=4, episodes=12)
    specs = _trace_specs(task)
    with divergence_bound(task.divergence_bound):
        alone = [run(m, st, on_divergence="mark", **h) for m, h in specs]
        both = run_stacked([(m, h, 4) for m, h in specs], st, rows=np.tile(np.arange(4), 3), records=True,
                           on_divergence="mark")
    for i, a in enumerate(alone):
        np.testing.assert_array_equal(both.weights[4 * i: 4 * i + 4], a.weights)
        np.testing.assert_array_equal(both.diverged_at[4 * i: 4 * i + 4], a.diverged_at)
    assert (alone[1].diverged_at[[1, 3]] >= 0).all() and (alone[1].diverged_at[[0, 2]] < 0).all()
    np.testing.assert_array_equal(both.extras["emphasis"][4:8], alone[1].extras["emphasis"])
    assert not both.extras["emphasis"][:4].any() and not both.extras["emphasis"][8:].any()
    with pytest.raises(ValueError, match="linear-trace learners"):
        run_stacked([("ptd", specs[0][1], 4), ("td0", dict(alpha=0.1), 4)], st, rows=np.tile(np.arange(4), 2))
    with pytest.raises(ValueError, match="sum to the 8 learner rows"):
        run_stacked([("ptd", specs[0][1], 4), ("ptd", specs[0][1], 3)], st, rows=np.tile(np.arange(4), 2))


def test_stacked_parts_on_streams_with_other_episode_boundaries_keep_their_own_emphasis():
    """Each part of a stacked batch reads its own rows' episode starts: ETD's follow-on trace restarts
    where its own episodes begin, not where another part's do (the parts here run on different stream
    rows, whose episodes end at different steps; with ETD first and last, so neither part's rows are
    the first ones of the batch)."""
    from rvf_tabular.learners import run_stacked, run
    from rvf_tabular.processes.tasks import sample_feature_streams
    task = make_task("random_walk", 7)                                    # episodes of random lengths
    st = sample_feature_streams(task, seed=2, seeds=6, episodes=10)
    assert not np.array_equal(st.starts[:3], st.starts[3:])              # other boundaries in each half
    etd = dict(alpha=0.2, lam=task.params["lam_etd"], interest=task.params["interest_variable"])
    ptd = dict(alpha=0.2, beta=task.params["beta"])
    for parts, rows in [([("ptd", ptd, 3), ("etd", etd, 3)], [0, 1, 2, 3, 4, 5]),
                        ([("etd", etd, 3), ("ptd", ptd, 3)], [3, 4, 5, 0, 1, 2])]:
        both = run_stacked(parts, st, rows=np.array(rows), records=True)
        lo = 0
        for (m, h, n) in parts:
            alone = run(m, st.select(rows[lo: lo + n]), **h)
            np.testing.assert_array_equal(both.weights[lo: lo + n], alone.weights, err_msg=m)
            if m == "etd":
                np.testing.assert_array_equal(both.extras["emphasis"][lo: lo + n], alone.extras["emphasis"])
            lo += n


def test_a_task_batch_of_several_methods_and_lengths_gives_each_item_its_own_run():
    """``run_task_batch`` with one method per item (lengths stacked, linear-trace methods together,
    ETD's two interests one part): every item's output and error curve are ``run_task``'s."""
    from rvf_tabular.evaluate import run_task, run_task_batch
    from rvf_tabular.processes.tasks import sample_feature_streams
    tasks = [make_task("ychain", n) for n in (3, 6)]
    streams = [sample_feature_streams(t, seed=1, seeds=3, episodes=8) for t in tasks]
    methods = ["ptd", "etd:interest=variable", "etd:interest=fixed", "td_lambda_sd"]
    items = [(t, s, {"alpha": 0.2}) for m in methods for t, s in zip(tasks, streams)]
    specs = [m for m in methods for _ in tasks]
    for (t, s, h), m, (out, err) in zip(items, specs, run_task_batch(items, specs, records=True)):
        ref, ref_err = run_task(t, m, s, h)
        np.testing.assert_array_equal(out.weights, ref.weights)
        np.testing.assert_array_equal(err, ref_err)
        assert set(out.extras) == set(ref.extras)
        for k in ref.extras:
            np.testing.assert_array_equal(out.extras[k], ref.extras[k])
    quiet = run_task_batch(items, specs)   # without records: the same weights, no emphasis
    assert all("emphasis" not in out.extras for out, _ in quiet)
    ref = run_task(items[2][0], "etd:interest=variable", items[2][1], {"alpha": 0.2})[0]
    np.testing.assert_array_equal(quiet[2][0].weights, ref.weights)


def test_stacked_trace_learners_on_a_tabular_stream_with_a_feature_table():
    """``run_stacked`` with a feature table indexed by state (a ``TabularMDP``'s episodes laid end
    to end): each part's rows are ``run``'s."""
    from rvf_tabular.learners import run_stacked, run
    from rvf_tabular.processes.sampling import sample_episodes, seed_streams
    mdp = random_walk(7)
    st = sample_episodes(mdp, seed_streams(1, 3), 10).as_streams()
    phi, lam, beta = mdp.one_hot_features(), np.full(mdp.n_states, 0.8), np.full(mdp.n_states, 0.5)
    a = run("td_lambda_sd", st, phi, gamma=1.0, alpha=0.1, lam=lam)
    b = run("ptd", st, phi, gamma=1.0, alpha=0.1, beta=beta)
    c = run_stacked([("td_lambda_sd", dict(alpha=0.1, lam=lam), 3), ("ptd", dict(alpha=0.1, beta=beta), 3)], st, phi,
                    gamma=1.0, rows=np.tile(np.arange(3), 2))
    np.testing.assert_array_equal(c.weights[:3], a.weights)
    np.testing.assert_array_equal(c.weights[3:], b.weights)
