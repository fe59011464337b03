"""Tests of surrogate.catalog: what the store and models/ hold, empty and filled."""

import math

import sqlalchemy as sa

from surrogate import catalog
from surrogate import store as st
from surrogate.model import DEFAULT_MODEL
from surrogate.registry import read_sidecar
from tests.surrogate.store_db import sqlite_url  # noqa: F401 - fixture


def test_headline_metrics_of_a_sidecar_and_of_flat_metrics():
    side = read_sidecar(DEFAULT_MODEL)
    h = catalog.headline_metrics(side["metrics"])
    assert h["worst_r2"] == side["metrics"]["network"]["worst"]["r2"]
    assert h["worst_mae_n"] == side["metrics"]["network"]["worst"]["mae_n"]
    assert h["regime_agreement"] == side["metrics"]["regime_agreement"]["overall"]
    flat = catalog.headline_metrics({"worst_r2": 0.99, "worst_mae_n": 1.5})
    assert flat["worst_r2"] == 0.99 and math.isnan(flat["regime_agreement"])
    assert catalog.flatten_metrics({"a": {"b": 1, "c": [1, 2]}, "d": "x"}) == {"a.b": 1,
                                                                               "d": "x"}


def test_an_empty_store_gives_empty_tables_with_their_columns(sqlite_url):  # noqa: F811
    with st.open_store(sqlite_url) as s:
        assert catalog.registry(s).empty
        assert list(catalog.retrain_runs(s).columns) == list(catalog.RUN_COLUMNS)
        assert list(catalog.gate_decisions(s).columns) == list(catalog.GATE_COLUMNS)
        assert catalog.calibration_in_use(s).empty
        assert catalog.store_fingerprint(s) == (0,) * 8
        ts = catalog.training_sets(s)
        side = read_sidecar(DEFAULT_MODEL)
        row = ts[ts["dataset_hash"] == side["dataset_hash"]].iloc[0]
        assert "model file tgamma_ensemble" in row["used_by"]
        assert row["n_rows"] == side["dataset"]["n_rows"]
        # each shipped model's set shows the physics version of its own folder's manifest
        import json

        from physics.params import DATA_DIR
        for _, r in ts[ts["path"].notna()].iterrows():
            manifest = json.loads((DATA_DIR.parent / r["path"] / "manifest.json").read_text())
            assert r["physics_version"] == manifest["physics_version"]
        assert ts["path"].str.contains("training_wagon_ore_92t").any()


def test_registry_runs_gates_and_calibrations_as_the_retraining_job_records_them(
        sqlite_url):  # noqa: F811
    now = st.utcnow()
    with st.open_store(sqlite_url) as s:
        fp0 = catalog.store_fingerprint(s)
        st.register_model(s, version="v1", path="models/a", file_hash="a" * 64,
                          physics_version="p1", metrics={"worst_r2": 0.995},
                          training_set_hash="t1")
        st.register_model(s, version="v2", path="models/b", file_hash="b" * 64,
                          physics_version="p1",
                          metrics={"network": {"worst": {"r2": 0.998, "mae_n": 1.2}}},
                          training_set_hash="t2")
        st.promote_model(s, "v2", reason="better on the new points")
        with s.begin() as c:
            ids = dict(c.execute(sa.select(st.models.c.version, st.models.c.id)).all())
            run = c.execute(st.retrain_runs.insert().values(
                started_utc=now, finished_utc=now, status="done", served_model_id=ids["v1"],
                candidate_model_id=ids["v2"], training_set_hash="t2", settings={},
                message="ok").returning(st.retrain_runs.c.id)).scalar_one()
            c.execute(st.gate_decisions.insert().values(
                retrain_run_id=run, gate="surrogate", decision="promote",
                candidate_metrics={"mae_n": 1.2}, served_metrics={"mae_n": 1.9},
                reason="no worse on held-out, better on new", decided_utc=now))
            c.execute(st.damage_calibrations.insert().values(
                version="c1", rail_grade="premium", method="isotonic", parameters={"k": 1},
                uncertainty={}, cv_metrics={"brier": 0.1}, inspections_hash="h",
                status="served", created_utc=now, retrain_run_id=run))
        reg = catalog.registry(s)
        assert list(reg["version"]) == ["v2", "v1"]                  # newest first
        assert reg["worst_r2"].tolist() == [0.998, 0.995]
        assert st.served_model(s)["version"] == "v2"
        runs = catalog.retrain_runs(s)
        assert runs.iloc[0]["served_model"] == "v1" and runs.iloc[0]["candidate_model"] == "v2"
        gates = catalog.gate_decisions(s, runs["id"])
        assert gates.iloc[0]["decision"] == "promote"
        cal = catalog.calibration_in_use(s)
        assert list(cal["version"]) == ["c1"]
        ts = catalog.training_sets(s).set_index("dataset_hash")
        assert ts.loc["t2", "used_by"] == "registry v2, retrain run 1"
        assert catalog.store_fingerprint(s) != fp0
        assert catalog.as_text({"a": 1}) == '{"a": 1}' and catalog.as_text(None) == ""
