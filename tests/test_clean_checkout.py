"""The tests write nothing into the checkout (``conftest.the_checkout_stays_clean``): the listing it
compares sees a new file, ignored or not, and leaves the tools' caches aside; and MuJoCo's log, the
file the suite used to leave behind, goes to the working folder, so the tests that compile such a
model run in a temporary one."""
import shutil
import subprocess

import pytest

from conftest import ROOT, new_files


@pytest.mark.skipif(shutil.which("git") is None, reason="needs git")
def test_the_checkout_listing_sees_new_files_ignored_or_not_and_not_caches(tmp_path):
    subprocess.run(["git", "init", "-q"], cwd=tmp_path, check=True)
    (tmp_path / ".gitignore").write_text("*.TXT\n__pycache__/\n")
    subprocess.run(["git", "add", ".gitignore"], cwd=tmp_path, check=True)
    assert new_files(tmp_path) == set()
    (tmp_path / "MUJOCO_LOG.TXT").write_text("WARNING\n")            # ignored, as in this checkout
    (tmp_path / "runs" / "x").mkdir(parents=True)
    (tmp_path / "runs" / "x" / "results.json").write_text("{}")      # untracked
    (tmp_path / "__pycache__").mkdir()
    (tmp_path / "__pycache__" / "a.pyc").write_bytes(b"")
    (tmp_path / ".hypothesis").mkdir()
    (tmp_path / ".hypothesis" / "x").write_text("")
    assert new_files(tmp_path) == {"MUJOCO_LOG.TXT", "runs/x/results.json"}
    assert new_files(tmp_path / "nowhere") is None


def test_mujoco_writes_its_log_into_the_working_folder(tmp_path, monkeypatch):
    """HalfCheetah's model has a deprecated attribute: compiling it writes MUJOCO_LOG.TXT into the
    working folder (hence tests that make it run in tmp_path), not into the checkout."""
    pytest.importorskip("mujoco")
    from rvf_tabular.deep.envs import make_env

    monkeypatch.chdir(tmp_path)
    before = _state(ROOT / "MUJOCO_LOG.TXT")
    make_env("HalfCheetah-v4").close()
    if not (tmp_path / "MUJOCO_LOG.TXT").exists():
        pytest.skip("this MuJoCo compiles HalfCheetah's model without a warning")
    assert _state(ROOT / "MUJOCO_LOG.TXT") == before          # not created, not appended to


def _state(path):
    """(size, modification time) of a file, None if it does not exist."""
    return (path.stat().st_size, path.stat().st_mtime_ns) if path.exists() else None
