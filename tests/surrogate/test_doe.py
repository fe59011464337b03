import numpy as np
import pytest
from scipy.stats import qmc

from physics.conditions import COLUMNS, validate_conditions
from physics.errors import InputError
from surrogate.doe import ID_COLUMN, load_design_space, read_plan, sobol_plan, write_plan
from tests.surrogate.analytic import constant_balance


def _plan(n=512, seed=0):
    return sobol_plan(n, seed=seed, coupler_balance=constant_balance)


def test_plan_covers_the_issue_ranges_and_is_valid():
    plan = _plan(1024)
    assert list(plan.columns) == [ID_COLUMN, *COLUMNS]
    validate_conditions(plan[list(COLUMNS)])  # raises on any invalid value
    kmh = plan["speed_m_s"] * 3.6
    # Ranges from the issue: 0-80 km/h, notch -8..8, R >= 250 m, cant 0-150 mm, mu 0.15-0.5.
    assert 0 <= kmh.min() < 1.0 and 79.0 < kmh.max() <= 80.0
    assert set(plan["notch"]) == set(range(-8, 9))
    assert plan["curvature_1_m"].abs().max() <= 1 / 250
    assert plan["curvature_1_m"].max() > 0.95 / 250 and plan["curvature_1_m"].min() < -0.95 / 250
    assert 0 <= plan["cant_m"].min() and plan["cant_m"].max() <= 0.150
    assert 0.15 <= plan["friction_coefficient"].min() < 0.16
    assert 0.49 < plan["friction_coefficient"].max() <= 0.5


def test_tangent_fraction_and_tangent_has_no_cant():
    plan = _plan(2048)
    tangent = plan["curvature_1_m"] == 0.0
    # design space: 25 % tangent; Sobol' balance makes it close for n = 2^11 (tol 2 points %).
    assert abs(tangent.mean() - load_design_space().tangent_fraction) < 0.02
    assert (plan.loc[tangent, "cant_m"] == 0.0).all()


def test_coupler_force_is_balance_plus_bounded_perturbation():
    plan = _plan(1024)
    balance = constant_balance(speed_m_s=plan["speed_m_s"], notch=plan["notch"],
                               curvature_1_m=plan["curvature_1_m"])
    dev = plan["coupler_force_n"] - balance
    assert dev.abs().max() <= 150e3 + 1e-6
    assert dev.std() > 60e3  # uniform on +-150 kN has std 86.6 kN
    assert np.corrcoef(plan["coupler_force_n"], plan["notch"])[0, 1] > 0.5


def test_plan_is_seeded_and_space_filling():
    a, b, c = _plan(256, 0), _plan(256, 0), _plan(256, 1)
    assert a.equals(b)
    assert not a.equals(c)
    space = load_design_space()
    u = np.column_stack([a["speed_m_s"] * 3.6 / space.speed_kmh[1],
                         (a["friction_coefficient"] - 0.15) / 0.35])
    rng = np.random.default_rng(0)
    # a low-discrepancy 2-D projection beats i.i.d. uniform points of the same size
    assert qmc.discrepancy(u) < qmc.discrepancy(rng.random((256, 2)))


def test_plan_round_trips_through_csv_and_parquet(tmp_path):
    plan = _plan(64)
    for name in ("plan.csv", "plan.parquet"):
        back = read_plan(write_plan(plan, tmp_path / name))
        np.testing.assert_allclose(back[list(COLUMNS)].to_numpy(float),
                                   plan[list(COLUMNS)].to_numpy(float), rtol=0, atol=0)
        assert (back[ID_COLUMN] == plan[ID_COLUMN]).all()


def test_bad_plans_are_rejected(tmp_path):
    with pytest.raises(InputError, match="n_conditions"):
        sobol_plan(0, coupler_balance=constant_balance)
    plan = _plan(8)
    plan.loc[3, "notch"] = 12
    # CSV rows are the file's line numbers (physics.io; the header is line 1): row 4 of the
    # table is line 5 of the file; in Parquet, rows are 1-based positions
    with pytest.raises(InputError, match="bad.csv: row 5: field 'notch'"):
        read_plan(write_plan(plan, tmp_path / "bad.csv"))
    with pytest.raises(InputError, match="bad.parquet: row 4: field 'notch'"):
        read_plan(write_plan(plan, tmp_path / "bad.parquet"))
    plan = _plan(8)
    plan.loc[5, ID_COLUMN] = 0
    with pytest.raises(InputError, match="row 7: field 'condition_id'"):
        read_plan(write_plan(plan, tmp_path / "dup.csv"))
    with pytest.raises(InputError, match="file not found"):
        read_plan(tmp_path / "nope.csv")
