import copy
import json
import logging

import pandas as pd

from physics.conditions import COLUMNS
from physics.version import FINGERPRINT_ATOL_N, compare_fingerprints, physics_fingerprint
from surrogate.doe import sobol_plan
from surrogate.generate import physics_version
from surrogate.model import TgammaEnsemble
from surrogate.registry import is_stale, list_models, read_sidecar, staleness
from tests.surrogate.analytic import analytic_tgamma, constant_balance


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
