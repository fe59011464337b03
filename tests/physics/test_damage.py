"""Tests for physics.damage: damage functions, regimes, wear, averaging, MGT to severity."""

import dataclasses

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from physics import damage
from physics.errors import InputError

# --------------------------------------------------------------------------------------------
# RCF damage functions
# --------------------------------------------------------------------------------------------


def test_burstow_breakpoints_and_peak():
    # Burstow 2003 as used by Ahmad et al. 2023: 0 below 20 N, peak 1.0e-5 at 65 N, 0 at 175 N
    tg = np.array([0.0, 15.0, 20.0, 65.0, 175.0])
    assert_allclose(damage.rcf_damage(tg, "normal"), [0, 0, 0, 1.0e-5, 0], atol=1e-12)
    assert_allclose(damage.burstow_rcf_damage(65.0), 1.0e-5, rtol=1e-12)


def test_burstow_matches_published_segments():
    # Published segments (physics-facts.md, as embedded in public code):
    # 2.22e-7 Tg - 4.44e-6 (20..65 N) and -9.09e-8 Tg + 1.59e-5 (65..175 N); rounding of the
    # published coefficients is ~0.2 % of the peak, hence atol 3e-8.
    rise = np.linspace(20.0, 65.0, 10)
    fall = np.linspace(65.0, 175.0, 10)
    assert_allclose(damage.burstow_rcf_damage(rise), 2.22e-7 * rise - 4.44e-6, atol=3e-8)
    assert_allclose(damage.burstow_rcf_damage(fall), -9.09e-8 * fall + 1.59e-5, atol=3e-8)


def test_burstow_negative_wear_branch_continues_falling_line():
    # Beyond 175 N the falling line is continued (negative = wear): slope -1e-5/110 per N
    assert_allclose(damage.rcf_damage(285.0, "normal"), -1.0e-5, rtol=1e-12)
    assert damage.rcf_damage(176.0, "normal") < 0


def test_premium_breakpoints_and_peak():
    # The paper, section 2.1 / Figure 2: 0 up to 38 N, RCF hump 38-65 N with the 2 mm
    # visible-crack index 2.97e-6 as its peak (position 51.5 N: assumption), zero at 65 N,
    # -2.97e-6 at the 200 N severe-wear threshold (assumption); data/damage/rcf_premium.toml
    tg = np.array([0.0, 20.0, 38.0, 44.75, 51.5, 58.25, 65.0, 132.5, 200.0])
    p = 2.97e-6
    expected = [0.0, 0.0, 0.0, p / 2, p, p / 2, 0.0, -p / 2, -p]
    assert_allclose(damage.rcf_damage(tg, "premium"), expected, rtol=1e-12, atol=1e-20)
    assert_allclose(damage.hiensch_steenbergen_rcf_damage(51.5), p, rtol=1e-12)
    fn = damage.load_damage_function("premium")
    assert fn.peak == (51.5, p)
    assert fn.onset_tgamma_n == 38.0
    assert fn.zero_crossing_tgamma_n == 65.0


def test_premium_negative_above_68():
    # Ahmad et al. 2023, section 5.3.2: on the straight "all RCF values were negative ...
    # considering Tgamma values were above 68"
    tg = np.array([65.01, 68.0, 100.0, 175.0, 199.9, 200.0, 250.0, 1000.0])
    assert np.all(damage.rcf_damage(tg, "premium") < 0)
    # 68 N on the line 0 (65 N) -> -2.97e-6 (200 N): -2.97e-6 * 3 / 135
    assert_allclose(damage.rcf_damage(68.0, "premium"), -2.97e-6 * 3 / 135, rtol=1e-12)


def test_premium_wear_branch_continues_last_slope_beyond_200():
    # wear_branch = "extrapolate": slope -2.97e-6 / 135 per N continued past the last breakpoint
    slope = -2.97e-6 / 135.0
    tg = np.array([200.0, 250.0, 335.0, 400.0])
    assert_allclose(damage.rcf_damage(tg, "premium"), -2.97e-6 + slope * (tg - 200.0),
                    rtol=1e-12)
    assert_allclose(damage.rcf_damage(335.0, "premium"), -5.94e-6, rtol=1e-12)


