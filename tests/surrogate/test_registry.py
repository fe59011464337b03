import copy
import hashlib
import json
import logging
from pathlib import Path

import pandas as pd
import pytest

from physics.conditions import COLUMNS
from physics.errors import InputError
from physics.version import FINGERPRINT_ATOL_N, compare_fingerprints, physics_fingerprint
from surrogate import store as st
from surrogate.doe import sobol_plan
from surrogate.generate import physics_version
from surrogate.model import TgammaEnsemble
from surrogate.registry import is_stale, list_models, read_sidecar, staleness
from tests.surrogate.analytic import analytic_tgamma, constant_balance
from tests.surrogate.store_db import sqlite_url  # noqa: F401 - fixture


def _shifted(record, delta_n, probe=3, column=0):
    out = copy.deepcopy(record)
    out["tgamma_n"][probe][column] += delta_n
    return out


def test_list_models_and_staleness(tmp_path, caplog):
    plan = sobol_plan(64, seed=0, coupler_balance=constant_balance)[list(COLUMNS)]
    model = TgammaEnsemble(n_members=2, hidden=(8,), max_epochs=2).fit(
        plan, analytic_tgamma(plan))
    fp = physics_fingerprint()
    model.save(tmp_path / "fresh", metadata={"physics_version": physics_version(),
                                             "physics_fingerprint": fp,
                                             "created_utc": "2026-01-03T00:00:00+00:00"})
    # a last-digit difference (another machine) is within the tolerance: still current
    model.save(tmp_path / "machine", metadata={
        "physics_version": "railtwin-physics-1.0.0+fp.ffffffffffffffff",
        "physics_fingerprint": _shifted(fp, 0.5 * FINGERPRINT_ATOL_N),
        "created_utc": "2026-01-02T12:00:00+00:00"})
    # a changed number of the physics (0.1 N on one wheel of one probe): stale
    model.save(tmp_path / "changed", metadata={"physics_version": physics_version(),
                                               "physics_fingerprint": _shifted(fp, 0.1),
                                               "created_utc": "2026-01-02T06:00:00+00:00"})
    model.save(tmp_path / "old", metadata={"physics_version": "railtwin-0+physics.0",
                                           "created_utc": "2026-01-01T00:00:00+00:00"})
    (tmp_path / "stray.json").write_text(json.dumps({"format": "x"}))  # no weights: ignored
    table = list_models(tmp_path)
    assert isinstance(table, pd.DataFrame)
    assert list(table["name"]) == ["fresh", "machine", "changed", "old"]
    assert list(table["stale"]) == [False, False, True, True]
    assert table["physics_fingerprint"].iloc[0] == fp["digest"]
    assert "differs by 0.1 N at probe 4" in table["stale_reason"].iloc[2]
    assert "no physics fingerprint" in table["stale_reason"].iloc[3]
    with caplog.at_level(logging.WARNING, logger="surrogate.registry"):
        assert not is_stale(tmp_path / "fresh") and is_stale(tmp_path / "old.pt")
    assert "stale" in caplog.text
    assert read_sidecar(tmp_path / "old")["hyperparameters"]["n_members"] == 2


def test_fingerprint_comparison_reasons():
    fp = physics_fingerprint()
    assert compare_fingerprints(copy.deepcopy(fp)) is None
    other = dict(copy.deepcopy(fp), physics_version="0.9.0")
    assert "declared physics version '0.9.0'" in compare_fingerprints(other)
    probes = copy.deepcopy(fp)
    probes["probes"][0][0] += 1.0
    assert "probe conditions" in compare_fingerprints(probes)
    # a sidecar without a fingerprint: current only with the same version string
    assert staleness({"physics_version": physics_version()}) is None
    assert staleness({"physics_version": "x"}) is not None
    # the fingerprint covers every probe and wheel, rounded to 1 mN
    assert len(fp["tgamma_n"]) == len(fp["probes"]) >= 12
    assert all(len(row) == len(fp["columns"]) == 12 for row in fp["tgamma_n"])
    assert fp["tgamma_n"] == [[round(v, 3) for v in row] for row in fp["tgamma_n"]]


# ------------------------------------------------------------------ the registry in the store
def _tiny_model(tmp_path, name="tiny", seed=0):
    plan = sobol_plan(64, seed=seed, coupler_balance=constant_balance)[list(COLUMNS)]
    model = TgammaEnsemble(n_members=2, hidden=(8,), max_epochs=2, random_state=seed).fit(
        plan, analytic_tgamma(plan))
    meta = {"physics_version": physics_version(analytic_tgamma), "dataset_hash": "d" * 64,
            "metrics": {"network": {"worst": {"r2": 0.5, "mae_n": 3.0}},
                        "regime_agreement": {"overall": 0.9}}}
    return model.save(tmp_path / name, metadata=meta)


