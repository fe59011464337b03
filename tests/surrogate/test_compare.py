"""Tests of the comparison of two scans (surrogate.compare): the difference table, the per-rail
side by side, the scenario differences, reading scan folders back, and ``railtwin compare``."""

import json

import numpy as np
import pandas as pd
import pytest
from numpy.testing import assert_allclose

from physics.errors import InputError
from surrogate.cli import main
from surrogate.compare import compare_scans, compare_to_dir, read_scan_dir, scenario_differences
from surrogate.scan import ScanSettings, scan_route, write_outputs
from tests.surrogate.test_scan import (  # noqa: F401 - fixture
    FakeSurrogate,
    _route,
    constant,
    curvature_dependent,
    short_train,
)


@pytest.fixture(scope="module")
def two_scans(short_train):  # noqa: F811
    route = _route()
    a = scan_route(route, short_train, FakeSurrogate(constant(50.0)), ScanSettings())
    b = scan_route(route, short_train, FakeSurrogate(curvature_dependent),
                   ScanSettings(rail_grade="premium", friction_coefficient=0.3))
    return a, b


def test_difference_table_is_b_minus_a(two_scans):
    a, b = two_scans
    c = compare_scans(a, b, labels=("dry", "wet"))
    seg = c.segments
    assert len(seg) == len(a.segments)
    key = ["start_m", "rail"]
    sa = a.segments.assign(rail=a.segments["rail"].astype(str)).set_index(key)
    sb = b.segments.assign(rail=b.segments["rail"].astype(str)).set_index(key)
    s = seg.set_index(key)
    for col in ("rcf_per_100mgt", "tgamma_n", "damage_per_pass", "mean_speed_kmh"):
        assert_allclose(s[f"{col}_a"], sa.loc[s.index, col])
        assert_allclose(s[f"{col}_b"], sb.loc[s.index, col])
        assert_allclose(s[f"{col}_diff"], sb.loc[s.index, col] - sa.loc[s.index, col])
    levels = ["none", "light", "medium", "heavy", "severe"]
    code = {k: i for i, k in enumerate(levels)}
    expect = [code[str(y)] - code[str(x)] for x, y in
              zip(sa.loc[s.index, "severity"], sb.loc[s.index, "severity"], strict=True)]
    assert list(s["severity_change"]) == expect
    assert (s["severity_change"] != 0).any()


def test_mgt_difference_keeps_never_apart():
    a = pd.DataFrame({"start_m": [0.0, 40.0, 80.0, 120.0], "end_m": [40.0, 80.0, 120.0, 160.0],
                      "rail": ["left"] * 4, "high_low": [""] * 4, "curvature_1_m": [0.0] * 4,
                      "severity": ["heavy", "heavy", "none", "none"],
                      "rcf_per_100mgt": [5e-6, 5e-6, -1e-6, -1e-6],
                      "mgt_to_heavy": [10.0, 10.0, np.inf, np.inf], "tgamma_n": [50.0] * 4,
                      "damage_per_pass": [0.1] * 4, "mean_speed_kmh": [60.0] * 4})
    b = a.copy()
    b["mgt_to_heavy"] = [12.0, np.inf, 7.0, np.inf]
    from surrogate.scan import ScanResult

    summary = {"settings": {}, "train": {"name": "t"}, "route": {"name": "r"}}
    ra = ScanResult(a, pd.DataFrame(columns=["rail", "length_m"]), summary)
    rb = ScanResult(b, pd.DataFrame(columns=["rail", "length_m"]), summary)
    d = compare_scans(ra, rb).segments["mgt_to_heavy_diff"].to_numpy()
    assert d[0] == 2.0 and d[1] == np.inf and d[2] == -np.inf and np.isnan(d[3])


def test_rail_table_counts_and_plans(two_scans):
    a, b = two_scans
    c = compare_scans(a, b, labels=("dry", "wet"))
    for rail in ("left", "right"):
        for res, label in ((a, "dry"), (b, "wet")):
            row = c.rails[(c.rails["rail"] == rail) & (c.rails["scenario"] == label)].iloc[0]
            f = res.segments[res.segments["rail"] == rail]
            for s in ("none", "light", "medium", "heavy", "severe"):
                assert row[f"segments_{s}"] == int((f["severity"] == s).sum())
            assert row["peak_rcf_per_100mgt"] == pytest.approx(f["rcf_per_100mgt"].max())
            p = res.grinding_plan[res.grinding_plan["rail"] == rail]
            assert row["grinding_sites"] == len(p)
    assert c.plans["a"] is a.grinding_plan
    summ = c.summary()
    assert summ["segments_worse"] + summ["segments_better"] == int(
        (c.segments["severity_change"] != 0).sum())
    json.dumps(summ)