def test_zero_crossing_computed_not_last_breakpoint():
    fn = damage.load_damage_function("premium")
    # the crossing between breakpoints is interpolated: 0 at 95 N on (65, 3e-6)-(135, -4e-6)
    inside = dataclasses.replace(fn, tgamma_breakpoints_n=(0.0, 38.0, 65.0, 135.0),
                                 damage_breakpoints=(0.0, 0.0, 3e-6, -4e-6))
    assert_allclose(inside.zero_crossing_tgamma_n, 65.0 + 70.0 * 3 / 7, rtol=1e-12)
    # the Burstow-shaped variant (crossing = last breakpoint) stays expressible as data
    burstow_shape = dataclasses.replace(fn, tgamma_breakpoints_n=(0.0, 38.0, 65.0, 175.0),
                                        damage_breakpoints=(0.0, 0.0, 2.97e-6, 0.0))
    assert burstow_shape.zero_crossing_tgamma_n == 175.0
    assert burstow_shape.peak == (65.0, 2.97e-6)
    assert_allclose(damage.hiensch_steenbergen_rcf_damage(120.0, params=burstow_shape),
                    2.97e-6 / 2, rtol=1e-12)
    # still positive at the last breakpoint: root of the extrapolated segment, 120 + 1e-6/(1e-6/55)
    beyond = dataclasses.replace(fn, tgamma_breakpoints_n=(0.0, 38.0, 65.0, 120.0),
                                 damage_breakpoints=(0.0, 0.0, 2e-6, 1e-6))
    assert_allclose(beyond.zero_crossing_tgamma_n, 175.0, rtol=1e-12)
    assert dataclasses.replace(beyond, wear_branch="zero").zero_crossing_tgamma_n == 120.0
    # normal grade: Burstow's 175 N
    assert damage.load_damage_function("normal").zero_crossing_tgamma_n == 175.0


def test_premium_visible_crack_index_ratio():
    # The paper, section 2.3: 1 mm crack index 5e-6 (normal), 1.485e-6 (premium) = peak / 2 mm
    for grade, per_mm in (("normal", 5e-6), ("premium", 1.485e-6)):
        fn = damage.load_damage_function(grade)
        assert_allclose(fn.visible_crack_index / fn.visible_crack_depth_mm, per_mm, rtol=1e-12)
        assert_allclose(fn.peak[1], fn.visible_crack_index, rtol=1e-12)


def test_rcf_damage_vectorised_shape():
    tg = np.full((3, 4), 51.5)
    out = damage.rcf_damage(tg, "premium")
    assert out.shape == (3, 4)
    assert_allclose(out, 2.97e-6)


def test_rcf_damage_unknown_grade_lists_valid():
    with pytest.raises(InputError) as err:
        damage.rcf_damage(50.0, "R400")
    msg = str(err.value)
    assert "normal" in msg and "premium" in msg
    assert err.value.field == "rail_grade"


@pytest.mark.parametrize("bad", [-1.0, np.nan, [10.0, -0.5]])
def test_rcf_damage_bad_tgamma_names_argument(bad):
    with pytest.raises(InputError) as err:
        damage.rcf_damage(bad, "normal")
    assert err.value.field == "tgamma_n"


# --------------------------------------------------------------------------------------------
# Regimes
# --------------------------------------------------------------------------------------------


def test_regime_boundaries_premium():
    # none <= 38 N < rcf < 65 N <= wear < 200 N <= severe_wear (the paper, section 2.1)
    tg = np.array([0.0, 38.0, 38.01, 51.5, 64.99, 65.0, 68.0, 199.9, 200.0, 400.0])
    expected = ["none", "none", "rcf", "rcf", "rcf", "wear", "wear", "wear", "severe_wear",
                "severe_wear"]
    assert_array_equal(damage.damage_regime(tg, "premium"), expected)
    assert_array_equal(damage.damage_regime_code(tg, "premium"), [0, 0, 1, 1, 1, 2, 2, 2, 3, 3])


