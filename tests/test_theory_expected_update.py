"""The expected update A, b of TD(lambda), ETD and PTD against closed forms and sampled episodes,
and the eigenvalue search."""
import json
import subprocess
import sys

import numpy as np
import pytest

from rvf_tabular.processes.envs import random_episodic_chain
from rvf_tabular.processes.tasks import ptd_y_chain, sample_feature_streams
from theory.expected_update import expected_update, expected_update_task, visits


def min_real_eig(A) -> float:
    """The smallest real part of the eigenvalues of ``A`` (the expected update is stable iff > 0)."""
    return float(np.min(np.linalg.eigvals(np.asarray(A, dtype=np.float64)).real))


def solve_fixed_point(A, b) -> np.ndarray:
    """``w* = A^{-1} b``, where the expected update is zero (least squares if ``A`` is singular)."""
    return np.linalg.lstsq(np.asarray(A, dtype=np.float64), np.asarray(b, dtype=np.float64), rcond=None)[0]
from theory.verify_peers import COUNTEREXAMPLE_TOL, decode, main as verify_main, run, score


def test_fixed_features_match_the_textbook_key_matrices():
    rng = np.random.default_rng(0)
    mdp = random_episodic_chain(6, rng, p_terminate=0.2, gamma=0.9)
    phi = rng.normal(size=(6, 3))
    d = visits(mdp)
    D, P, g, I = np.diag(d), mdp.P, 0.9, np.eye(6)
    lam = rng.random(6)
    A, b = expected_update("td_lambda", mdp, phi, lam=lam)
    ref = phi.T @ D @ np.linalg.inv(I - g * P @ np.diag(lam)) @ (I - g * P) @ phi
    np.testing.assert_allclose(A, ref, atol=1e-12)
    np.testing.assert_allclose(b, phi.T @ D @ np.linalg.inv(I - g * P @ np.diag(lam)) @ mdp.expected_reward, atol=1e-12)
    beta = rng.random(6)
    A, _ = expected_update("ptd", mdp, phi, beta=beta)
    ref = phi.T @ np.diag(beta * d) @ np.linalg.inv(I - g * P @ np.diag(1 - beta)) @ (I - g * P) @ phi
    np.testing.assert_allclose(A, ref, atol=1e-12)
    i = rng.random(6)
    f = np.linalg.solve(I - g * P.T, i * d)
    A, _ = expected_update("etd", mdp, phi, lam=lam, interest=i)
    Mdiag = np.diag(lam * i * d + (1 - lam) * f)
    ref = phi.T @ Mdiag @ np.linalg.inv(I - g * P @ np.diag(lam)) @ (I - g * P) @ phi
    np.testing.assert_allclose(A, ref, atol=1e-12)


def test_ptd_with_beta_one_and_td_with_lambda_zero_share_a_matrix():
    rng = np.random.default_rng(1)
    mdp = random_episodic_chain(5, rng, gamma=0.8)
    phi = rng.normal(size=(5, 2))
    np.testing.assert_allclose(expected_update("ptd", mdp, phi, beta=1.0)[0],
                               expected_update("td_lambda", mdp, phi, lam=0.0)[0], atol=1e-13)


def test_tabular_fixed_point_is_the_true_value():
    rng = np.random.default_rng(2)
    mdp = random_episodic_chain(5, rng, gamma=0.9)
    for method, kw in (("td_lambda", dict(lam=rng.random(5))), ("ptd", dict(beta=0.2 + 0.8 * rng.random(5))),
                       ("etd", dict(lam=rng.random(5), interest=0.1 + rng.random(5)))):
        A, b = expected_update(method, mdp, np.eye(5), **kw)
        np.testing.assert_allclose(solve_fixed_point(A, b), mdp.true_values(), atol=1e-10)


