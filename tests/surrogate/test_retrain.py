"""railtwin retrain: replaying logs, selection, splits, the gates, the registry, the calibration.

A small world keeps it quick: a 12 km route, a train of 2 locomotives and 20 wagons, one
operation log made by the LTS itself, a served model trained on the analytic stand-in physics
(tests/surrogate/analytic.py) over a narrow plan (so the logged conditions are new to it).
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from physics.conditions import COLUMNS, TGAMMA_COLUMNS
from physics.errors import InputError
from physics.params import DATA_DIR
from surrogate import retrain as rt
from surrogate import store as st
from surrogate.doe import ID_COLUMN
from tests.surrogate.analytic import analytic_tgamma
from tests.surrogate.store_db import db_url, sqlite_url  # noqa: F401 - fixtures

ROUTE_CSV = """chainage_m,radius_m,cant_mm,grade_pct,speed_limit_kmh
0,0,0,0,70
3000,0,0,0,70
3100,600,50,0.3,60
4500,600,50,0.3,60
4600,0,0,0,70
7000,0,0,-0.2,70
7100,-900,40,-0.2,70
8400,-900,40,0,70
8500,0,0,0,70
12000,0,0,0,70
"""
ROUTE_NAME = "mini_route"
TRAIN_NAME = "mini_2l20w"


def make_train_file(folder: Path) -> Path:
    """The paper's train file with 1 + 10 + 1 + 10 vehicles (same vehicles and couplings)."""
    text = (DATA_DIR / "trains" / "ahmad2023_4l160w.toml").read_text()
    counts = iter([1, 10, 1, 10])
    text = re.sub(r"(?m)^count = \d+", lambda m: f"count = {next(counts)}", text)
    text = re.sub(r'(?m)^name = ".*"', f'name = "{TRAIN_NAME}"', text, count=1)
    path = folder / f"{TRAIN_NAME}.toml"
    path.write_text(text)
    return path


def make_log(route_path: Path, train_path: Path, out: Path, *, date="2025-03-04",
             run="A", start_m=1500.0, end_m=11000.0) -> Path:
    """An operation log of the lead locomotive from an LTS run with the speed-limit driver."""
    from physics.longitudinal import LongitudinalSimulator, Scenario, SpeedLimitDriver, load_train
    from physics.track import load_route

    route, train = load_route(route_path), load_train(train_path)
    sc = Scenario(name="log", route=route, train=train, driver=SpeedLimitDriver(),
                  start_chainage_m=start_m, end_chainage_m=end_m, initial_speed_m_s=0.0,
                  time_step_s=0.025, record_interval_s=5.0)
    sim = LongitudinalSimulator(sc)
    sim.run()
    f = sim.results()
    lead = f.loc[f["vehicle"] == 1].sort_values("time_s")
    lines = [f"# date = {date}", f"# route = {ROUTE_NAME}", f"# train = {TRAIN_NAME}",
             f"# run = {run}", "time_s,chainage_m,speed_kmh,notch"]
    for r in lead.itertuples():
        lines.append(f"{r.time_s:.1f},{r.position_m:.2f},{r.speed_m_s * 3.6:.3f},{r.notch}")
    out.write_text("\n".join(lines) + "\n")
    return out


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """Route, train, one log, and a served model trained on a narrow analytic plan."""
    from surrogate.doe import sobol_plan
    from surrogate.generate import generate
    from surrogate.train import train

    root = tmp_path_factory.mktemp("world")
    route = root / f"{ROUTE_NAME}.csv"
    route.write_text(ROUTE_CSV)
    train_file = make_train_file(root)
    log = make_log(route, train_file, root / "run_A.csv")
    plan = sobol_plan(256, seed=1)
    plan = plan.loc[plan["speed_m_s"] < 12.0].reset_index(drop=True)  # slow only: runs are new
    plan[ID_COLUMN] = np.arange(len(plan))
    generate(plan=plan, out_dir=root / "training", chunk_size=64, n_jobs=1,
             physics=analytic_tgamma)
    train(root / "training", root / "served", n_members=3, max_epochs=60, patience=20,
          hidden=(32, 32), batch_size=16, baseline=False)
    return {"root": root, "route": route, "train": train_file, "log": log,
            "model": root / "served", "data": root / "training"}


