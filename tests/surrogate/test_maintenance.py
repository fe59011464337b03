"""Tests of the scan on the store (surrogate.maintenance): the re-accounting from a damage
state equals a scan started from it, ``scan --db`` starts from the store's state and saves the
run, the plan from a stored scan, the state along a route, recorded traffic, typed records."""

import datetime as dt
import json

import numpy as np
import pandas as pd
import pytest
from numpy.testing import assert_allclose

from physics.errors import InputError
from physics.params import DATA_DIR
from surrogate import maintenance as mt
from surrogate import store as st
from surrogate.cli import main
from surrogate.ingest import ingest, severity_from_depth
from surrogate.scan import ScanSettings, scan_route
from tests.surrogate.store_db import db_url, sqlite_url  # noqa: F401 - fixtures
from tests.surrogate.test_scan import (  # noqa: F401 - fixture
    FakeSurrogate,
    _route,
    curvature_dependent,
    short_train,
)

TODAY = dt.date(2026, 1, 31)


def _files(tmp_path):
    """A 3 km route file and a 20-vehicle train file (the shipped train's pattern)."""
    route = tmp_path / "test_route.csv"
    _route().to_frame().to_csv(route, index=False)
    text = (DATA_DIR / "trains" / "ahmad2023_4l160w.toml").read_text()
    text = text.replace('name = "ahmad2023_4l160w"', 'name = "short"')
    text = text.replace("count = 106", "count = 10").replace("count = 54", "count = 6")
    assert 'name = "short"' in text and "count = 10\n" in text
    train = tmp_path / "short.toml"
    train.write_text(text)
    return route, train


def test_apply_damage_state_equals_a_scan_started_from_it(short_train):  # noqa: F811
    route = _route()
    model = FakeSurrogate(curvature_dependent)
    settings = ScanSettings(traffic_mgt_per_year=40.0, as_of="2025-06-01")
    # a state on another grid (200 m stretches), as an inspection-based estimate might be
    state = pd.DataFrame({"start_m": np.arange(0, 3000, 200.0),
                          "end_m": np.arange(200, 3001, 200.0), "rail": "left",
                          "damage": np.linspace(0.0, 0.8, 15)})
    state = pd.concat([state, state.assign(rail="right", damage=state["damage"][::-1].values)],
                      ignore_index=True)
    direct = scan_route(route, short_train, model, settings, initial_damage=state)
    fresh = scan_route(route, short_train, model, settings)
    again = mt.apply_damage_state(fresh, state, settings)
    cols = [c for c in direct.segments.columns]
    pd.testing.assert_frame_equal(again.segments[cols], direct.segments, check_exact=False,
                                  rtol=1e-12)
    pd.testing.assert_frame_equal(again.grinding_plan, direct.grinding_plan, check_exact=False,
                                  rtol=1e-12)
    assert again.summary["totals"]["left"]["min_mgt_to_heavy"] == pytest.approx(
        direct.summary["totals"]["left"]["min_mgt_to_heavy"])
    assert again.summary["grinding"] == direct.summary["grinding"]
    assert again.summary["initial_damage"]["max"] == pytest.approx(0.8)
    with pytest.raises(InputError) as e:
        mt.apply_damage_state(fresh, state, ScanSettings(rail_grade="normal"))
    assert e.value.field == "rail_grade"


def test_recorded_traffic_per_year(sqlite_url, tmp_path):  # noqa: F811
    route, _ = _files(tmp_path)
    (tmp_path / "t.csv").write_text(
        "date,end_date,route,train,passes,mgt\n"
        "2025-01-01,,test_route,short,10,\n"
        "2025-01-01,2025-01-31,test_route,,,3.1\n")
    with st.open_store(sqlite_url) as s:
        assert mt.recorded_traffic_mgt_per_year(s, "test_route", TODAY) is None  # no route
        ingest("traffic", tmp_path / "t.csv", store=s, route_file=route, today=TODAY)
        with pytest.raises(InputError):       # passes of a train of unknown mass
            mt.recorded_traffic_mgt_per_year(s, "test_route", TODAY)
        rate = mt.recorded_traffic_mgt_per_year(s, "test_route", TODAY,
                                                train_masses_kg={"short": 2.0e6})
        # 31 days of records (the window starts at the first record): 10 passes of 2,000 t
        # and 3.1 MGT, scaled to a year of 365.25 days
        assert rate == pytest.approx((10 * 2.0e6 / 1e9 + 3.1) * 365.25 / 31)
        # as of mid-January: half the month's MGT, 15 days
        rate = mt.recorded_traffic_mgt_per_year(s, "test_route", dt.date(2025, 1, 15),
                                                train_masses_kg={"short": 2.0e6})
        assert rate == pytest.approx((0.02 + 3.1 * 15 / 31) * 365.25 / 15)
        # a year after the records: the last records' window, not zero
        later = mt.recorded_traffic_mgt_per_year(s, "test_route", dt.date(2026, 1, 20),
                                                 train_masses_kg={"short": 2.0e6})
        assert later == pytest.approx((10 * 2.0e6 / 1e9 + 3.1) * 365.25 / 31)


