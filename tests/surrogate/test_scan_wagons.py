"""The route scan with a wagon surrogate: selection, the wagons' own conditions, offsets.

Stand-in surrogates (tests/surrogate/test_scan.py's FakeSurrogate) with a known Tγ make the
accounting exact; a small real wagon model file checks the CLI path.
"""

import dataclasses
import json

import numpy as np
import pandas as pd
import pytest
from numpy.testing import assert_allclose

from physics import damage
from physics.conditions import COLUMNS
from physics.errors import InputError
from physics.longitudinal import load_train
from physics.vehicle import vehicle_model
from surrogate.cli import main
from surrogate.doe import sobol_plan, surrogate_vehicle
from surrogate.model import TgammaEnsemble
from surrogate.scan import ScanSettings, SurrogateDamageModel, scan_route
from surrogate.scan.report import _wagon_model_words
from surrogate.scan.vehicles import wheelset_offsets_m
from tests.surrogate.analytic import analytic_wagon_tgamma
from tests.surrogate.test_scan import (
    GOOD,
    TRAIN_FILE,
    FakeSurrogate,
    _route,
    _write_route,
    constant,
)

WAGON = "wagon_ore_92t"


@pytest.fixture(scope="module")
def short_train():
    tr = load_train(TRAIN_FILE)
    v = tr.vehicles
    return dataclasses.replace(tr, vehicles=v[:12] + v[108:110] + v[110:116])


def _wagon_fake(value=45.0, vehicle=WAGON):
    fake = FakeSurrogate(constant(value), n_wheels=8)
    fake.vehicle_ = surrogate_vehicle(vehicle)
    return fake


def test_auto_takes_the_wagon_surrogate_when_given(short_train):
    loco, wagon = FakeSurrogate(constant(50.0)), _wagon_fake(45.0)
    res = scan_route(_route(), short_train, loco, ScanSettings(),
                     vehicle_surrogates={WAGON: wagon})
    seg = res.segments
    dl, dw = damage.rcf_damage(50.0, "premium"), damage.rcf_damage(45.0, "premium")
    assert_allclose(seg["damage_per_pass_wagons"], 16 * 4 * dw, rtol=1e-9)
    assert_allclose(seg["damage_per_pass_locomotives"], 24 * dl, rtol=1e-9)
    wm = res.summary["wagon_model"]
    assert wm["name"] == "surrogate" and wm["vehicle"] == WAGON
    # route-wide: the crack growth of every segment, split 24 locomotive : 64 wagon wheels
    # per rail
    n_seg = len(seg) // 2
    for v in res.summary["totals"].values():
        rcf = v["route_rcf_damage_per_pass"]
        assert_allclose(rcf["locomotives"], n_seg * 24 * dl, rtol=1e-9)
        assert_allclose(rcf["wagons"], n_seg * 64 * dw, rtol=1e-9)
        assert_allclose(v["locomotive_share_of_rcf"], 24 * dl / (24 * dl + 64 * dw), rtol=1e-9)
        assert_allclose(v["route_damage_per_pass"], rcf["total"], rtol=1e-9)
    assert _wagon_model_words(wm) == f"wagons: their own surrogate ({WAGON})"
    # the wagon's wheelsets from its multibody model: bogie centres +-3.5 m, axles +-0.9145 m
    model = vehicle_model(WAGON)
    assert_allclose(wm["wheelset_offsets_m"], model.x[model.n_frames:])
    assert_allclose(wm["wheelset_offsets_m"], [4.4145, 2.5855, -2.5855, -4.4145])
    assert res.summary["settings"]["vehicle_models"]["wagon"] == "auto"
    assert "surrogate_wagons_s" in res.summary["timings_s"]
    # without a wagon surrogate "auto" is the paper's rule; "surrogate" then is an error
    rule = scan_route(_route(), short_train, loco, ScanSettings())
    assert rule.summary["wagon_model"]["name"] == "locomotive_fraction"
    assert "the paper's rule" in _wagon_model_words(rule.summary["wagon_model"])
    with pytest.raises(InputError) as err:
        scan_route(_route(), short_train, loco,
                   ScanSettings(vehicle_models={"locomotive": "surrogate",
                                                "wagon": "surrogate"}))
    assert err.value.field == "vehicle_models" and WAGON in err.value.reason
    # and the rule can be kept with a surrogate at hand
    unused = _wagon_fake()
    kept = scan_route(_route(), short_train, loco,
                      ScanSettings(vehicle_models={"locomotive": "surrogate",
                                                   "wagon": "locomotive_fraction"}),
                      vehicle_surrogates={WAGON: unused})
    assert kept.summary["wagon_model"]["name"] == "locomotive_fraction" and not unused.calls


def test_wagons_get_their_own_speed_and_flong_at_notch_zero(short_train):
    loco, wagon = FakeSurrogate(constant(50.0)), _wagon_fake()
    scan_route(_route(), short_train, loco, ScanSettings(), vehicle_surrogates={WAGON: wagon})
    (lc,), (wc,) = loco.calls, wagon.calls
    n_samples = len(lc) // 4
    assert len(wc) == 16 * n_samples                 # 16 wagons, every sample
    assert (wc["notch"] == 0).all() and (lc["notch"] != 0).any()
    f = wc["coupler_force_n"].to_numpy().reshape(16, n_samples)
    v = wc["speed_m_s"].to_numpy().reshape(16, n_samples)
    # each wagon its own FLong and speed (the LTS's, at the wagon's centre)
    assert np.ptp(f, axis=0).max() > 100.0 and np.ptp(v, axis=0).max() > 0.0
    loco_f = lc["coupler_force_n"].to_numpy().reshape(4, n_samples)
    assert not np.isin(f, loco_f).any()
    # the track is the same for every vehicle
    track = wc[["curvature_1_m", "cant_m", "friction_coefficient"]].to_numpy()
    assert_allclose(track.reshape(16, n_samples, 3)[0],
                    lc[["curvature_1_m", "cant_m", "friction_coefficient"]].to_numpy()[
                        :n_samples])