def open_world_store(url, world, tmp_path):
    """A store with the world's route, log and served model."""
    from surrogate.ingest import ingest

    store = st.open_store(url)
    ingest("runs", world["log"], store=store, route_file=world["route"])
    with store.begin() as conn:
        st.add_model_version(conn, world["model"], models_dir=tmp_path / "models", serve=True,
                             reason="the test's served model")
    return store


SETTINGS = rt.RetrainSettings(parts=("surrogate",), budget=40, epochs=30, patience=30,
                              learning_rate=3e-3, chunk_size=8, block_m=400.0,
                              record_interval_s=4.0, held_out_tolerance=0.5,
                              regime_tolerance=0.5)


# ------------------------------------------------------------------------- replaying logs
def test_notch_schedule_holds_each_sample_and_starts_the_train():
    samples = pd.DataFrame({"time_s": [0, 10, 20, 30, 40],
                            "chainage_m": [100.0, 100.0, 104.0, 130.0, 170.0],
                            "speed_m_s": [0.0, 0.0, 1.5, 3.0, 4.0],
                            "notch": [0, 0, 5, 8, 7]})
    driver, first = rt.notch_schedule(samples, 10.0)
    # the replay starts at the last standstill sample; at rest the next sample's notch
    assert first == 1
    assert driver.notch_at(110.0) == 5          # from the standstill at 100 m (+10 m head)
    assert driver.notch_at(113.9) == 5          # held until the next sample's chainage
    assert driver.notch_at(114.0) == 5 and driver.notch_at(139.98) == 5
    assert driver.notch_at(140.0) == 8 and driver.notch_at(179.9) == 8
    assert driver.notch_at(180.0) == 7 and driver.notch_at(1e4) == 7
    with pytest.raises(InputError, match="does not move"):
        rt.notch_schedule(samples.assign(chainage_m=100.0), 10.0)


def test_replay_by_the_logged_notch_tracks_the_logged_speed(world):
    from physics.longitudinal import load_train
    from physics.track import load_route
    from surrogate.ingest import read_run

    _, samples = read_run(world["log"], route=ROUTE_NAME)
    route, train = load_route(world["route"]), load_train(world["train"])
    rep = rt.reconstruct_run(route, train, samples, record_interval_s=2.0)
    tr = rep.tracking
    # the log came from the same LTS (speed-limit driver, 5 s samples): driven by its notch
    # schedule the replay follows it within about 1 km/h (the sampling of the notch)
    assert tr["speed_rms_kmh"] < 1.0 and tr["speed_max_kmh"] < 4.0
    assert abs(tr["time_lts_s"] - tr["time_log_s"]) < 0.02 * tr["time_log_s"]
    c = rep.conditions
    assert set(c["vehicle"]) == {1, 12}                    # both locomotives
    assert np.isfinite(c[list(COLUMNS)].to_numpy(float)).all()
    curve = c.loc[(c["chainage_m"] > 3200) & (c["chainage_m"] < 4400)]
    np.testing.assert_allclose(curve["curvature_1_m"], 1 / 600, rtol=1e-9)
    np.testing.assert_allclose(curve["cant_m"], 0.05, rtol=1e-9)
    # pulling: the lead locomotive's FLong = Fc_rear - Fc_front > 0 under traction
    lead = c.loc[(c["vehicle"] == 1) & (c["notch"] >= 6)]
    assert (lead["coupler_force_n"] > 0).mean() > 0.95
    assert c["friction_coefficient"].eq(0.44).all()


def test_replay_refuses_a_log_off_the_route(world):
    from physics.longitudinal import load_train
    from physics.track import load_route
    from surrogate.ingest import read_run

    _, samples = read_run(world["log"], route=ROUTE_NAME)
    route, train = load_route(world["route"]), load_train(world["train"])
    with pytest.raises(InputError, match="leaves the route"):
        rt.reconstruct_run(route, train, samples.assign(chainage_m=samples["chainage_m"] + 2e4),
                           source="log X")