def test_regime_boundaries_normal():
    # Burstow: none <= 20 N < rcf < 175 N <= wear < 200 N <= severe_wear
    tg = np.array([20.0, 20.5, 174.9, 175.0, 199.9, 200.0])
    assert_array_equal(damage.damage_regime_code(tg, "normal"), [0, 1, 1, 2, 2, 3])


def test_premium_burstow_shape_variant():
    # data/damage/rcf_premium_burstow_shape.toml: onset 38 N and 2.97e-6 (the paper's premium
    # statements), Burstow's peak at 65 N and zero at 175 N, the falling line continued
    fn = damage.load_damage_function("premium_burstow_shape")
    assert fn.onset_tgamma_n == 38.0 and fn.zero_crossing_tgamma_n == 175.0
    assert fn.peak == (65.0, 2.97e-6)
    tg = np.array([38.0, 51.5, 65.0, 120.0, 175.0, 285.0])
    slope = 2.97e-6 / 110.0
    assert_allclose(damage.rcf_damage(tg, "premium_burstow_shape"),
                    [0.0, 2.97e-6 / 2, 2.97e-6, 2.97e-6 - 55 * slope, 0.0, -110 * slope],
                    atol=1e-18)
    assert_array_equal(damage.damage_regime_code([38.0, 100.0, 175.0, 200.0],
                                                 "premium_burstow_shape"), [0, 1, 2, 3])
    # the same grade: Table 1's premium thresholds and visible-crack index
    assert (damage.severity_thresholds("premium_burstow_shape")
            == damage.severity_thresholds("premium"))
    # the two readings disagree in sign between 65 and 175 N (the curve's Tγ on the high rail)
    both = [damage.rcf_damage(100.0, g) for g in ("premium", "premium_burstow_shape")]
    assert both[0] < 0 < both[1]
    assert "premium_burstow_shape" in damage.rail_grades()


def test_regime_consistent_with_sign_of_index():
    tg = np.linspace(0.0, 400.0, 801)
    for grade in damage.rail_grades():
        d = damage.rcf_damage(tg, grade)
        code = damage.damage_regime_code(tg, grade)
        assert np.all(d[code == 1] > 0)
        assert np.all(d[code == 0] == 0)
        assert np.all(d[code >= 2] <= 0)


def test_regime_normal_onset_20():
    assert_array_equal(damage.damage_regime([20.0, 20.5], "normal"), ["none", "rcf"])


# --------------------------------------------------------------------------------------------
# USFD wear
# --------------------------------------------------------------------------------------------


def test_usfd_wear_regimes():
    # Braghin et al. 2006 (physics-facts.md): 5.3 x (x < 10.4), 55 (10.4..77.2), then rising
    area_m2 = 100e-6  # 100 mm^2
    x = np.array([5.0, 10.0, 50.0, 77.2, 100.0])  # N/mm^2
    rate, mass = damage.usfd_wear_rate(x * 100.0, area_m2)
    assert_allclose(rate[:4], [26.5, 53.0, 55.0, 55.0], rtol=1e-12)
    # continuous catastrophic branch: 55 + 61.9 (x - 77.2)
    assert_allclose(rate[4], 55.0 + 61.9 * (100.0 - 77.2), rtol=1e-12)
    # mass per metre = rate [ug/(m mm^2)] * A [mm^2] * 1e-9 kg/ug
    assert_allclose(mass, rate * 100.0 * 1e-9, rtol=1e-12)


def test_usfd_continuity_and_published_branch():
    area = 1e-4
    below, _ = damage.usfd_wear_rate(77.2 * 100 - 1e-6, area)
    above, _ = damage.usfd_wear_rate(77.2 * 100 + 1e-6, area)
    assert_allclose(above, below, atol=1e-3)
    # the published line 61.9 x - 4778.7 starts at ~0: that is the discontinuity we avoid
    p = damage.load_usfd_parameters()
    pub = dataclasses.replace(p, catastrophic_branch="as_published")
    r_pub, _ = damage.usfd_wear_rate(77.2 * 100 + 1e-6, area, params=pub)
    assert abs(r_pub) < 0.05


