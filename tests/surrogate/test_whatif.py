"""Tests of the what-if (surrogate.whatif): the edge units, the per-wheel and per-rail tables
against physics.damage, the physics check with the real physics, sweeps, and the CLI."""

import numpy as np
import pandas as pd
import pytest
from numpy.testing import assert_allclose

from physics import damage
from physics.conditions import TGAMMA_COLUMNS, WHEELS
from physics.errors import InputError
from physics.traction import steady_coupler_force_n
from surrogate import whatif
from surrogate.cli import main
from surrogate.whatif import Condition


class TableSurrogate:
    """A stand-in with the surrogate's predict() contract: Tγ per wheel from a function of
    the SI conditions, a fixed spread, and a domain flag above a speed."""

    def __init__(self, fn, std=2.0, ood_above_m_s=np.inf):
        self.fn, self.std, self.ood_above = fn, std, ood_above_m_s
        self.seen = []

    def predict(self, conditions):
        self.seen.append(conditions.copy())
        tg = np.asarray(self.fn(conditions), dtype=float)
        out = pd.DataFrame(tg, columns=list(TGAMMA_COLUMNS), index=conditions.index)
        for c in TGAMMA_COLUMNS:
            out[f"{c}_std"] = self.std
        flag = conditions["speed_m_s"].to_numpy() > self.ood_above
        out["out_of_domain"] = flag
        out["out_of_domain_feature"] = np.where(flag, "speed_m_s", "")
        return out


def wheel_ramp(c):
    """Tγ rising along the wheels (10, 30, ..., 230 N) and with speed [m/s]."""
    base = 10.0 + 20.0 * np.arange(12)[None, :]
    return base + c["speed_m_s"].to_numpy()[:, None]


def test_condition_converts_the_edge_units_to_si():
    c = Condition(speed_kmh=72.0, notch=-3, radius_m=-800.0, cant_mm=50.0,
                  friction_coefficient=0.3, coupler_force_kn=-120.0)
    f = c.to_frame()
    assert list(f.columns) == ["speed_m_s", "notch", "curvature_1_m", "cant_m",
                               "friction_coefficient", "coupler_force_n"]
    assert_allclose(f.iloc[0].to_numpy(float), [20.0, -3, -1 / 800.0, 0.05, 0.3, -120e3])
    # no coupler force: the lead locomotive's steady balance at this speed, notch and curve
    g = Condition(speed_kmh=50.0, notch=8, radius_m=1200.0).to_frame()
    assert_allclose(g["coupler_force_n"],
                    steady_coupler_force_n(speed_m_s=50 / 3.6, notch=8,
                                           curvature_1_m=1 / 1200.0), rtol=1e-12)
    assert Condition(50.0, 8).curvature_1_m == 0.0


def test_mixed_given_and_default_coupler_forces_in_one_table():
    f = whatif.conditions_frame([Condition(50.0, 8, coupler_force_kn=100.0),
                                 Condition(50.0, 8)])
    assert f["coupler_force_n"].iloc[0] == 100e3
    assert_allclose(f["coupler_force_n"].iloc[1],
                    steady_coupler_force_n(speed_m_s=50 / 3.6, notch=8, curvature_1_m=0.0))


@pytest.mark.parametrize("kwargs, field", [
    (dict(speed_kmh=-1.0, notch=0), "speed_kmh"),
    (dict(speed_kmh=200.0, notch=0), "speed_kmh"),
    (dict(speed_kmh=float("nan"), notch=0), "speed_kmh"),
    (dict(speed_kmh=50.0, notch=9), "notch"),
    (dict(speed_kmh=50.0, notch=2.5), "notch"),
    (dict(speed_kmh=50.0, notch=1, radius_m=50.0), "radius_m"),
    (dict(speed_kmh=50.0, notch=1, radius_m=-99.0), "radius_m"),
    (dict(speed_kmh=50.0, notch=1, cant_mm=-5.0), "cant_mm"),
    (dict(speed_kmh=50.0, notch=1, cant_mm=250.0), "cant_mm"),
    (dict(speed_kmh=50.0, notch=1, friction_coefficient=0.0), "friction_coefficient"),
    (dict(speed_kmh=50.0, notch=1, coupler_force_kn="300"), "coupler_force_kn"),
    (dict(speed_kmh=True, notch=1), "speed_kmh"),
])
def test_bad_conditions_name_their_field(kwargs, field):
    with pytest.raises(InputError) as e:
        Condition(**kwargs)
    assert e.value.field == field