# ------------------------------------------------------------------------------ selection
def test_selection_takes_out_of_domain_then_most_uncertain_one_per_cell():
    cond = pd.DataFrame({"speed_m_s": [10.0, 10.1, 20.0, 15.0, 0.5, 12.0],
                         "notch": [8, 8, 8, 4, 8, 2], "curvature_1_m": 0.0, "cant_m": 0.0,
                         "friction_coefficient": 0.44,
                         "coupler_force_n": [1e5, 1.01e5, 2e5, 5e4, 3e5, 1e4]})
    pred = pd.DataFrame({f"{c}_std": [1.0, 3.0, 0.5, 2.0, 9.0, 0.1] for c in TGAMMA_COLUMNS})
    pred["out_of_domain"] = [False, False, True, False, True, False]
    pred["out_of_domain_feature"] = ["", "", "speed_m_s", "", "notch", ""]
    got = rt.select_conditions(cond, pred, budget=3)
    # row 4 is too slow; rows 0 and 1 share a cell (the more uncertain, 1, is kept)
    assert list(got.index) == [2, 1, 3]
    assert got["reason"].tolist() == ["out of domain: speed_m_s", "uncertain", "uncertain"]
    np.testing.assert_allclose(got["std_n"], [0.5, 3.0, 2.0])
    # conditions already in the training set are not picked again
    again = rt.select_conditions(cond, pred, budget=5, exclude=cond.iloc[[2]])
    assert 2 not in again.index and list(again.index) == [1, 3, 5]


def test_block_split_keeps_places_together():
    meta = pd.DataFrame({ID_COLUMN: np.arange(100, 160),
                         "chainage_m": np.tile(np.linspace(0, 9900, 30), 2)})
    s = rt.block_split(meta, block_m=1000.0, test_fraction=0.25, validation_fraction=0.15,
                       seed=0)
    parts = [set(s[k].tolist()) for k in ("train", "validation", "test")]
    assert set().union(*parts) == set(range(100, 160)) and sum(map(len, parts)) == 60
    block = dict(zip(meta[ID_COLUMN], np.floor(meta["chainage_m"] / 1000.0), strict=True))
    seen = [{block[i] for i in p} for p in parts]
    assert not (seen[0] & seen[1]) and not (seen[0] & seen[2]) and not (seen[1] & seen[2])
    assert s["by"] == "block" and s["n_blocks"] == 10 and len(seen[2]) == 2  # 25 % of 10
    few = rt.block_split(meta.assign(chainage_m=5.0), block_m=1000.0, test_fraction=0.25,
                         validation_fraction=0.15, seed=0)
    assert few["by"] == "row" and len(few["test"]) == 15


# ------------------------------------------------------------------------------- the gate
def _m(mae, regime=0.99):
    return {"mae_n": mae, "regime_agreement": regime}


@pytest.mark.parametrize("held, regime, new, decision", [
    (1.01, 0.99, 0.9, "promote"),     # within 2 % on the held-out set, better on new points
    (1.03, 0.99, 0.5, "keep"),        # 3 % worse on the held-out set
    (0.9, 0.985, 0.5, "keep"),        # regime agreement 0.5 points lower
    (0.9, 0.99, 1.0, "keep"),         # not better on the new points (equal)
])
def test_surrogate_gate(held, regime, new, decision):
    served = {"held_out": _m(1.0), "new_points": _m(1.0)}
    cand = {"held_out": _m(held, regime), "new_points": _m(new)}
    got, reason = rt.surrogate_gate(served, cand, held_out_tolerance=0.02,
                                    regime_tolerance=0.003)
    assert got == decision
    assert reason.startswith("not promoted") == (decision == "keep")


def test_settings_are_checked():
    with pytest.raises(InputError, match="parts"):
        rt.RetrainSettings(parts=("wagons",))
    with pytest.raises(InputError) as err:
        rt.RetrainSettings(budget=0)
    assert err.value.field == "budget"
    with pytest.raises(InputError, match="served"):
        rt.RetrainSettings(init="warm")