def test_usfd_bad_area():
    with pytest.raises(InputError) as err:
        damage.usfd_wear_rate(100.0, 0.0)
    assert err.value.field == "contact_area_m2"


# --------------------------------------------------------------------------------------------
# 40 m averaging
# --------------------------------------------------------------------------------------------


def test_moving_average_constant_is_constant_nonuniform():
    rng = np.random.default_rng(1)
    x = np.cumsum(rng.uniform(0.1, 7.0, 300))
    out = damage.moving_average_40m(x, np.full((x.size, 2), 3.5))
    assert_allclose(out, 3.5, rtol=1e-12)


def test_moving_average_step_is_ramp_over_window():
    # step at 500 m sampled every 0.01 m: the 40 m average ramps linearly from 480 to 520 m
    x = np.arange(0.0, 1000.0 + 1e-9, 0.01)
    v = (x >= 500.0).astype(float)
    out = damage.moving_average_40m(x, v)
    probe = np.array([400.0, 480.0, 490.0, 500.0, 510.0, 520.0, 600.0])
    got = np.interp(probe, x, out)
    expected = np.clip((probe - 480.0) / 40.0, 0.0, 1.0)
    assert_allclose(got, expected, atol=1e-3)  # 1e-3: the 0.01 m sampling of the step


def test_moving_average_linear_field_nonuniform_exact():
    # a linear field is reproduced exactly in the interior, whatever the sampling
    rng = np.random.default_rng(7)
    x = np.sort(rng.uniform(0.0, 1000.0, 400))
    v = 2.0 + 0.01 * x
    out = damage.moving_average_40m(x, v)
    interior = (x > x[0] + 20.0) & (x < x[-1] - 20.0)
    assert_allclose(out[interior], v[interior], rtol=1e-12)


def test_moving_average_distance_weighted_not_sample_weighted():
    # dense samples of 0 on [0, 20], one sample of 10 at 40 m: a sample mean would be ~0.05,
    # the distance-weighted mean over [0, 40] is (20*0 + 20*(0+10)/2)/40 = 2.5
    x = np.concatenate([np.linspace(0.0, 20.0, 201), [40.0]])
    v = np.concatenate([np.zeros(201), [10.0]])
    s, e, m = damage.segment_means(x, v, segment_m=40.0)
    assert_allclose([s[0], e[0], m[0]], [0.0, 40.0, 2.5], rtol=1e-12)


def test_segment_means_bins_and_partial_last():
    x = np.linspace(5000.0, 5100.0, 1001)
    v = np.where(x < 5040.0, 1.0, 3.0)
    s, e, m = damage.segment_means(x, np.c_[v, v], segment_m=40.0)
    assert_allclose(s, [5000.0, 5040.0, 5080.0])
    assert_allclose(e, [5040.0, 5080.0, 5100.0])
    # first bin: 1 except the interpolation ramp over the last 0.1 m sample interval
    assert_allclose(m[:, 0], [1.0 + 2.0 * 0.05 / 40.0, 3.0, 3.0], rtol=1e-12)
    assert m.shape == (3, 2)


@pytest.mark.parametrize("x", [[0.0, 1.0, 1.0, 2.0], [0.0, 2.0, 1.0, 3.0], [0.0, np.nan, 2, 3]])
def test_chainage_not_increasing_raises(x):
    with pytest.raises(InputError) as err:
        damage.moving_average_40m(x, [1.0, 1.0, 1.0, 1.0])
    assert err.value.field == "chainage_m"
    with pytest.raises(InputError):
        damage.segment_means(x, [1.0, 1.0, 1.0, 1.0])