@pytest.mark.parametrize("method", ["td_lambda", "ptd", "etd"])
def test_a_and_b_match_sampled_episodes_of_the_noisy_y_chain(method):
    task = ptd_y_chain(3)
    p = task.params
    kw = dict(td_lambda=dict(lam=p["lam_td"]), ptd=dict(beta=p["beta"]),
              etd=dict(lam=p["lam_etd"], interest=np.full(task.n_states, 0.3)))[method]
    A, b = expected_update_task(method, task, **kw)
    E = 1500
    s = sample_feature_streams(task, seed=9, seeds=1, episodes=E)
    per_ep_A, per_ep_b = np.zeros((E, 3, 3)), np.zeros((E, 3))
    e, F = np.zeros(3), 0.0
    for k in np.flatnonzero(s.valid[0]):  # the traces written out from the methods' definitions
        st, x = s.states[0, k], s.x[0, k]
        if s.starts[0, k]:
            e, F = np.zeros(3), 0.0
        if method == "td_lambda":
            e = kw["lam"][st] * e + x
        elif method == "ptd":
            e = kw["beta"][st] * x + (1 - kw["beta"][st]) * e
        else:
            F = F + kw["interest"][st]
            e = kw["lam"][st] * e + (kw["lam"][st] * kw["interest"][st] + (1 - kw["lam"][st]) * F) * x
        ep = s.episode[0, k]
        per_ep_A[ep] += np.outer(e, x - s.discounts[0, k] * s.x_next[0, k])
        per_ep_b[ep] += e * s.rewards[0, k]
    se_A = per_ep_A.std(axis=0) / np.sqrt(E)
    assert np.all(np.abs(per_ep_A.mean(axis=0) - A) <= 5 * se_A + 1e-12)
    assert np.all(np.abs(per_ep_b.mean(axis=0) - b) <= 5 * per_ep_b.std(axis=0) / np.sqrt(E) + 1e-12)


def test_noise_adds_the_weighted_covariance():
    task = ptd_y_chain(4)
    A_noisy, _ = expected_update_task("ptd", task, beta=0.5)
    A_mean, _ = expected_update("ptd", task.mdp, task.expected_features(), beta=0.5)
    d = visits(task.mdp)
    np.testing.assert_allclose(A_noisy - A_mean, 0.5 * d[task.noisy].sum() * np.eye(3), atol=1e-12)


def test_search_finds_a_state_dependent_lambda_counterexample_that_is_one():
    res = run(cases=("td_state",), gamma=0.99, instances=50, population=16, iters=150, seed=0)["td_state"]
    assert res["counterexample_found"]
    inst = res["worst_instance"]
    A = np.array(inst["A"])
    assert min_real_eig(A) < 0  # the saved A has an eigenvalue with negative real part
    from rvf_tabular.processes.mdp import TabularMDP
    mdp = TabularMDP(P=np.array(inst["P"]), gamma=0.99, start=np.array(inst["start"]))
    A2, _ = expected_update("td_lambda", mdp, np.array(inst["phi"]), lam=np.array(inst["lam"]))
    np.testing.assert_allclose(A2, A, atol=1e-9)  # and is the expected update of the saved chain


def test_constant_lambda_random_instances_are_stable():
    res = run(cases=("td_const", "ptd"), gamma=0.9, instances=200, population=4, iters=20, seed=3)
    for case in ("td_const", "ptd"):
        assert res[case]["random"]["fraction_counterexamples"] == 0.0
        assert res[case]["random"]["worst_score"] > COUNTEREXAMPLE_TOL


def test_score_decodes_parameters_into_the_case_range():
    rng = np.random.default_rng(0)
    params = dict(P=rng.normal(size=(4, 4)), t=rng.normal(size=4), mu=rng.normal(size=4), phi=rng.normal(size=(4, 2)),
                  a=rng.normal(size=4), i=rng.normal(size=4), z=np.array([-1.0, 1.0, 1.0, -1.0]))
    inst = decode("etd_zero", params, 0.9)
    assert np.all(inst["interest"][[0, 3]] == 0) and np.all(inst["interest"][[1, 2]] > 0)
    assert np.all(inst["P"].sum(axis=1) < 1) and np.isclose(inst["start"].sum(), 1)
    assert np.isfinite(score("etd_zero", inst)[0])


def test_verify_cli_writes_json_and_rejects_bad_arguments(tmp_path):
    assert verify_main(["--cases", "ptd", "--instances", "5", "--population", "2", "--iters", "2",
                        "--out", str(tmp_path)]) == 0
    data = json.loads((tmp_path / "verify_peers.json").read_text())
    assert set(data["cases"]) == {"ptd"}
    proc = subprocess.run([sys.executable, "-m", "theory.verify_peers", "--cases", "nope", "--out", str(tmp_path)],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1 and "--cases" in proc.stderr


@pytest.mark.parametrize("args", [["--gamma", "1.5"], ["--features", "9", "--states", "3"], ["--iters", "0"]])
def test_verify_cli_bad_arguments_exit_2_with_one_line(args, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        verify_main([*args, "--out", str(tmp_path)])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "error" in err[0]