def test_evaluate_builds_the_tables_from_physics_damage():
    model = TableSurrogate(wheel_ramp)
    c = Condition(speed_kmh=36.0, notch=8, radius_m=1000.0, cant_mm=40.0)
    res = whatif.evaluate(model, c, "premium")
    w = res.wheels
    assert list(w.columns) == list(whatif.WHEEL_COLUMNS)
    assert list(w["wheel"]) == list(WHEELS)
    tg = 10.0 + 20.0 * np.arange(12) + 10.0                      # 36 km/h = 10 m/s
    assert_allclose(w["tgamma_n"], tg)
    assert_allclose(w["tgamma_std_n"], 2.0)
    assert list(w["regime"]) == list(damage.damage_regime(tg, "premium"))
    assert_allclose(w["rcf_damage"], damage.rcf_damage(tg, "premium"))
    # right-hand curve: the left rail is the high rail
    assert set(w.loc[w["side"] == "l", "high_low"]) == {"high"}
    assert set(w.loc[w["side"] == "r", "high_low"]) == {"low"}
    assert list(w["rail"]) == ["left", "right"] * 6
    assert list(w["bogie"]) == [1] * 6 + [2] * 6 and list(w["axle"][:6]) == [1, 1, 2, 2, 3, 3]
    # wheelset offsets: the multibody model's, leading first (the paper's Table 2: ±6.85 ± 1.9)
    assert_allclose(w["offset_m"][::2], [8.75, 6.85, 4.95, -4.95, -6.85, -8.75])
    # per rail: one locomotive pass = the sum of its six wheels' indices; Table 1 per MGT of
    # the 136 t = 136e-6 MGT locomotive (data/vehicles/locomotive_ahmad2023.toml)
    fn = damage.load_damage_function("premium")
    for rail, side in (("left", "l"), ("right", "r")):
        r = res.rails.set_index("rail").loc[rail]
        d = float(damage.rcf_damage(tg[w["side"] == side], "premium").sum())
        assert r["damage_per_pass"] == pytest.approx(d, rel=1e-12)
        assert r["rcf_per_100mgt"] == pytest.approx(100 * d * fn.visible_crack_index / 136e-6,
                                                    rel=1e-9)
        assert r["severity"] == str(damage.severity_class(r["rcf_per_100mgt"], "premium"))
        assert r["mean_tgamma_n"] == pytest.approx(tg[w["side"] == side].mean())
    assert res.conditions_si["speed_m_s"] == pytest.approx(10.0)
    assert not res.out_of_domain and res.out_of_domain_feature == ""


def test_tangent_track_has_no_high_rail_and_the_domain_flag_passes_through():
    res = whatif.evaluate(TableSurrogate(wheel_ramp, ood_above_m_s=20.0),
                          Condition(speed_kmh=90.0, notch=4), "normal")
    assert set(res.wheels["high_low"]) == {""}
    assert res.out_of_domain and res.out_of_domain_feature == "speed_m_s"
    assert res.conditions_si["cant_deficiency_mm"] == 0.0
    assert list(res.wheels["regime"]) == list(
        damage.damage_regime(res.wheels["tgamma_n"].to_numpy(), "normal"))


def test_cant_deficiency_matches_the_paper_formula():
    # E = 11.82 V^2 / R - h [mm, km/h, m] (DESIGN.md, the paper's case: 50 km/h, R 1200, 65 mm
    # cant -> 40 mm excess); the surrogate's feature uses s = 1.503 m (11.82 ~ 1.503/9.81/3.6^2)
    c = Condition(speed_kmh=50.0, notch=8, radius_m=1200.0, cant_mm=65.0)
    assert whatif.cant_deficiency_mm(c) == pytest.approx(11.82 * 50**2 / 1200 - 65, abs=0.1)


def test_unknown_grade_is_refused():
    with pytest.raises(InputError) as e:
        whatif.evaluate(TableSurrogate(wheel_ramp), Condition(50, 8), "super")
    assert e.value.field == "rail_grade"


def test_physics_check_with_the_real_physics():
    # A stand-in surrogate that is the reference physics plus 3 N on every wheel: the check
    # must find exactly that difference.
    import physics

    def physics_plus_3(c):
        return physics.tgamma(c).to_numpy() + 3.0

    model = TableSurrogate(physics_plus_3, std=1.5)
    cond = Condition(speed_kmh=50.0, notch=8, radius_m=1200.0, cant_mm=65.0)
    chk = whatif.check_physics(model, cond, "premium")
    assert chk.converged
    assert_allclose(chk.wheels["difference_n"], 3.0, atol=1e-9)
    assert_allclose(chk.wheels["difference_in_std"], 2.0, atol=1e-9)
    assert chk.max_abs_difference_n == pytest.approx(3.0)
    ph = chk.wheels["tgamma_physics_n"].to_numpy()
    assert list(chk.wheels["regime_physics"]) == list(damage.damage_regime(ph, "premium"))
    same = chk.wheels["regime_surrogate"] == chk.wheels["regime_physics"]
    assert chk.regimes_agree == int(same.sum())
    # a surrogate result of another condition is refused
    other = whatif.evaluate(model, Condition(40.0, 8), "premium")
    with pytest.raises(InputError):
        whatif.check_physics(model, cond, "premium", surrogate=other)