def test_values_shape_mismatch_raises():
    with pytest.raises(InputError) as err:
        damage.moving_average_40m([0.0, 1.0, 2.0], [1.0, 2.0])
    assert err.value.field == "values"


def test_segment_means_by_wheel_shifted_wheels_exact_for_linear():
    # each wheel at centre + offset; a field linear in the wheel's own chainage, v = 2 s + 1:
    # its mean over [a, b] is 2 (a + b) / 2 + 1 whatever the offset
    c = np.linspace(0.0, 400.0, 41)               # centre samples every 10 m
    off = np.array([8.75, -8.75, 0.0])
    ch = c[:, None] + off[None, :]
    v = np.stack([2.0 * ch + 1.0, 5.0 + 0.0 * ch], axis=2)   # (n, 3 wheels, 2 quantities)
    edges = np.arange(40.0, 361.0, 40.0)
    m = damage.segment_means_by_wheel(c, v, edges, wheel_offsets_m=off)
    assert m.shape == (8, 3, 2)
    mid = 0.5 * (edges[:-1] + edges[1:])
    assert_allclose(m[:, :, 0], np.repeat(2.0 * mid[:, None] + 1.0, 3, axis=1), rtol=1e-12)
    assert_allclose(m[:, :, 1], 5.0, rtol=1e-12)


def test_segment_means_by_wheel_partial_and_uncovered_segments():
    c = np.array([0.0, 100.0])
    v = np.array([[0.0], [100.0]])                # v = s
    m = damage.segment_means_by_wheel(c, v, [-50.0, -10.0, 40.0, 150.0])
    # [-50, -10] not covered: NaN; [-10, 40] covered on [0, 40]: mean 20; [40, 150] on [40, 100]
    assert np.isnan(m[0, 0])
    assert_allclose(m[1:, 0], [20.0, 70.0], rtol=1e-12)
    with pytest.raises(InputError) as err:
        damage.segment_means_by_wheel(c, v, [0.0, 0.0, 1.0])
    assert err.value.field == "edges_m"


@pytest.mark.parametrize("block_values", [8, 1 << 16])
def test_segment_means_by_wheel_equal_the_integral_of_each_wheel(monkeypatch, block_values):
    # many segments in small blocks, wheels at repeated offsets (two vehicles side by side),
    # irregular samples, segments partly and not covered: each wheel's mean is the exact
    # integral of its piecewise-linear interpolant (trapezoid on the union of its samples and
    # the segment's ends) over the covered part, divided by its length
    monkeypatch.setattr(damage, "_BLOCK_VALUES", block_values)
    rng = np.random.default_rng(5)
    c = np.cumsum(rng.uniform(3.0, 17.0, 300))
    off = np.tile([4.4, 2.6, 2.6, -4.4], 2)
    v = rng.normal(size=(c.size, off.size, 2))
    edges = np.arange(-40.0, c[-1] + 60.0, 40.0)
    m = damage.segment_means_by_wheel(c, v, edges, wheel_offsets_m=off)
    for j, o in enumerate(off):
        s = c + o
        for i, (a, b) in enumerate(zip(edges[:-1], edges[1:], strict=True)):
            a, b = max(a, s[0]), min(b, s[-1])
            if b <= a:
                assert np.isnan(m[i, j]).all()
                continue
            pts = np.concatenate([[a], s[(s > a) & (s < b)], [b]])
            for q in range(2):
                ref = np.trapezoid(np.interp(pts, s, v[:, j, q]), pts) / (b - a)
                assert m[i, j, q] == pytest.approx(ref, rel=1e-9, abs=1e-11)


def test_rcf_per_segment_importable_from_cosim_and_damage():
    # the 40 m aggregation moved to physics.damage; physics.cosim keeps the names
    from physics import cosim

    assert cosim.rcf_per_segment is damage.rcf_per_segment
    assert cosim.wheel_chainage_m is damage.wheel_chainage_m


def test_high_low_rail():
    k = np.array([1 / 1200, -1 / 800, 0.0, 1e-7])
    assert_array_equal(damage.high_low_rail(k, "left"), ["high", "low", "", ""])
    assert_array_equal(damage.high_low_rail(k, "right"), ["low", "high", "", ""])