def test_scan_with_store_starts_from_the_state_and_saves(db_url, tmp_path):  # noqa: F811
    route, train = _files(tmp_path)
    with st.open_store(db_url) as s:
        first = mt.scan_with_store(route, s, train_path=train,
                                   settings=ScanSettings(as_of="2025-01-01"))
        assert first.state is None and first.scan_id is not None
        assert (first.result.segments["initial_damage"] == 0).all()
        assert first.result.summary["store"]["scan_id"] == first.scan_id
        assert first.traffic_source is None
        scans = st.list_scans(s, route="test_route")
        assert list(scans["scan_id"]) == [first.scan_id] and scans["train"].iloc[0] == "short"
        (tmp_path / "t.csv").write_text("date,route,train,passes\n"
                                        "2025-01-01,test_route,short,400\n"
                                        "2025-06-01,test_route,short,300\n")
        (tmp_path / "g.csv").write_text("date,route,start_m,end_m,rail,metal_removed_mm\n"
                                        "2025-03-01,test_route,1000,1500,left,0.3\n")
        ingest("traffic", tmp_path / "t.csv", store=s, today=TODAY)
        ingest("grinding", tmp_path / "g.csv", store=s, today=TODAY)
        second = mt.scan_with_store(route, s, train_path=train,
                                    settings=ScanSettings(as_of="2025-12-31"))
        seg = second.result.segments
        # the state: today's damage per pass of the scanned train over the recorded traffic
        expect = st.damage_state(s, "test_route", "2025-12-31", segments=seg,
                                 rates={"short": seg})
        assert_allclose(seg["initial_damage"], expect["damage"].clip(lower=0), rtol=1e-12)
        dpp = seg.set_index(["rail", "start_m"])["damage_per_pass"]
        one = seg.set_index(["rail", "start_m"])
        # ground on 1 March on the left rail 1000-1480 m: only the 300 June passes count
        assert one.loc[("left", 1200.0), "initial_damage"] == pytest.approx(
            max(0.0, 300 * dpp[("left", 1200.0)]))
        assert one.loc[("right", 1200.0), "initial_damage"] == pytest.approx(
            max(0.0, 700 * dpp[("right", 1200.0)]))
        assert pd.notna(one.loc[("left", 1200.0), "last_ground"])
        assert pd.isna(one.loc[("right", 1200.0), "last_ground"])
        # MGT to heavy counts from the state: less than from new rail where damaged
        worn = (seg["initial_damage"] > 0) & np.isfinite(seg["mgt_to_heavy"])
        assert worn.any()
        fresh = first.result.segments.set_index(["rail", "start_m"])["mgt_to_heavy"]
        assert (seg.loc[worn, "mgt_to_heavy"].to_numpy()
                < fresh.loc[one.index[worn.to_numpy()]].to_numpy()).all()
        # dates from the recorded traffic (no traffic given)
        assert second.traffic_source == "records"
        assert second.result.summary["store"]["traffic_mgt_per_year"] > 0
        assert seg.loc[worn, "date_heavy"].notna().all()
        assert len(st.list_scans(s, route="test_route")) == 2
        # the plan of the stored scan from the same state gives the same levels and sites
        plan = mt.plan_from_stored_scan(s, second.scan_id, "2025-12-31")
        back = plan.result.segments.set_index(["rail", "start_m"]).loc[one.index]
        assert_allclose(back["mgt_to_heavy"], one["mgt_to_heavy"], rtol=1e-9)
        assert len(plan.result.grinding_plan) == len(second.result.grinding_plan)
        # the state along the route: crack depth 2 mm x Miner sum and its Table 1 class
        state = mt.rail_state(s, "test_route", dt.date(2025, 12, 31))
        assert_allclose(state["crack_depth_mm"], 2.0 * state["damage"])
        assert list(state["state_severity"]) == [severity_from_depth(d)
                                                 for d in state["crack_depth_mm"]]
        assert state.attrs["scan_id"] == second.scan_id


def test_rail_state_needs_a_scan(sqlite_url, tmp_path):  # noqa: F811
    route, _ = _files(tmp_path)
    (tmp_path / "g.csv").write_text("date,route,start_m,end_m,rail,metal_removed_mm\n"
                                    "2025-03-01,test_route,1000,1500,left,0.3\n")
    with st.open_store(sqlite_url) as s:
        ingest("grinding", tmp_path / "g.csv", store=s, route_file=route, today=TODAY)
        with pytest.raises(InputError) as e:
            mt.rail_state(s, "test_route")
        assert "no scan" in str(e.value)