# -------------------------------------------------------------------- the surrogate part
def test_retrain_promotes_a_candidate_better_on_the_new_points(world, tmp_path,
                                                               db_url):  # noqa: F811
    from surrogate.registry import model_hashes

    with open_world_store(db_url, world, tmp_path) as store:
        served = st.served_model(store)
        before = model_hashes(served["path"])
        r = rt.retrain(store, settings=SETTINGS, work_dir=tmp_path / "work",
                       models_dir=tmp_path / "models", train_path=world["train"],
                       physics=analytic_tgamma, n_jobs=1)
        sur = r["parts"]["surrogate"]
        assert sur["status"] == "done" and sur["n_labelled"] == sur["n_selected"] <= 40
        assert sur["tracking"][0]["used"] and sur["tracking"][0]["speed_rms_kmh"] < 1.0
        m = sur["metrics"]
        # the served model never saw these speeds: the candidate, trained on new points of
        # other blocks, predicts the new test points better
        assert m["candidate"]["new_points"]["mae_n"] < m["served"]["new_points"]["mae_n"]
        assert m["served"]["held_out"]["n"] == m["candidate"]["held_out"]["n"] == len(
            _served_test_ids(world))
        assert sur["decision"] == "promote"
        reg = st.list_models(store).set_index("version")
        assert reg.loc[sur["candidate"], "status"] == "served"
        assert reg.loc[served["version"], "status"] == "retired"
        # the old served model's files are untouched; the new one is served verified
        assert model_hashes(served["path"]) == before
        model, row = st.load_served_model(store)
        assert row["version"] == sur["candidate"]
        side = model.metadata_
        assert side["dataset_hash"] == sur["training_set_hash"]
        assert len(side["training_set"]["parts"]) == 2
        # the held-out set only grows: the served model's test ids and the new test points
        assert set(side["split"]["test_ids"]) >= set(_served_test_ids(world))
        assert len(side["split"]["test_ids"]) == len(_served_test_ids(world)) + sur[
            "new_split"]["test"]
        gates = st.list_gate_decisions(store)
        assert gates["gate"].tolist() == ["surrogate"]
        assert gates["decision"].tolist() == ["promote"]
        g = gates.iloc[0]
        assert g["candidate_metrics"]["held_out"]["mae_n"] == pytest.approx(
            m["candidate"]["held_out"]["mae_n"])
        assert g["served_metrics"]["version"] == served["version"]
        runs = st.list_retrain_runs(store)
        assert runs["status"].tolist() == ["done"]
        assert runs["candidate_model_id"].iloc[0] == row["id"]
        # the same logs again: nothing new to learn, nothing recomputed
        again = rt.retrain(store, settings=SETTINGS, work_dir=tmp_path / "work",
                           models_dir=tmp_path / "models", train_path=world["train"],
                           physics=analytic_tgamma, n_jobs=1)
        assert again["parts"]["surrogate"]["status"] == "skipped"
        assert "nothing new" in again["parts"]["surrogate"]["reason"]
        assert st.served_model(store)["version"] == sur["candidate"]


def test_labels_on_a_dask_cluster_and_a_candidate_from_scratch(world, tmp_path,
                                                               sqlite_url):  # noqa: F811
    distributed = pytest.importorskip("distributed")
    settings = dataclasses.replace(SETTINGS, budget=16, init="scratch")
    with open_world_store(sqlite_url, world, tmp_path) as store, distributed.LocalCluster(
            n_workers=1, threads_per_worker=2, processes=False,
            dashboard_address=None) as cluster:
        r = rt.retrain(store, settings=settings, work_dir=tmp_path / "work",
                       models_dir=tmp_path / "models", train_path=world["train"],
                       physics=analytic_tgamma, scheduler=cluster.scheduler_address)
        sur = r["parts"]["surrogate"]
        assert sur["status"] == "done" and sur["n_labelled"] == sur["n_selected"] == 16
        assert st.list_gate_decisions(store)["gate"].tolist() == ["surrogate"]
        runs = st.list_retrain_runs(store)
        assert runs["settings"].iloc[0]["scheduler"] == cluster.scheduler_address
        with st.open_store(sqlite_url) as again:  # the candidate's sidecar says how it began
            row = st.list_models(again).iloc[-1]
            assert row["metrics"]["metrics"]["gate"]["candidate"]["new_points"]["n"] > 0
        from surrogate.registry import read_sidecar

        assert read_sidecar(row["path"])["retrain"]["init"] == "scratch"