# --------------------------------------------------------------------------------------------
# Cycles, MGT, accumulation
# --------------------------------------------------------------------------------------------


def test_cycles_and_mgt_to_failure():
    # Eq. 2: Nf = 1/RCF; one axle pass of 136 t / 6 axles = 22.67 t per cycle
    assert_allclose(damage.cycles_to_failure(0.374e-6), 1 / 0.374e-6, rtol=1e-12)
    assert_allclose(damage.mgt_to_failure(0.374e-6, 136.0 / 6), 60.606, rtol=1e-4)
    assert np.isinf(damage.cycles_to_failure(-1e-6))
    assert np.isinf(damage.mgt_to_failure(0.0, 22.0))


def test_accumulate_rcf_miner_with_grinding_and_wear():
    d = np.array([1e-6, 1e-6, -3e-6, 1e-6, 1e-6])
    n = np.array([2.0, 1.0, 1.0, 1.0, 1.0])
    g = np.array([False, False, False, False, True])
    # 2e-6, 3e-6, wear clips to 0, 1e-6, ground then 1e-6
    assert_allclose(damage.accumulate_rcf(d, n, g), [2e-6, 3e-6, 0.0, 1e-6, 1e-6], atol=1e-18)
    assert_allclose(damage.accumulate_rcf(d, n, g, clip_at_zero=False),
                    [2e-6, 3e-6, 0.0, 1e-6, 1e-6], atol=1e-18)
    # columns = locations, grinding only at location 2
    d2 = np.array([[1e-6, 2e-6]] * 3)
    g2 = np.array([[False, False], [False, True], [False, False]])
    assert_allclose(damage.accumulate_rcf(d2, 1.0, g2), [[1e-6, 2e-6], [2e-6, 2e-6],
                                                         [3e-6, 4e-6]], atol=1e-18)


def test_accumulate_signed_sum_goes_negative():
    out = damage.accumulate_rcf([1e-6, -3e-6], [1.0, 1.0], clip_at_zero=False)
    assert_allclose(out, [1e-6, -2e-6], atol=1e-18)


# --------------------------------------------------------------------------------------------
# The paper's predictive assessment (section 6, Table 1)
# --------------------------------------------------------------------------------------------


def test_paper_arithmetic_severe_premium():
    # Ahmad et al. 2023, section 6: 0.374e-6 * 100 / 6.08 = 6.15e-6 -> "severe" (Table 1 premium)
    r = damage.rcf_per_100mgt(0.374e-6, 6.08)
    assert_allclose(r, 6.15e-6, rtol=1e-3)
    assert damage.severity_class(r, "premium") == "severe"
    # with wagons at 90 %: 6.08 / 0.9 = 6.75 MGT and 5.5e-6, still severe
    m = damage.wagon_corrected_mgt(6.08, 0.9)
    assert_allclose(m, 6.75, rtol=1e-3)
    r2 = damage.rcf_per_100mgt(0.374e-6, m)
    assert_allclose(r2, 5.5e-6, rtol=1e-2)  # the paper rounds 5.54e-6 to 5.5e-6
    assert damage.severity_class(r2, "premium") == "severe"
    # the same rate on normal grade (Table 1: 5e-6 < 6.15e-6 <= 15e-6) is "heavy"
    assert damage.severity_class(r, "normal") == "heavy"


def test_miner_levels_are_table1_depths():
    # Table 1 depths 0.5, 1, 3 mm at 2 mm per Miner unit: 0.25, 0.5, 1.5 (premium light
    # 0.74e-6 / 2.97e-6 = 0.249, Table 1 rounds 0.7425e-6 to 0.74e-6)
    assert_allclose(list(damage.miner_levels("normal").values()), [0.25, 0.5, 1.5], rtol=1e-12)
    assert_allclose(list(damage.miner_levels("premium").values()),
                    [0.74 / 2.97, 0.5, 1.5], rtol=1e-12)
    assert_allclose(damage.crack_depth_mm(1.5, "premium"), 3.0)