def test_predict_in_groups_gives_the_same_segments(short_train):
    loco = FakeSurrogate(constant(50.0))

    def tg(c, k):
        kk = c["curvature_1_m"].to_numpy()[:, None] * np.linspace(1.0, 2.0, k)[None, :]
        return 30.0 + 2e4 * kk + 1e-4 * c["coupler_force_n"].to_numpy()[:, None]

    one = FakeSurrogate(tg, n_wheels=8)
    many = FakeSurrogate(tg, n_wheels=8)
    off = wheelset_offsets_m(WAGON)
    a = scan_route(_route(), short_train, loco,
                   ScanSettings(vehicle_models={"locomotive": "surrogate",
                                                WAGON: SurrogateDamageModel(
                                                    one, wheelset_offsets_m=off)}))
    b = scan_route(_route(), short_train, loco,
                   ScanSettings(vehicle_models={"locomotive": "surrogate",
                                                WAGON: SurrogateDamageModel(
                                                    many, wheelset_offsets_m=off,
                                                    max_rows=100)}))
    assert len(one.calls) == 1 and len(many.calls) == 16     # one wagon (79 rows) per call
    pd.testing.assert_frame_equal(a.segments, b.segments)


def test_a_surrogate_of_another_vehicle_is_refused(short_train):
    with pytest.raises(InputError) as err:        # a wagon surrogate for the locomotives
        scan_route(_route(), short_train, _wagon_fake(), ScanSettings())
    assert err.value.field == "model"
    other = _wagon_fake()
    other.vehicle_ = dataclasses.replace(other.vehicle_, name="wagon_coal_100t")
    with pytest.raises(InputError) as err:        # another wagon type's surrogate
        scan_route(_route(), short_train, FakeSurrogate(constant(50.0)), ScanSettings(),
                   vehicle_surrogates={WAGON: other})
    assert err.value.field == "vehicle_models" and "wagon_coal_100t" in err.value.reason


@pytest.fixture(scope="module")
def tiny_wagon_model(tmp_path_factory):
    plan = sobol_plan(256, seed=7, vehicle=WAGON)[list(COLUMNS)]
    model = TgammaEnsemble(n_members=2, hidden=(8,), max_epochs=5, batch_size=64).fit(
        plan, analytic_wagon_tgamma(plan), vehicle=WAGON)
    return model.save(tmp_path_factory.mktemp("m") / "tgamma_wagon_test")


def test_cli_wagon_model_options(tmp_path, tiny_wagon_model, capsys):
    route = _write_route(tmp_path / "r.csv", GOOD)
    text = TRAIN_FILE.read_text()
    for old, new in (("count = 106", "count = 6"), ("count = 54", "count = 3")):
        text = text.replace(old, new)
    train = tmp_path / "train.toml"
    train.write_text(text)
    base = ["scan", str(route), "--train", str(train), "--quiet", "--end-m", "1200"]
    assert main([*base, "--out", str(tmp_path / "a"), "--wagon-surrogate",
                 str(tiny_wagon_model)]) == 0
    printed = capsys.readouterr().out
    s = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert s["wagon_model"]["name"] == "surrogate" and s["wagon_model"]["vehicle"] == WAGON
    assert s["wagon_model"]["path"] == str(tiny_wagon_model)
    assert s["wagon_model"]["stale"] is True      # not trained on the wagon physics
    assert s["vehicle_models"][WAGON]["path"] == str(tiny_wagon_model)
    assert "their own surrogate" in printed and "STALE" in printed
    assert main([*base, "--out", str(tmp_path / "b"), "--wagon-surrogate",
                 str(tiny_wagon_model), "--wagon-model", "fraction"]) == 0
    s = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert s["wagon_model"]["name"] == "locomotive_fraction"
    assert "the paper's rule" in capsys.readouterr().out


def test_out_of_domain_warned_once_per_vehicle_batch(short_train, caplog):
    import logging

    model_log = logging.getLogger(__name__)

    class Warns(FakeSurrogate):
        """Flags every row on a curve and warns per call, as TgammaEnsemble.predict does."""

        def predict(self, conditions):
            out = super().predict(conditions)
            model_log.warning("%d of %d conditions outside the training domain (first: row %d,"
                              " %s)", int(out["out_of_domain"].sum()), len(out), 1, "x")
            model_log.warning("another warning")
            return out

    wagon = Warns(constant(45.0), n_wheels=8,
                  ood=lambda c: c["curvature_1_m"].to_numpy() != 0)
    wagon.vehicle_ = surrogate_vehicle(WAGON)
    with caplog.at_level(logging.WARNING):
        res = scan_route(_route(), short_train, FakeSurrogate(constant(50.0)),
                         ScanSettings(vehicle_models={
                             "locomotive": "surrogate",
                             WAGON: SurrogateDamageModel(wagon, max_rows=100)}))
    msgs = [r.getMessage() for r in caplog.records]
    assert not any("outside the training domain (first" in m for m in msgs)
    assert sum(m == "another warning" for m in msgs) == len(wagon.calls)   # others kept
    (line,) = [m for m in msgs if "outside the surrogate's training domain" in m]
    n = sum(len(c) for c in wagon.calls)
    flagged = sum(int((c["curvature_1_m"] != 0).sum()) for c in wagon.calls)
    assert line.startswith(f"{flagged} of {n} conditions of 16 vehicle(s)")
    assert "curvature_1_m" in line and res.summary["out_of_domain"]["segments"] > 0