def test_typed_records_go_through_ingest(sqlite_url, tmp_path):  # noqa: F811
    route, _ = _files(tmp_path)
    rec = {"date": dt.date(2025, 5, 1), "route": "test_route", "start_m": 100.0,
           "end_m": 400.0, "rail": "both", "metal_removed_mm": 0.25}
    text = mt.form_record_csv("grinding", rec)
    assert text.splitlines()[0] == "date,route,start_m,end_m,rail,metal_removed_mm"
    with st.open_store(sqlite_url) as s:
        f = tmp_path / "form.csv"
        f.write_text(text)
        r = ingest("grinding", f, store=s, route_file=route, today=TODAY)
        assert r.n_new == 2                                   # "both": one record a rail
        g = st.records(s, "grinding", "test_route")
        assert_allclose(g["metal_removed_m"], 0.25e-3)
        bad = dict(rec, start_m=500.0)                         # end before start
        f.write_text(mt.form_record_csv("grinding", bad))
        before = len(st.list_ingests(s))
        with pytest.raises(InputError) as e:
            ingest("grinding", f, store=s, today=TODAY)
        assert e.value.row == 2
        assert len(st.list_ingests(s)) == before
        insp = {"date": dt.date(2025, 5, 2), "route": "test_route", "chainage_m": 250.0,
                "rail": "left", "method": "visual", "severity": "light", "crack_depth_mm": None}
        f.write_text(mt.form_record_csv("inspections", insp))
        assert ingest("inspections", f, store=s, today=TODAY).n_new == 1
    with pytest.raises(InputError):
        mt.form_record_csv("runs", {})
    with pytest.raises(InputError):
        mt.form_record_csv("grinding", {"depth": 1})


def test_cli_scan_db(sqlite_url, tmp_path, capsys):  # noqa: F811
    route, train = _files(tmp_path)
    out = tmp_path / "out"
    assert main(["scan", str(route), "--train", str(train), "--out", str(out), "--db",
                 sqlite_url, "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "scan 1 saved" in text
    summary = json.loads((out / "summary.json").read_text())
    assert summary["store"]["scan_id"] == 1 and summary["initial_damage"]["source"] == "none"
    with st.open_store(sqlite_url) as s:
        assert len(st.list_scans(s)) == 1
    assert main(["scan", str(route), "--out", str(tmp_path / "o2"), "--db", sqlite_url,
                 "--initial-damage", str(route)]) == 2
    assert main(["scan", str(route), str(route), "--out", str(tmp_path / "o3"), "--db",
                 sqlite_url]) == 2
    err = capsys.readouterr().err
    assert "--initial-damage" in err and "single route" in err
    assert not (tmp_path / "o2").exists() and not (tmp_path / "o3").exists()


def test_scan_with_store_serves_the_registry_model_and_calibration(sqlite_url, tmp_path):  # noqa: F811
    """``scan --db`` scans with the registry's served model (verified by hash) and applies the
    served damage calibration of the rail grade; the saved scan names both."""
    route, train = _files(tmp_path)
    with st.open_store(sqlite_url) as s:
        served = st.served_model_entry(s)
        with s.begin() as conn:
            cid = st.add_calibration(
                conn, version="cal-test", rail_grade="premium", method="isotonic",
                parameters={"knots": {"damage": [0.0, 1.0], "depth_mm": [0.0, 4.0]}},
                uncertainty={"residual_by_class": {"class": ["none", "light", "medium",
                                                             "heavy", "severe"],
                                                   "q05_mm": [0.0, -0.2, -0.3, -0.5, -1.0],
                                                   "q95_mm": [0.1, 0.2, 0.3, 0.5, 1.0]}},
                cv_metrics={}, inspections_hash="x", serve=True)
        run = mt.scan_with_store(route, s, train_path=train,
                                 settings=ScanSettings(as_of="2025-01-01"))
        summary, seg = run.result.summary, run.result.segments
        assert summary["calibration"]["version"] == "cal-test"
        # the state is zero (nothing recorded): calibrated depth 0, class none
        assert (seg["calibrated_crack_depth_mm"] == 0).all()
        assert (seg["calibrated_severity"].astype(str) == "none").all()
        stored = st.list_scans(s, route="test_route").iloc[-1]
        assert int(stored["calibration_id"]) == cid
        assert stored["model_version"] == served["version"]
        assert stored["model_hash"] == served["file_hash"]
        # a served model file changed after registration is refused, naming the file
        with open(f"{served['path']}.pt", "ab") as f:
            f.write(b"\0")
        with pytest.raises(InputError, match="hash|changed|match"):
            mt.scan_with_store(route, s, train_path=train,
                               settings=ScanSettings(as_of="2025-01-01"))