def test_scenario_differences_name_the_settings(two_scans):
    a, b = two_scans
    diffs = {d["setting"]: (d["a"], d["b"]) for d in scenario_differences(a.summary, b.summary)}
    assert diffs["friction_coefficient"] == (0.44, 0.3)      # none given: the 0.44 default
    assert "rail_grade" not in diffs
    assert scenario_differences(a.summary, a.summary) == []


def test_other_grids_and_bad_labels_are_refused(two_scans, short_train):  # noqa: F811
    a, _ = two_scans
    other = scan_route(_route(), short_train, FakeSurrogate(constant(50.0)),
                       ScanSettings(start_m=500.0))
    with pytest.raises(InputError) as e:
        compare_scans(a, other)
    assert e.value.field == "scans" and "not on the same segments" in str(e.value)
    for labels in (("x", "x"), ("", "b"), ("a",)):
        with pytest.raises(InputError):
            compare_scans(a, a, labels=labels)


def test_scan_folders_read_back_and_compare_on_the_cli(two_scans, tmp_path, capsys):
    a, b = two_scans
    for name, res in (("a", a), ("b", b)):
        (tmp_path / name).mkdir()
        write_outputs(res, tmp_path / name)
    back = read_scan_dir(tmp_path / "a")
    pd.testing.assert_frame_equal(back.segments, a.segments, check_dtype=False)  # date units
    assert list(back.grinding_plan["site"]) == list(a.grinding_plan["site"])
    assert_allclose(back.grinding_plan["due_mgt"], a.grinding_plan["due_mgt"],
                    rtol=1e-5)    # the plan CSV keeps 6 significant digits
    assert list(back.grinding_plan["high_low"]) == list(a.grinding_plan["high_low"])
    out = tmp_path / "cmp"
    assert main(["compare", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(out),
                 "--labels", "dry", "wet"]) == 0
    text = capsys.readouterr().out
    assert "friction_coefficient: 0.44 -> 0.3" in text and "left  rail:" in text
    table = pd.read_csv(out / "comparison.csv")
    assert len(table) == len(a.segments) and "rcf_per_100mgt_diff" in table
    summ = json.loads((out / "comparison.json").read_text())
    assert summ["labels"] == ["dry", "wet"] and summ["format"] == "railtwin-compare/1"
    # run again into the same folder: a previous comparison is replaced
    assert compare_to_dir(tmp_path / "a", tmp_path / "b", out).labels == ("A", "B")
    # a folder that is neither is not replaced
    (tmp_path / "keep").mkdir()
    (tmp_path / "keep" / "notes.txt").write_text("mine")
    assert main(["compare", str(tmp_path / "a"), str(tmp_path / "b"), "--out",
                 str(tmp_path / "keep")]) == 2
    assert (tmp_path / "keep" / "notes.txt").read_text() == "mine"
    assert "not a comparison folder" in capsys.readouterr().err


@pytest.mark.parametrize("make, fragment", [
    (lambda p: None, "not a folder"),
    (lambda p: p.mkdir(), "no summary.json"),
    (lambda p: (p.mkdir(), (p / "summary.json").write_text("{")), "cannot be read"),
    (lambda p: (p.mkdir(), (p / "summary.json").write_text('{"format": "x"}')), "not a "),
    (lambda p: (p.mkdir(), (p / "summary.json").write_text(
        '{"format": "railtwin-scan/1", "kind": "network", "routes": []}')), "several routes"),
    (lambda p: (p.mkdir(), (p / "summary.json").write_text('{"format": "railtwin-scan/1"}')),
     "missing file"),
])
def test_bad_scan_folders_are_one_line_errors(tmp_path, make, fragment, capsys):
    bad = tmp_path / "bad"
    make(bad)
    with pytest.raises(InputError) as e:
        read_scan_dir(bad)
    assert fragment in str(e.value)
    assert main(["compare", str(bad), str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and not (tmp_path / "o").exists()