def test_accounting_paper_arithmetic_as_accumulated_index():
    # Ahmad et al. 2023, section 6: 0.374e-6 read as the index accumulated at 6.08 MGT.
    # One pass of the paper's 15,264 t train then carries the Miner damage
    # (0.374e-6 / 2.97e-6) * 0.015264 / 6.08 on the rail.
    mgt_pass = 15264.0 / 1e6
    d_pass = (0.374e-6 / 2.97e-6) * mgt_pass / 6.08
    acc = damage.rail_damage_accounting(d_pass, mgt_pass, "premium")
    assert_allclose(acc["rcf_per_100mgt"], 6.15e-6, rtol=1e-3)
    assert acc["severity"] == "severe"
    # with wagons at 90 %: the train's damage per MGT is 0.9 times -> 6.75 MGT, 5.5e-6
    acc90 = damage.rail_damage_accounting(0.9 * d_pass, mgt_pass, "premium")
    mgt_same_index = (0.374e-6 / 2.97e-6) / acc90["damage_per_mgt"]
    assert_allclose(mgt_same_index, damage.wagon_corrected_mgt(6.08, 0.9), rtol=1e-12)
    assert_allclose(mgt_same_index, 6.75, rtol=1e-3)
    assert_allclose(acc90["rcf_per_100mgt"], 5.5e-6, rtol=1e-2)  # paper: 5.54e-6 rounded
    assert acc90["severity"] == "severe"


def test_accounting_per_wheel_pass_with_real_axle_load():
    # 0.374e-6 per wheel pass on each wheel of a rail, 22.67 t per axle (136 t / 6): the
    # numbers of the module docstring. A train of one locomotive: 6 wheels on the rail.
    axle_t = 136.0 / 6
    acc = damage.rail_damage_accounting(6 * 0.374e-6, 136.0 / 1e6, "premium")
    assert_allclose(acc["damage_per_mgt"], 0.374e-6 * 1e6 / axle_t, rtol=1e-12)
    assert_allclose(acc["damage_per_mgt"], 0.0165, rtol=1e-3)
    assert_allclose(acc["rcf_per_100mgt"], 4.90e-6, rtol=1e-3)
    assert acc["severity"] == "severe"
    # the visible crack (Miner 1) after mgt_to_failure's 60.6 MGT; the levels after
    assert_allclose(1.0 / acc["damage_per_mgt"], damage.mgt_to_failure(0.374e-6, axle_t),
                    rtol=1e-12)
    assert_allclose([acc["mgt_to_light"], acc["mgt_to_medium"], acc["mgt_to_heavy"]],
                    [15.1, 30.3, 90.9], rtol=2e-3)
    assert_allclose(acc["crack_growth_mm_per_100mgt"], 2.0 * 100 * 0.0165, rtol=1e-3)


def test_accounting_initial_damage_and_wear():
    d = np.array([1e-3, 1e-3, 1e-3, -1e-3, 0.0])
    d0 = np.array([0.0, 0.3, 2.0, 0.0, 0.0])
    acc = damage.rail_damage_accounting(d, 0.01, "normal", initial_damage=d0)
    per_mgt = 0.1
    assert_allclose(acc["mgt_to_light"][:2], [0.25 / per_mgt, 0.0])     # 0.3 > 0.25: reached
    assert_allclose(acc["mgt_to_medium"][:3], [5.0, 2.0, 0.0])
    assert_allclose(acc["mgt_to_heavy"][:3], [15.0, 12.0, 0.0])
    assert np.all(np.isinf([acc["mgt_to_heavy"][3], acc["mgt_to_heavy"][4]]))
    assert_array_equal(acc["severity"][3:], ["none", "none"])
    with pytest.raises(InputError) as err:
        damage.rail_damage_accounting(d, 0.0, "normal")
    assert err.value.field == "gross_mgt_per_pass"
    with pytest.raises(InputError) as err:
        damage.rail_damage_accounting(d, 0.01, "normal", initial_damage=-1.0)
    assert err.value.field == "initial_damage"