def test_sweep_equals_evaluate_at_each_value():
    model = TableSurrogate(wheel_ramp)
    base = Condition(speed_kmh=50.0, notch=6, radius_m=-900.0, cant_mm=30.0)
    sw = whatif.sweep(model, base, "speed_kmh", 20.0, 80.0, 4, "premium")
    assert_allclose(sw.values, [20, 40, 60, 80])
    assert len(sw.wheels) == 4 * 12 and len(sw.rails) == 4 * 2
    for v in sw.values:
        one = whatif.evaluate(model, Condition(v, 6, -900.0, 30.0), "premium")
        w = sw.wheels[sw.wheels["value"] == v].reset_index(drop=True)
        pd.testing.assert_frame_equal(w[list(whatif.WHEEL_COLUMNS)], one.wheels,
                                      check_dtype=False)
        r = sw.rails[sw.rails["value"] == v].reset_index(drop=True)
        pd.testing.assert_frame_equal(r[list(whatif.RAIL_COLUMNS)], one.rails,
                                      check_dtype=False)
    # left-hand curve: the right rail is high
    assert set(sw.wheels.loc[sw.wheels["rail"] == "right", "high_low"]) == {"high"}


def test_sweep_values_and_their_limits():
    assert list(whatif.sweep_values("notch", -8, 8, 100)) == list(range(-8, 9))
    assert list(whatif.sweep_values("notch", 8, 2, 4)) == [8, 6, 4, 2]
    assert_allclose(whatif.sweep_values("radius_m", -300, -3000, 3), [-300, -1650, -3000])
    for args, field in ((("radius_m", 300, -300, 5), "from"), (("radius_m", 50, 500, 5), "from"),
                        (("speed_kmh", 10, 10, 5), "to"), (("speed_kmh", 10, 20, 1), "steps"),
                        (("speed_kmh", 10, 20, 10_000), "steps"), (("gauge", 1, 2, 3), "sweep")):
        with pytest.raises(InputError) as e:
            whatif.sweep_values(*args)
        assert e.value.field == field


def test_sweep_with_the_physics_adds_its_columns():
    import physics

    model = TableSurrogate(lambda c: physics.tgamma(c).to_numpy())
    sw = whatif.sweep(model, Condition(50.0, 8, 1200.0, 65.0), "notch", 6, 8, 3, "premium",
                      physics=True)
    assert_allclose(sw.wheels["tgamma_physics_n"], sw.wheels["tgamma_n"], rtol=1e-12)
    assert_allclose(sw.rails["rcf_per_100mgt_physics"], sw.rails["rcf_per_100mgt"], rtol=1e-12)
    assert set(sw.wheels["value"]) == {6.0, 7.0, 8.0}


def test_friction_presets_come_from_the_data():
    p = whatif.friction_presets()
    assert p["dry"] == 0.44          # the paper's cap (physics.constants)
    assert p["wet"] == 0.30          # Polach 2005, Table 1, wet rail (data/contact/polach.toml)


def test_cli_whatif_prints_the_table_and_writes_csv(tmp_path, capsys):
    csv = tmp_path / "w.csv"
    assert main(["whatif", "--speed-kmh", "50", "--notch", "8", "--radius-m", "1200",
                 "--cant-mm", "65", "--csv", str(csv)]) == 0
    out = capsys.readouterr().out
    assert "right-hand curve R = 1200 m" in out and "premium rail" in out
    for w in WHEELS:
        assert f"  {w} " in out
    table = pd.read_csv(csv)
    assert list(table["wheel"]) == list(WHEELS)
    assert main(["whatif", "--speed-kmh", "50", "--notch", "8", "--sweep", "notch", "--from",
                 "0", "--to", "8", "--steps", "3", "--rail-state", "wet"]) == 0
    out = capsys.readouterr().out
    assert "sweep of notch [-] (3 values)" in out


@pytest.mark.parametrize("argv, fragment", [
    (["--speed-kmh", "50", "--notch", "9"], "field 'notch'"),
    (["--speed-kmh", "50", "--notch", "8", "--radius-m", "40"], "field 'radius_m'"),
    (["--speed-kmh", "50", "--notch", "8", "--sweep", "speed_kmh"], "needs --from and --to"),
    (["--speed-kmh", "50", "--notch", "8", "--sweep", "radius_m", "--from", "300", "--to",
      "-300"], "one side of tangent"),
])
def test_cli_whatif_bad_input_is_one_line_exit_2(argv, fragment, capsys):
    assert main(["whatif", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert fragment in err and len(err.splitlines()) == 1