def _served_test_ids(world):
    from surrogate.registry import read_sidecar

    return read_sidecar(world["model"])["split"]["test_ids"]


class _Interrupt(BaseException):
    """Stands for the process being stopped (not an error of the physics)."""


def test_interrupted_labelling_resumes_without_recomputing(world, tmp_path, sqlite_url,  # noqa: F811
                                                           monkeypatch):
    import surrogate.generate as gen

    calls, stop = [], [3]
    original = gen.run_chunk

    def counting(physics, chunk, **kw):  # generate's chunk runner, stopped at the third chunk
        calls.append(len(chunk))
        if len(calls) == stop[0]:
            stop[0] = None
            raise _Interrupt
        return original(physics, chunk, **kw)

    monkeypatch.setattr(gen, "run_chunk", counting)
    with open_world_store(sqlite_url, world, tmp_path) as store:
        kw = dict(settings=SETTINGS, work_dir=tmp_path / "work", models_dir=tmp_path / "models",
                  train_path=world["train"], physics=analytic_tgamma, n_jobs=1)
        with pytest.raises(_Interrupt):
            rt.retrain(store, **kw)
        assert st.list_retrain_runs(store)["status"].tolist() == ["running"]
        assert st.served_model(store)["promoted_reason"] == "the test's served model"
        done_before = sum(calls[:2])
        calls.clear()
        r = rt.retrain(store, **kw)["parts"]["surrogate"]
        # the two chunks labelled before the interruption are not labelled again
        assert r["n_labelled"] == r["n_selected"] - done_before == sum(calls)
        assert st.list_retrain_runs(store)["status"].tolist() == ["failed", "done"]
        assert "interrupted" in st.list_retrain_runs(store)["message"].iloc[0]


def test_labels_from_another_physics_are_refused(world, tmp_path, sqlite_url):  # noqa: F811
    def other(conditions):
        return analytic_tgamma(conditions) * 1.1

    with open_world_store(sqlite_url, world, tmp_path) as store:
        with pytest.raises(InputError, match="cannot mix them"):
            rt.retrain(store, settings=SETTINGS, work_dir=tmp_path / "work",
                       models_dir=tmp_path / "models", train_path=world["train"],
                       physics=other, n_jobs=1)
        runs = st.list_retrain_runs(store)
        assert runs["status"].tolist() == ["failed"] and "cannot mix" in runs["message"][0]
        assert len(st.list_models(store)) == 1


def test_a_second_retrain_on_the_same_work_folder_is_refused(tmp_path, sqlite_url):  # noqa: F811
    from surrogate.atomic import locked

    with st.open_store(sqlite_url) as store, locked(tmp_path / "work"):
        with pytest.raises(InputError, match="in use by another railtwin process"):
            rt.retrain(store, work_dir=tmp_path / "work")
        assert st.list_retrain_runs(store).empty


