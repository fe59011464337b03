"""Crash test: SIGKILL during `railtwin retrain` at several moments, each exact.

One store and work folder; each child process (tests/surrogate/crash.py, analytic physics)
resumes what the previous one left and is killed one step further: mid-labelling, mid-
training, while saving the candidate, while installing it into the registry's folder (the
promotion's transaction open), after its files are in place but before the commit. After each
kill the served model (registry row and files, by hash) and the store are intact and nothing is
promoted; labels already computed stay as they were; a last run finishes and promotes.
"""

import os
import signal
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

from surrogate import store as st
from surrogate.registry import model_hashes
from tests.surrogate.test_retrain import open_world_store, world  # noqa: F401 - fixture

ROOT = Path(__file__).resolve().parents[2]


def _run(args, *, kill=None, timeout=240):
    cmd = [sys.executable, "-m", "tests.surrogate.crash", "--physics", "analytic"]
    if kill:
        cmd += ["--kill", kill]
    cmd += ["--", *map(str, args)]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, "PYTHONWARNINGS": "ignore"})


def _chunks(folder: Path) -> dict:
    return {p.name: (p.stat().st_ino, p.read_bytes())
            for p in sorted(folder.glob("run-*/labels/chunk_*.parquet"))}


def _check_intact(db: Path, served: dict, hashes: dict) -> None:
    """The store is consistent and still serves the same model, whose files are unchanged."""
    with sqlite3.connect(db) as conn:
        assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        assert conn.execute("PRAGMA foreign_key_check").fetchall() == []
    with st.open_store(f"sqlite:///{db}") as store:
        reg = st.list_models(store)
        assert reg["status"].tolist() == ["served"]          # nothing promoted or registered
        assert st.list_gate_decisions(store).empty
        row = st.served_model(store)
        assert {k: row[k] for k in ("id", "version", "file_hash", "sidecar_hash")} == served
        assert model_hashes(row["path"]) == hashes
        st.load_served_model(store)                            # loads, verified by hash


@pytest.mark.parametrize("kills", [[
    "replace:chunk_*.parquet:3",                       # two label chunks done, the third not
    "step:3",                                          # labels finished, training mid-way
    "replace:candidate.pt:1",                          # candidate saved but for its weights
    "replace:tgamma_ensemble-retrain-*.pt:1",          # promotion: weights about to be renamed
    "replaced:tgamma_ensemble-retrain-*.json:1",       # both files in place, no commit yet
]])
def test_sigkill_during_retrain_leaves_the_served_model_and_the_store(world, tmp_path,  # noqa: F811
                                                                      kills):
    db = tmp_path / "store.db"
    work, models = tmp_path / "work", tmp_path / "models"
    with open_world_store(f"sqlite:///{db}", world, tmp_path) as store:
        row = st.served_model(store)
    served = {k: row[k] for k in ("id", "version", "file_hash", "sidecar_hash")}
    hashes = model_hashes(row["path"])
    args = ["retrain", "--db", db, "--part", "surrogate", "--train", world["train"],
            "--budget", 30, "--chunk-size", 6, "--epochs", 12, "--learning-rate", 3e-3,
            "--held-out-tolerance", 0.5, "--regime-tolerance", 0.5, "--jobs", 1,
            "--work", work, "--models-dir", models,
            "--quiet"]
    labelled = None
    for k, kill in enumerate(kills):
        done = _run(args, kill=kill)
        assert done.returncode == -signal.SIGKILL, (kill, done.stdout, done.stderr)
        _check_intact(db, served, hashes)
        chunks = _chunks(work)
        if labelled is None:
            labelled = chunks
            assert len(labelled) == 2                  # what the first kill left
        else:                                          # never computed or written again
            assert {n: chunks[n] for n in labelled} == labelled, kill
        with st.open_store(f"sqlite:///{db}") as store:
            runs = st.list_retrain_runs(store)
        assert runs["status"].tolist() == ["failed"] * k + ["running"]
    done = _run(args)
    assert done.returncode == 0, done.stderr
    assert "0 labelled now by the physics" in done.stdout
    assert {n: _chunks(work)[n] for n in labelled} == labelled
    with st.open_store(f"sqlite:///{db}") as store:
        runs = st.list_retrain_runs(store)
        assert runs["status"].tolist() == ["failed"] * len(kills) + ["done"]
        gates = st.list_gate_decisions(store)
        assert gates["decision"].tolist() == ["promote"], done.stdout
        now = st.served_model(store)
        assert now["version"] != served["version"] and now["version"].startswith(
            "tgamma_ensemble-retrain-")
        _, loaded = st.load_served_model(store)
        assert loaded["id"] == now["id"]
        old = st.list_models(store).set_index("version").loc[served["version"]]
        assert old["status"] == "retired"
    assert model_hashes(row["path"]) == hashes         # the old files are never touched