def test_mgt_to_severity_from_initial_index():
    r = 2e-6                                   # per 100 MGT, normal grade
    light, medium, heavy = damage.mgt_to_severity(r, "normal", initial_rcf=1e-6)
    assert_allclose([light, medium, heavy], [75.0, 200.0, 700.0], rtol=1e-12)


def test_severity_class_boundaries():
    # Table 1: bounds belong to the lower class
    t = damage.severity_thresholds("premium")
    assert_allclose([t["light"], t["medium"], t["heavy"]], [0.74e-6, 1.485e-6, 4.455e-6])
    vals = [-1e-6, 0.0, 0.5e-6, 0.74e-6, 1.0e-6, 1.485e-6, 4.0e-6, 4.455e-6, 4.5e-6]
    expected = ["none", "none", "light", "light", "medium", "medium", "heavy", "heavy", "severe"]
    assert_array_equal(damage.severity_class(vals, "premium"), expected)
    tn = damage.severity_thresholds("normal")
    assert_allclose([tn["light"], tn["medium"], tn["heavy"]], [2.5e-6, 5e-6, 15e-6])


def test_mgt_to_severity_conventions_against_paper():
    r = 0.374e-6 * 100 / 6.08
    light, medium, heavy = damage.mgt_to_severity(r, "premium")
    # threshold convention: T * 100 / rate
    assert_allclose([light, medium, heavy], [0.74e-4 / r, 1.485e-4 / r, 4.455e-4 / r], rtol=1e-12)
    assert_allclose(heavy, 72.4, rtol=1e-3)
    # class-entry convention reproduces the paper's "24 MGT to reach heavy at 6200 m" (Fig. 12)
    _, _, heavy_entry = damage.mgt_to_severity(r, "premium", convention="class_entry")
    assert_allclose(heavy_entry, 24.0, rtol=1e-2)
    # the paper's light/medium at "about 4 and 8 MGT" fit one rate of ~18.5e-6 per 100 MGT
    l2, m2, h2 = damage.mgt_to_severity(18.5e-6, "premium")
    assert_allclose([l2, m2, h2], [4.0, 8.0, 24.1], rtol=1e-2)
    # no RCF growth -> never
    assert np.all(np.isinf(damage.mgt_to_severity(-1e-6, "premium")))


def test_mgt_to_severity_bad_convention():
    with pytest.raises(InputError) as err:
        damage.mgt_to_severity(1e-6, "premium", convention="paper")
    assert err.value.field == "convention"


def test_wagon_fraction_validated():
    with pytest.raises(InputError) as err:
        damage.wagon_corrected_mgt(6.08, 0.0)
    assert err.value.field == "wagon_fraction"


def test_breakpoints_are_data_and_wear_branch_zero():
    # the functions take their breakpoints from the parameter set, not from code
    fn = damage.load_damage_function("normal")
    published_zero = dataclasses.replace(fn, wear_branch="zero")
    assert damage.burstow_rcf_damage(250.0, params=published_zero) == 0.0
    assert damage.burstow_rcf_damage(250.0, params=fn) < 0
    moved = dataclasses.replace(fn, tgamma_breakpoints_n=(0.0, 15.0, 65.0, 175.0))
    assert_allclose(damage.burstow_rcf_damage(40.0, params=moved), 1.0e-5 * 25 / 50, rtol=1e-12)


def test_bad_parameter_set_rejected():
    fn = damage.load_damage_function("premium")
    with pytest.raises(InputError):
        dataclasses.replace(fn, tgamma_breakpoints_n=(0.0, 65.0, 38.0, 175.0))
    with pytest.raises(InputError):
        dataclasses.replace(fn, wear_branch="clip")
    with pytest.raises(InputError):   # no positive value: no RCF peak
        dataclasses.replace(fn, damage_breakpoints=(0.0, 0.0, 0.0, 0.0, -1e-6))