# ------------------------------------------------------------------ the damage calibration
def _calibration_store(url, tmp_path, relation, *, seed=0):
    """A store with a scanned route, traffic, grinding and inspections whose depth follows
    ``relation(damage, rng)`` [mm]."""
    from surrogate.ingest import severity_from_depth

    route = tmp_path / f"{ROUTE_NAME}.csv"
    route.write_text(ROUTE_CSV)
    edges = np.arange(0.0, 12000.0 + 1, 40.0)
    rng = np.random.default_rng(seed)
    rate = np.where(rng.random(len(edges) - 1) < 0.6, rng.lognormal(-9.5, 1.0,
                                                                      len(edges) - 1), 0.0)
    seg = pd.concat([pd.DataFrame({"start_m": edges[:-1], "end_m": edges[1:], "rail": rail,
                                   "damage_per_pass": rate * (1.0 if rail == "left" else 0.5),
                                   "damage_per_mgt": rate * 65.0})
                     for rail in ("left", "right")], ignore_index=True)
    store = st.open_store(url)
    st.save_scan(store, route=route, train=TRAIN_NAME, segments=seg, physics_version="p",
                 settings={"rail_grade": "premium"})
    first, last = dt.date(2024, 1, 1), dt.date(2025, 12, 31)
    traffic = pd.DataFrame({"route": ROUTE_NAME, "start_date": [first], "end_date": [last],
                            "train": TRAIN_NAME, "passes": [4000], "traffic_mass_kg": [np.nan]},
                           index=[2])
    sites = rng.choice(np.arange(20.0, 11980.0, 40.0), size=40, replace=False)
    rows = []
    for day in (dt.date(2024, 12, 1), dt.date(2025, 12, 1)):
        state = st.accumulated_damage(seg, {TRAIN_NAME: (seg["damage_per_pass"].to_numpy(),
                                                          seg["damage_per_mgt"].to_numpy())},
                                      traffic, pd.DataFrame(columns=["date", "rail", "start_m",
                                                                     "end_m"]), day)
        for c in sites:
            for rail in ("left", "right"):
                d = state.loc[(state["rail"] == rail) & (state["start_m"] <= c)
                              & (state["end_m"] > c), "damage"].iloc[0]
                depth = max(0.0, relation(d, rng))
                rows.append({"route": ROUTE_NAME, "date": day, "chainage_m": c, "rail": rail,
                             "method": "eddy_current", "severity": severity_from_depth(depth),
                             "crack_depth_m": depth * 1e-3})
    insp = pd.DataFrame(rows, index=np.arange(2, len(rows) + 2))
    with store.begin() as conn:
        rid = {ROUTE_NAME: st.register_route(conn, route).route_id}
        st.add_records(conn, "traffic", traffic, file="t.csv", file_hash="t", route_ids=rid)
        st.add_records(conn, "inspections", insp, file="i.csv", file_hash="i", route_ids=rid)
    return store


def test_calibration_learns_a_monotone_relation_and_is_kept(tmp_path, db_url):  # noqa: F811
    # cracks 0.8 mm per unit of Miner damage after an incubation of 0.3, instead of 2 mm
    settings = rt.RetrainSettings(parts=("calibration",))
    with _calibration_store(db_url, tmp_path,
                            lambda d, rng: 0.8 * max(d - 0.3, 0.0) + rng.normal(0, 0.05)) as s:
        r = rt.retrain(s, settings=settings, work_dir=tmp_path / "work")
        cal = r["parts"]["calibration"]
        assert cal["status"] == "done" and cal["decision"] == "promote"
        cv = cal["cv"]
        assert cv["calibrated"]["class_mae"] < cv["uncalibrated"]["class_mae"]
        assert cv["calibrated"]["depth_mae_mm"] < 0.5 * cv["uncalibrated"]["depth_mae_mm"]
        row = st.served_calibration(s, "premium")
        assert row["version"] == cal["version"] and row["status"] == "served"
        from surrogate.scan.calibration import DamageCalibration

        c = DamageCalibration.from_record(row)
        # the fitted map recovers the relation: no crack below the incubation, ~0.8 mm/unit
        assert c.depth(0.1) < 0.1
        assert c.depth(2.3) == pytest.approx(1.6, abs=0.25)
        lo, hi = c.interval(np.array([2.3]))
        assert lo[0] < c.depth(2.3) < hi[0]
        gates = st.list_gate_decisions(s)
        assert gates["gate"].tolist() == ["calibration"]
        # the same inspections again: not fitted twice
        again = rt.retrain(s, settings=settings, work_dir=tmp_path / "work")
        assert again["parts"]["calibration"]["status"] == "skipped"


def test_calibration_no_better_than_none_is_not_kept(tmp_path, sqlite_url):  # noqa: F811
    settings = rt.RetrainSettings(parts=("calibration",))
    # the inspections find exactly the damage model's own depth (2 mm x Miner damage): no
    # calibration classes every inspection right, a fitted one cannot do better
    with _calibration_store(sqlite_url, tmp_path, lambda d, rng: 2.0 * d, seed=1) as s:
        cal = rt.retrain(s, settings=settings, work_dir=tmp_path / "w")["parts"]["calibration"]
        assert cal["cv"]["uncalibrated"]["class_mae"] == 0.0
        assert cal["decision"] == "keep" and cal["reason"].startswith("not kept")
        assert st.served_calibration(s, "premium") is None
        assert st.list_calibrations(s)["status"].tolist() == ["candidate"]
        assert st.list_gate_decisions(s)["decision"].tolist() == ["keep"]


