"""Generation mechanics on an analytic stand-in physics (the real physics: test_train.py)."""

import json

import numpy as np
import pandas as pd
import pytest

from physics.conditions import COLUMNS, TGAMMA_COLUMNS
from physics.errors import InputError
from surrogate.doe import ID_COLUMN, sobol_plan
from surrogate.generate import generate, load_failures, load_training_data
from tests.surrogate.analytic import POISON_FRICTION, analytic_tgamma, constant_balance


def _plan(n=60, poison=()):
    plan = sobol_plan(n, seed=3, coupler_balance=constant_balance)
    plan.loc[list(poison), "friction_coefficient"] = POISON_FRICTION
    return plan


def test_chunks_written_outputs_match_physics_and_progress(tmp_path):
    plan = _plan(60)
    calls = []
    report = generate(plan=plan, out_dir=tmp_path, chunk_size=25, n_jobs=1,
                      physics=analytic_tgamma, on_progress=lambda d, t: calls.append((d, t)))
    assert report["n_ok"] == 60 and report["n_failed"] == 0 and report["n_chunks"] == 3
    assert sorted(p.name for p in tmp_path.glob("chunk_*.parquet")) == [
        "chunk_00000.parquet", "chunk_00001.parquet", "chunk_00002.parquet"]
    data = load_training_data(tmp_path)
    assert list(data[ID_COLUMN]) == list(range(60))
    expected = analytic_tgamma(plan[list(COLUMNS)])
    np.testing.assert_allclose(data[list(TGAMMA_COLUMNS)], expected, rtol=0, atol=0)
    assert calls[0] == (0, 60) and calls[-1] == (60, 60)
    assert [d for d, _ in calls] == sorted(d for d, _ in calls)
    assert json.loads((tmp_path / "manifest.json").read_text())["n_ok"] == 60


def test_failed_condition_recorded_and_run_continues(tmp_path):
    plan = _plan(40, poison=(7, 31))
    report = generate(plan=plan, out_dir=tmp_path, chunk_size=10, n_jobs=1,
                      physics=analytic_tgamma)
    assert report["n_ok"] == 38 and report["n_failed"] == 2
    failed = load_failures(tmp_path)
    assert sorted(failed[ID_COLUMN]) == [7, 31]
    assert failed["error"].str.contains("ValueError: poisoned friction").all()
    data = load_training_data(tmp_path)
    assert 7 not in set(data[ID_COLUMN]) and len(data) == 38


def test_non_finite_output_is_a_failure(tmp_path):
    def nan_on_fast(conditions):
        out = analytic_tgamma(conditions)
        out.loc[conditions["speed_m_s"] > 20.0, "tgamma_12r"] = np.nan
        return out

    plan = _plan(30)
    report = generate(plan=plan, out_dir=tmp_path, chunk_size=30, n_jobs=1, physics=nan_on_fast)
    n_fast = int((plan["speed_m_s"] > 20.0).sum())
    assert n_fast > 0 and report["n_failed"] == n_fast
    assert load_failures(tmp_path)["error"].str.contains("tgamma_12r").all()


def test_rerun_skips_finished_chunks_and_redoes_missing_ones(tmp_path):
    plan = _plan(50)
    generate(plan=plan, out_dir=tmp_path, chunk_size=10, n_jobs=1, physics=analytic_tgamma)
    (tmp_path / "chunk_00003.parquet").unlink()
    seen = []

    def counting(conditions):
        seen.append(len(conditions))
        return analytic_tgamma(conditions)

    # physics' version differs (another function): the folder holds another set, which is
    # replaced only when asked to ...
    with pytest.raises(InputError, match="holds another training set .*physics version"):
        generate(plan=plan, out_dir=tmp_path, chunk_size=10, n_jobs=1, physics=counting)
    report = generate(plan=plan, out_dir=tmp_path, chunk_size=10, n_jobs=1, physics=counting,
                      replace=True)
    # ... and then everything reruns ...
    assert report["n_chunks_skipped"] == 0 and report["replaced"]
    report = generate(plan=plan, out_dir=tmp_path, chunk_size=10, n_jobs=1, physics=counting)
    assert report["n_chunks_skipped"] == 5 and report["n_computed"] == 0
    (tmp_path / "chunk_00003.parquet").unlink()
    seen.clear()
    report = generate(plan=plan, out_dir=tmp_path, chunk_size=10, n_jobs=1, physics=counting)
    # ... and with the same physics only the missing chunk runs
    assert report["n_chunks_skipped"] == 4 and seen == [10] and report["n_ok"] == 50