def test_store_registry_serves_the_shipped_model_verified(tmp_path, sqlite_url):  # noqa: F811
    shipped = _tiny_model(tmp_path)
    models_dir = tmp_path / "registry"
    with st.open_store(sqlite_url) as s:
        assert st.served_model(s) is None
        row = st.served_model_entry(s, models_dir=models_dir, shipped=shipped)
        # first use: the shipped model installed and served, with its recorded metrics
        assert row["status"] == "served" and row["promoted_reason"] == st.SHIPPED_REASON
        assert row["metrics"]["worst_mae_n"] == 3.0 and row["training_set_hash"] == "d" * 64
        path = Path(row["path"])
        assert path.parent == models_dir.absolute()
        assert row["file_hash"] == hashlib.sha256(path.with_suffix(".pt").read_bytes()
                                                  ).hexdigest()
        assert st.served_model_entry(s, models_dir=models_dir)["id"] == row["id"]  # once
        model, again = st.load_served_model(s)
        assert again["version"] == row["version"]
        assert model.predict(sobol_plan(4, seed=3)[list(COLUMNS)]).shape[0] == 4
        # the same version again installs nothing new; another model at its path is refused
        with s.begin() as conn:
            assert st.add_model_version(conn, shipped, models_dir=models_dir)["id"] == row["id"]
        # a changed weights file or sidecar is refused with the file named
        side = path.with_suffix(".json")
        text = side.read_text()
        side.write_text(text.replace('"mae_n": 3.0', '"mae_n": 2.0'))
        with pytest.raises(InputError, match=r"does not match the registry's model .*refused"):
            st.load_served_model(s)
        side.write_text(text)
        pt = path.with_suffix(".pt")
        blob = pt.read_bytes()
        pt.write_bytes(blob[:-10] + bytes(10))
        with pytest.raises(InputError) as err:
            st.load_served_model(s)
        assert err.value.file == str(pt) and "SHA-256" in str(err.value)
        pt.write_bytes(blob)
        assert st.load_served_model(s)[1]["id"] == row["id"]


def test_promotion_checks_the_served_model_did_not_change(tmp_path, sqlite_url):  # noqa: F811
    a, b = _tiny_model(tmp_path, "a", 0), _tiny_model(tmp_path, "b", 1)
    with st.open_store(sqlite_url) as s:
        first = st.served_model_entry(s, models_dir=tmp_path / "reg", shipped=a)
        with pytest.raises(InputError, match="served model changed"), s.begin() as conn:
            st.add_model_version(conn, b, models_dir=tmp_path / "reg", serve=True,
                                 reason="x", expect_served_id=first["id"] + 5)
        assert len(st.list_models(s)) == 1  # rolled back whole
        with s.begin() as conn:
            row = st.add_model_version(conn, b, models_dir=tmp_path / "reg", serve=True,
                                       reason="better", expect_served_id=first["id"])
        reg = st.list_models(s).set_index("version")
        assert reg.loc[row["version"], "status"] == "served"
        assert reg.loc[first["version"], "status"] == "retired"
        assert reg.loc[row["version"], "promoted_reason"] == "better"


def test_cli_registry_register_verify_and_refuse(tmp_path, capsys):
    from surrogate.cli import main

    model = _tiny_model(tmp_path, "m")
    db = str(tmp_path / "s.db")
    common = ["--db", db, "--models-dir", str(tmp_path / "reg")]
    assert main(["models", "register", str(model), "--serve", "--reason", "by hand",
                 *common]) == 0
    assert "registered as served" in capsys.readouterr().out
    assert main(["models", "verify", *common]) == 0
    assert "matches the registry" in capsys.readouterr().out
    assert main(["models", "list", *common]) == 0
    assert "served" in capsys.readouterr().out
    pt = next((tmp_path / "reg").glob("*.pt"))
    blob = bytearray(pt.read_bytes())
    blob[len(blob) // 2] ^= 0xFF                                   # one byte changed
    pt.write_bytes(bytes(blob))
    assert main(["models", "verify", *common]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(pt) in err[0] and "does not match the registry" in err[0]
    assert main(["models", "register", *common]) == 2          # no PATH