def test_calibration_knots_predict_as_sklearn_and_apply_to_a_scan():
    from sklearn.isotonic import IsotonicRegression

    from surrogate.scan import ScanResult
    from surrogate.scan.calibration import (
        CALIBRATED_COLUMNS,
        DamageCalibration,
        apply_calibration,
        severity_of_depth,
    )

    rng = np.random.default_rng(0)
    x = rng.random(200) * 3
    y = np.clip(x ** 1.5 + rng.normal(0, 0.3, 200), 0, None)
    knots = rt.fit_isotonic(x, y)
    ref = IsotonicRegression(y_min=0.0, out_of_bounds="clip").fit(x, y)
    probe = np.linspace(-1, 4, 57)
    cal = DamageCalibration(version="v", rail_grade="premium", method="isotonic",
                            damage=tuple(knots["damage"]), depth_mm=tuple(knots["depth_mm"]),
                            residual_bins=("none", "light", "medium", "heavy", "severe"),
                            residual_q05_mm=(-0.1,) * 5, residual_q95_mm=(0.2,) * 5, id=7)
    np.testing.assert_allclose(cal.depth(probe), ref.predict(probe), atol=1e-12)
    assert list(severity_of_depth([0.0, 0.2, 0.5, 1.0, 2.9, 3.0, 3.1, np.nan])) == [
        "none", "light", "medium", "medium", "heavy", "heavy", "severe", None]
    seg = pd.DataFrame({"start_m": [0.0, 40.0], "end_m": [40.0, 80.0], "rail": "left",
                        "initial_damage": [0.0, 2.5]})
    res = apply_calibration(ScanResult(seg, pd.DataFrame(), {"accounting": {
        "rail_grade": "premium"}, "columns": {}}), cal)
    assert set(CALIBRATED_COLUMNS) <= set(res.segments.columns)
    assert res.summary["calibration"]["version"] == "v" and res.summary["calibration"]["id"] == 7
    np.testing.assert_allclose(res.segments["calibrated_crack_depth_mm"], cal.depth([0, 2.5]))
    assert (res.segments["calibrated_crack_depth_p95_mm"]
            >= res.segments["calibrated_crack_depth_mm"]).all()
    with pytest.raises(InputError, match="normal rail"):
        apply_calibration(res, dataclasses.replace(cal, rail_grade="normal"))


def test_cli_retrain_bad_option_is_one_line(capsys, tmp_path):
    from surrogate.cli import main

    assert main(["retrain", "--budget", "0", "--db", str(tmp_path / "x.db"), "--work",
                 str(tmp_path / "w")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "budget" in err[0]


def test_fine_tuning_starts_from_the_given_weights_and_scalers():
    from surrogate.doe import sobol_plan
    from surrogate.model import TgammaEnsemble

    plan = sobol_plan(96, seed=2)[list(COLUMNS)]
    y = analytic_tgamma(plan)
    base = TgammaEnsemble(n_members=2, hidden=(16,), max_epochs=30, random_state=1).fit(plan, y)
    more = sobol_plan(32, seed=3)[list(COLUMNS)]
    tuned = TgammaEnsemble(n_members=2, hidden=(16,), max_epochs=1, learning_rate=1e-12,
                           random_state=5).fit(more, analytic_tgamma(more), init_from=base)
    # one step at a negligible rate: the weights and scalers are the base model's
    np.testing.assert_allclose(tuned.feature_scale_, base.feature_scale_)
    np.testing.assert_allclose(tuned.predict(plan)[list(TGAMMA_COLUMNS)],
                               base.predict(plan)[list(TGAMMA_COLUMNS)], atol=1e-3)
    with pytest.raises(InputError, match="cannot start from a model") as err:
        TgammaEnsemble(n_members=2, hidden=(8,), max_epochs=1).fit(more, analytic_tgamma(more),
                                                                   init_from=base)
    assert err.value.field == "init_from"