def test_changed_plan_rows_are_recomputed_and_stale_chunks_removed(tmp_path):
    generate(plan=_plan(50), out_dir=tmp_path, chunk_size=10, n_jobs=1,
             physics=analytic_tgamma)
    smaller = _plan(30)
    smaller.loc[25, "speed_m_s"] = 1.0
    # another plan replaces the folder's set only when asked to; then the chunks whose plan
    # rows are unchanged are reused, the others computed, and the stale ones gone
    with pytest.raises(InputError, match="holds another training set .*another plan"):
        generate(plan=smaller, out_dir=tmp_path, chunk_size=10, n_jobs=1,
                 physics=analytic_tgamma)
    assert (tmp_path / "chunk_00004.parquet").exists()
    report = generate(plan=smaller, out_dir=tmp_path, chunk_size=10, n_jobs=1,
                      physics=analytic_tgamma, replace=True)
    assert report["n_chunks_skipped"] == 2 and report["n_ok"] == 30
    assert not (tmp_path / "chunk_00004.parquet").exists()
    data = load_training_data(tmp_path)
    assert data.loc[data[ID_COLUMN] == 25, "speed_m_s"].item() == 1.0


def test_local_processes_give_same_rows_as_in_process(tmp_path):
    plan = _plan(40, poison=(5,))
    generate(plan=plan, out_dir=tmp_path / "a", chunk_size=10, n_jobs=1,
             physics=analytic_tgamma)
    generate(plan=plan, out_dir=tmp_path / "b", chunk_size=10, n_jobs=2,
             physics=analytic_tgamma)
    pd.testing.assert_frame_equal(load_training_data(tmp_path / "a"),
                                  load_training_data(tmp_path / "b"))
    pd.testing.assert_frame_equal(load_failures(tmp_path / "a"), load_failures(tmp_path / "b"))


def test_bad_arguments(tmp_path):
    with pytest.raises(InputError, match="chunk_size"):
        generate(plan=_plan(5), out_dir=tmp_path, chunk_size=0, physics=analytic_tgamma)
    with pytest.raises(InputError, match="n_jobs"):
        generate(plan=_plan(5), out_dir=tmp_path, n_jobs=0, physics=analytic_tgamma)
    bad = _plan(5)
    bad.loc[2, "cant_m"] = -0.1
    with pytest.raises(InputError, match="row 3: field 'cant_m'"):
        generate(plan=bad, out_dir=tmp_path, physics=analytic_tgamma)
    with pytest.raises(InputError, match="no chunk"):
        load_training_data(tmp_path / "empty")


def test_physics_version_is_declared_version_plus_fingerprint(tmp_path):
    # the version names the declared physics version and the digest of the behavioural
    # fingerprint (Tγ on fixed probes), not the source text: a copy of the physics with edited
    # docstrings and comments gives the same string
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    from physics.version import PHYSICS_VERSION, physics_fingerprint
    from surrogate.generate import physics_fingerprint_of, physics_version

    version = physics_version()
    assert version == f"railtwin-physics-{PHYSICS_VERSION}+fp.{physics_fingerprint()['digest']}"
    assert physics_version(analytic_tgamma) != version
    assert physics_fingerprint_of(version) == physics_fingerprint()
    assert physics_fingerprint_of("railtwin-0.1.0+physics.0123") is None
    root = Path(__file__).resolve().parents[2]
    shutil.copytree(root / "physics", tmp_path / "physics",
                    ignore=shutil.ignore_patterns("__pycache__"))
    for sub in ("vehicles", "contact", "materials", "profiles"):
        shutil.copytree(root / "data" / sub, tmp_path / "data" / sub)
    for rel in ("physics/vehicle/steady.py", "physics/contact/creep.py"):
        path = tmp_path / rel
        text = path.read_text()
        path.write_text(text.replace('"""', '"""Edited docstring. ', 1) + "\n# a comment\n")
    code = ("import physics.vehicle.steady as s, sys; assert s.__doc__.startswith('Edited'); "
            "from surrogate.generate import physics_version; print(physics_version())")
    env = {"PYTHONPATH": f"{tmp_path}:{root}", "PATH": "/usr/bin:/bin"}
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == version


def test_git_commit_of_a_checkout_and_of_a_linked_worktree(tmp_path):
    from surrogate.generate import git_commit

    sha, other = "a" * 40, "b" * 40
    main = tmp_path / "main"
    (main / ".git" / "refs" / "heads").mkdir(parents=True)
    (main / ".git" / "HEAD").write_text("ref: refs/heads/main\n")
    (main / ".git" / "refs" / "heads" / "main").write_text(sha + "\n")
    assert git_commit(main) == sha
    # a linked worktree: .git is a file naming its git folder, refs live in the common one
    wt_git = main / ".git" / "worktrees" / "wt"
    wt_git.mkdir(parents=True)
    (wt_git / "HEAD").write_text("ref: refs/heads/wt\n")
    (wt_git / "commondir").write_text("../..\n")
    (main / ".git" / "packed-refs").write_text(f"# pack-refs\n{other} refs/heads/wt\n")
    wt = tmp_path / "wt"
    wt.mkdir()
    (wt / ".git").write_text(f"gitdir: {wt_git}\n")
    assert git_commit(wt) == other
    (main / ".git" / "refs" / "heads" / "wt").write_text(sha + "\n")
    assert git_commit(wt) == sha
    (wt_git / "HEAD").write_text(other + "\n")      # detached HEAD
    assert git_commit(wt) == other
    assert git_commit(tmp_path / "none") is None
