"""Crash tests: SIGKILL during `railtwin train` and `railtwin generate`.

Each test runs the real command in a child process (tests/surrogate/crash.py) that kills itself
with SIGKILL at an exact moment (before or after a given rename or fsync, or mid-training), so
no test depends on timing. After the kill, what was stored before must be intact and load, and
a rerun must finish the job (generate resumes where it stopped).
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from physics.conditions import COLUMNS, TGAMMA_COLUMNS
from physics.errors import InputError
from surrogate.doe import ID_COLUMN, sobol_plan, write_plan
from surrogate.generate import generate, load_training_data, read_chunk, staging_path
from surrogate.model import load_model
from surrogate.train import train
from tests.surrogate.analytic import analytic_tgamma, constant_balance

ROOT = Path(__file__).resolve().parents[2]


def _run(args, *, kill=None, physics="analytic", env=None, timeout=180):
    cmd = [sys.executable, "-m", "tests.surrogate.crash", "--physics", physics]
    if kill:
        cmd += ["--kill", kill]
    cmd += ["--", *map(str, args)]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, **(env or {})})


def _plan(n, seed):
    return sobol_plan(n, seed=seed, coupler_balance=constant_balance)


def _snapshot(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


# -- train --------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def train_case(tmp_path_factory):
    """Two generated sets; an old model trained on the first, at ``models/m``."""
    root = tmp_path_factory.mktemp("train_crash")
    for name, seed in (("old", 1), ("new", 2)):
        generate(plan=_plan(120, seed), out_dir=root / name, chunk_size=40, n_jobs=1,
                 physics=analytic_tgamma)
    train(root / "old", root / "models" / "m", n_members=2, max_epochs=3, hidden=(16,),
          baseline=False)
    conditions = _plan(50, 7)[list(COLUMNS)]
    return root, conditions, load_model(root / "models" / "m").predict(conditions)


@pytest.mark.parametrize("kill, survivor", [
    ("step:2", "old"),                     # mid-training
    ("fsync:.m.pt.*.tmp:1", "old"),        # the new weights written, not yet renamed
    ("replace:m.pt:1", "old"),             # the new sidecar pending, weights about to go
    ("replaced:m.pt:1", "new"),            # weights renamed, sidecar still pending
    ("replaced:m.json:1", "new"),          # both renamed, the folder not yet fsync-ed
])
def test_sigkill_during_train_leaves_the_old_or_the_new_pair(train_case, tmp_path, kill,
                                                             survivor):
    root, conditions, old_pred = train_case
    models = tmp_path / "models"
    models.mkdir()
    for suffix in (".pt", ".json"):
        (models / f"m{suffix}").write_bytes((root / "models" / f"m{suffix}").read_bytes())
    args = ["train", "--data", root / "new", "--out", models / "m", "--members", "2",
            "--epochs", "3", "--no-baseline", "--quiet"]
    done = _run(args, kill=kill)
    assert done.returncode == -signal.SIGKILL, done.stderr
    model = load_model(models / "m")  # loads: never a mixed pair
    pred = model.predict(conditions)
    if survivor == "old":
        pd.testing.assert_frame_equal(pred, old_pred)
        assert model.metadata_["dataset"]["path"] == str(root / "old")
    else:
        assert model.metadata_["dataset"]["path"] == str(root / "new")
        assert not np.allclose(pred[list(TGAMMA_COLUMNS)], old_pred[list(TGAMMA_COLUMNS)])
    # a rerun (the same code path as the command, in this process) finishes the job and
    # leaves only the pair
    train(root / "new", models / "m", n_members=2, max_epochs=3, baseline=False)
    assert load_model(models / "m").metadata_["dataset"]["path"] == str(root / "new")
    assert sorted(p.name for p in models.iterdir()) == ["m.json", "m.pt"]


# -- generate -----------------------------------------------------------------------------

def test_sigkill_during_generate_keeps_finished_chunks_and_rerun_resumes(tmp_path):
    plan = write_plan(_plan(50, 3), tmp_path / "plan.csv")
    out = tmp_path / "set"
    args = ["generate", "--plan", plan, "--out", out, "--chunk-size", "10", "--jobs", "1",
            "--quiet"]
    done = _run(args, kill="replace:chunk_00002.parquet:1")  # chunk 2 about to be renamed
    assert done.returncode == -signal.SIGKILL, done.stderr
    for k in (0, 1):
        read_chunk(out / f"chunk_0000{k}.parquet")  # intact, valid
    assert not (out / "chunk_00002.parquet").exists()
    with pytest.raises(InputError, match="is incomplete: 3 of 5 chunks missing"):
        load_training_data(out)
    report = generate(plan=plan, out_dir=out, chunk_size=10, n_jobs=1, physics=analytic_tgamma)
    assert report["n_chunks_skipped"] == 2 and report["n_computed"] == 30
    assert len(load_training_data(out)) == 50
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]  # the killed run's file


@pytest.mark.parametrize("kill, swapped", [
    ("replace:chunk_00001.parquet:1", False),  # building the new set beside the old one
    ("rename:set.replacing:1", True),          # right after the atomic swap
])
def test_sigkill_during_a_replacement_keeps_the_old_set_until_the_swap(tmp_path, kill,
                                                                       swapped):
    out = tmp_path / "set"
    generate(plan=_plan(40, 4), out_dir=out, chunk_size=10, n_jobs=1, physics=analytic_tgamma)
    old = load_training_data(out)
    before = _snapshot(out)
    plan = _plan(30, 5)
    path = write_plan(plan, tmp_path / "new.csv")
    args = ["generate", "--plan", path, "--out", out, "--chunk-size", "10", "--jobs", "1",
            "--replace", "--quiet"]
    done = _run(args, kill=kill)
    assert done.returncode == -signal.SIGKILL, done.stderr
    if not swapped:
        assert _snapshot(out) == before  # the old set, byte for byte
        pd.testing.assert_frame_equal(load_training_data(out), old)
        assert (staging_path(out) / "chunk_00000.parquet").exists()
    else:
        new = load_training_data(out)
        np.testing.assert_array_equal(new[ID_COLUMN], plan[ID_COLUMN])
    report = generate(plan=path, out_dir=out, chunk_size=10, n_jobs=1, physics=analytic_tgamma,
                      replace=True)
    assert report["n_computed"] == (20 if not swapped else 0)  # the rerun resumed
    assert len(load_training_data(out)) == 30


def _children(pid):
    kids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            kids.append(int(stat.parent.name))
    return kids


def _alive(pid):
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_workers_end_when_generate_is_killed_and_the_lock_refuses_a_second_run(tmp_path):
    markers = tmp_path / "markers"
    markers.mkdir()
    plan = write_plan(_plan(60, 6), tmp_path / "plan.csv")
    out = tmp_path / "set"
    env = {"RAILTWIN_CRASH_MARKERS": str(markers), "RAILTWIN_CRASH_SLEEP": "30"}
    cmd = [sys.executable, "-m", "tests.surrogate.crash", "--physics", "slow", "--",
           "generate", "--plan", str(plan), "--out", str(out), "--chunk-size", "10",
           "--jobs", "2", "--quiet"]
    log = tmp_path / "stderr.txt"  # a file, not a pipe: loky's helpers write to it at exit
    with open(log, "wb") as err:
        parent = subprocess.Popen(cmd, cwd=ROOT, env={**os.environ, **env},
                                  stdout=subprocess.DEVNULL, stderr=err)
    try:
        deadline = time.monotonic() + 120
        while len(list(markers.iterdir())) < 2:  # both workers are computing a chunk
            assert parent.poll() is None, log.read_text()
            assert time.monotonic() < deadline, "the workers never started"
            time.sleep(0.1)
        # a second run into the same folder is refused at once, in one line
        second = _run(["generate", "--plan", plan, "--out", out, "--jobs", "1", "--quiet"])
        assert second.returncode == 2 and second.stderr.count("\n") == 1, second.stderr
        assert f"in use by another railtwin process (pid {parent.pid})" in second.stderr
        workers = {int(p.name.split(".")[0]) for p in markers.iterdir()}
        children = set(_children(parent.pid))
        assert workers <= children
    finally:
        parent.kill()
        parent.wait()
    # the workers (and loky's helpers) end promptly instead of sleeping out their chunk
    deadline = time.monotonic() + 20  # a liveness bound: they end within ~0.2 s
    while any(_alive(p) for p in children) and time.monotonic() < deadline:
        time.sleep(0.1)
    left = [p for p in children if _alive(p)]
    for pid in left:
        os.kill(pid, signal.SIGKILL)
    assert not left, f"processes {left} outlived their killed parent"
