"""The loaded ore wagon on three-piece bogies (physics/vehicle/wagon.py): parameters, contract,
steady-state curving against geometry and published behaviour, warp and bending stiffness,
time domain.

Reference behaviour: facts-vehicles-track.md section A (geometric angle-of-attack bounds of a
rigid truck, centre-bowl friction moment), Iwnicki, Stichel, Orlova, Hecht 2015, "Dynamics of
railway freight vehicles", VSD 53(7) (three-piece bogie behaviour: flange contact in curves,
warp), Wolf 2004, "Truck warp: causes and cures", Interface Journal (low warp moment at the
wedges makes trucks warp), RESCO steered-truck wayside tests, ASME JRC-ICE2007 (standard
three-piece trucks show no significant steering in ~5 degree curves).
"""

import dataclasses

import numpy as np
import pandas as pd
import pytest

import physics
from physics.constants import GRAVITY_M_S2
from physics.errors import InputError
from physics.vehicle import StepInputs, simulate, steady_state, vehicle_model
from physics.vehicle.params import load_wagon
from physics.vehicle.suspension import friction_force
from physics.vehicle.wagon import (
    inter_axle_stiffness,
    turning_moment_nm,
    warp_characteristics,
    wedge_column_force_n,
)

WAGON = "wagon_ore_92t"
V50 = 50.0 / 3.6
WHEELS8 = [f"{b}{a}{s}" for b in (1, 2) for a in (1, 2) for s in ("l", "r")]
A = 1.829 / 2        # semi-wheelbase [m] (Barber truck, facts-vehicles-track.md A)


def _cond(**kw):
    base = dict(speed_m_s=V50, notch=0, curvature_1_m=0.0, cant_m=0.0,
                friction_coefficient=0.44, coupler_force_n=-2000.0)
    base.update(kw)
    return pd.DataFrame({k: [v] for k, v in base.items()})


@pytest.fixture(scope="module")
def params():
    return load_wagon()


@pytest.fixture(scope="module")
def curves():
    # 300 m without cant, 600 m with 50 mm, 50 km/h, coasting in the train (FLong -2 kN)
    rows = pd.concat([_cond(curvature_1_m=1 / 300), _cond(curvature_1_m=1 / 600, cant_m=0.05)],
                     ignore_index=True)
    return steady_state(rows, vehicle=WAGON)


def _aoa(d, ws):
    return d[f"angle_of_attack_rad_{ws}"].to_numpy()


# ----------------------------------------------------------------------------- parameters
def test_parameters_mass_and_three_piece_laws(params):
    m = vehicle_model(WAGON)
    np.testing.assert_allclose(m.total_mass, 92000.0, rtol=1e-9)     # Ahmad et al. 2023
    sn = params.spring_nest
    # wedge force by hand: static nest load (half a bogie's share of the body + half the
    # bolster), the control spring's share of the nest deflection, over tan(36.3 deg)
    w_nest = (params.carbody.mass_kg / 2 + params.bolster.mass_kg) * GRAVITY_M_S2 / 2
    k_nest = 7 * 572e3 + 2 * 393e3                   # 4.79 MN/m, facts-vehicles-track.md A
    np.testing.assert_allclose(k_nest, 4.79e6, rtol=1e-3)
    n_c = 393e3 * w_nest / k_nest / np.tan(np.radians(36.3))
    np.testing.assert_allclose(wedge_column_force_n(params), n_c, rtol=1e-12)
    warp = warp_characteristics(params)
    np.testing.assert_allclose(warp["slip_moment_nm"], 2 * 1.0 * 2 * sn.wedge_friction_coefficient
                               * n_c, rtol=1e-12)
    assert 10e3 < warp["slip_moment_nm"] < 100e3
    # centre bowl: M = (2/3) mu W R_b (facts-vehicles-track.md A: ~24 kN m for a 130 t car,
    # mu 0.3, 406 mm bowl), plus the side bearers' friction
    w = params.carbody.mass_kg * GRAVITY_M_S2 / 2
    sb = params.side_bearer
    expected = (2 / 3 * 0.3 * (w - 2 * sb.preload_n) * 0.203
                + 2 * 0.3 * sb.preload_n * sb.lateral_semi_spacing_m)
    np.testing.assert_allclose(turning_moment_nm(params), expected, rtol=1e-12)
    k = inter_axle_stiffness(params)
    # Scheffel's picture of a three-piece truck: stiff in bending, soft in shear
    assert k["bending_n_m_rad"] > 5e6 and k["shear_n_m"] < 2e6
    assert k["shear_stuck_n_m"] > k["shear_n_m"]


def test_friction_element_envelope_and_hysteresis():
    k, f_s = np.array([1e6]), np.array([1e3])
    u = np.array([[0.0005], [0.002], [0.0015], [-0.002]])
    slip = 0.0
    forces = []
    for row in u:
        f, slip = friction_force(row, slip, k, f_s)
        forces.append(f[0])
    # stick (k u), slide at the limit, unload elastically from the slid position, reverse
    np.testing.assert_allclose(forces, [-500.0, -1000.0, -500.0, 1000.0], atol=1e-9)
    # from the square state the envelope: clip(k u, -F, F)
    f, _ = friction_force(np.array([0.003]), 0.0, k, f_s)
    np.testing.assert_allclose(f, [-1000.0])


# ----------------------------------------------------------------------------- contract
def test_tgamma_selects_the_vehicle_and_the_default_stays_the_locomotive():
    rows = _cond(curvature_1_m=1 / 1200, cant_m=0.065)
    wagon = physics.tgamma(rows, vehicle=WAGON)
    assert list(wagon.columns) == [f"tgamma_{w}" for w in WHEELS8]
    assert np.isfinite(wagon.to_numpy()).all() and (wagon.to_numpy() >= 0).all()
    loco = physics.tgamma(rows)
    assert list(loco.columns) == list(physics.TGAMMA_COLUMNS)
    by_params = physics.tgamma(rows, vehicle=load_wagon())
    pd.testing.assert_frame_equal(by_params, wagon)
    with pytest.raises(InputError, match="unknown vehicle"):
        physics.tgamma(rows, vehicle="no_such_wagon")


def test_wagon_refuses_a_notch_and_takes_its_own_coupler_balance():
    rows = pd.concat([_cond(), _cond(notch=3)], ignore_index=True)
    with pytest.raises(InputError, match="no traction") as err:
        physics.tgamma(rows, vehicle=WAGON)
    assert err.value.row == 2 and err.value.field == "notch"
    # default FLong = -(Davis A + B v + 6116 m_t / R) of the 92 t wagon (wagon_ore_92t.toml:
    # A = 556 N, B = 66.7 N s/m; the AREA curving rule), not the lead locomotive's balance
    rows = pd.DataFrame({"speed_m_s": [V50], "notch": [0], "curvature_1_m": [1 / 1200],
                         "cant_m": [0.065]})
    d = steady_state(rows, vehicle=WAGON)
    expected = -(556.0 + 66.7 * V50 + 6116.0 / 1200 * 92.0)
    with_default = physics.tgamma(rows, vehicle=WAGON)
    explicit = physics.tgamma(rows.assign(coupler_force_n=expected), vehicle=WAGON)
    np.testing.assert_allclose(with_default.to_numpy(), explicit.to_numpy(), rtol=1e-9)
    np.testing.assert_allclose(d["tractive_effort_n"], 0.0, atol=2e3)   # free-rolling axles
    with pytest.raises(InputError, match="no traction"):
        m = vehicle_model(WAGON)
        m.initial_state(StepInputs(speed_m_s=V50, notch=8))


# ----------------------------------------------------------------------------- tangent
def test_tangent_coasting_symmetric_and_small():
    d = steady_state(_cond(), vehicle=WAGON)
    left = d[[f"tgamma_{b}{a}l" for b in (1, 2) for a in (1, 2)]].to_numpy()
    right = d[[f"tgamma_{b}{a}r" for b in (1, 2) for a in (1, 2)]].to_numpy()
    np.testing.assert_allclose(left, right, rtol=1e-6, atol=1e-9)
    assert left.max() < 5.0     # only the small creep of the coupler balance
    loads = d[[f"normal_force_n_{w}" for w in WHEELS8]].to_numpy()
    np.testing.assert_allclose(loads.sum(), 92000.0 * GRAVITY_M_S2, rtol=2e-3)


# ----------------------------------------------------------------------------- curves
def test_300m_curve_leading_wheelset_of_each_bogie_carries_the_largest_high_rail_tgamma(curves):
    d = curves.iloc[[0]]
    for b in (1, 2):
        lead, trail = d[f"tgamma_{b}1l"].iloc[0], d[f"tgamma_{b}2l"].iloc[0]
        assert lead > 3 * trail          # right-hand curve: left is the high rail
        assert d[f"contact_angle_rad_{b}1l"].iloc[0] > 0.5   # flange / gauge-corner contact
    high = d[[f"tgamma_{w}" for w in WHEELS8 if w.endswith("l")]].iloc[0]
    # the outer leading wheel wears most (Wang and Gao, cited in Iwnicki et al. 2015)
    assert high.idxmax() == "tgamma_11l"


def test_angles_of_attack_within_the_rigid_truck_geometry(curves):
    # facts-vehicles-track.md A [derived]: a rigid truck of wheelbase 2a has a leading AoA of
    # a/R (centred) to 2a/R (trailing axle radial): 3.05 to 6.1 mrad at 300 m; the model's
    # trucks sit inside, 10 % tolerance on the bounds
    for row, radius in ((0, 300.0), (1, 600.0)):
        for b in (1, 2):
            lead = _aoa(curves, f"{b}1")[row]
            trail = _aoa(curves, f"{b}2")[row]
            assert 0.9 * A / radius <= lead <= 1.1 * 2 * A / radius, (b, radius, lead)
            assert abs(trail) < A / radius
    # standard three-piece trucks do not steer in ~5 degree (~350 m) curves (RESCO 2007,
    # Louden TN wayside site): the wheelsets stay nearly parallel, their AoA difference close
    # to the 2a/R of parallel axles (at least 60 % of it)
    diff = _aoa(curves, "11")[0] - _aoa(curves, "12")[0]
    assert diff >= 0.6 * 2 * A / 300.0


def test_warp_and_bending_stiffness_effects(params):
    row = _cond(curvature_1_m=1 / 300)

    def lead_aoa(p):
        return steady_state(row, vehicle=p)["angle_of_attack_rad_11"].iloc[0]

    base = lead_aoa(params)
    # bending (inter-axle yaw, the adapters' longitudinal stiffness): a stiffer bogie raises
    # the leading-axle AoA (less self-steering), monotonically
    bend = [lead_aoa(dataclasses.replace(params, adapter=dataclasses.replace(
        params.adapter, longitudinal_stiffness_n_m=s * params.adapter.longitudinal_stiffness_n_m)))
        for s in (0.1, 0.3, 3.0)]
    assert bend[0] < bend[1] < base < bend[2]
    # warp: worn, low-friction wedges (mu 0.1) let the leading truck warp in the 300 m curve
    # and raise its AoA (Wolf 2004: insufficient warp moment at the wedges; Iwnicki et al.
    # 2015: flange contact in curves from warping); an elastic warp restraint
    # (cross-bracing, 30 MN m/rad) squares it again
    worn = dataclasses.replace(params, spring_nest=dataclasses.replace(
        params.spring_nest, wedge_friction_coefficient=0.1))
    braced = dataclasses.replace(worn, spring_nest=dataclasses.replace(
        worn.spring_nest, warp_restraint_n_m_rad=30e6))
    a_worn, a_braced = lead_aoa(worn), lead_aoa(braced)
    assert a_worn > 1.2 * base
    assert a_braced < a_worn - 0.5 * (a_worn - base)


# ----------------------------------------------------------------------------- time domain
def test_steady_state_is_a_fixed_point_of_the_time_domain():
    m = vehicle_model(WAGON)
    inp = StepInputs(speed_m_s=V50, curvature_1_m=1 / 600, cant_m=0.05, coupler_force_n=-2e3)
    s0 = m.initial_state(inp)
    s1, out = m.step(s0, 0.2, inp)
    ref = physics.tgamma(_cond(curvature_1_m=1 / 600, cant_m=0.05), vehicle=WAGON)
    np.testing.assert_allclose(out["tgamma_n"][0], ref.iloc[0].to_numpy(), rtol=1e-4)
    np.testing.assert_allclose(s1["q"], s0["q"], atol=1e-7)


def test_simulate_curve_entry_settles_on_the_steady_state():
    from physics.track import route_from_arrays

    route = route_from_arrays([0.0, 30.0, 60.0, 200.0], [0.0, 0.0, 600.0, 600.0],
                              [0.0, 0.0, 50.0, 50.0], [0.0] * 4, [80.0] * 4)
    df = simulate(route, start_m=20.0, end_m=86.0, speed_m_s=V50, coupler_force_n=-2e3,
                  vehicle=WAGON, output_interval_s=0.2)
    assert (df["notch"] == 0).all() and df["chainage_m"].iloc[-1] >= 86.0
    assert {f"tgamma_n_{w}" for w in WHEELS8} <= set(df.columns)
    ref = physics.tgamma(_cond(curvature_1_m=1 / 600, cant_m=0.05), vehicle=WAGON)
    ref = ref.iloc[0].to_numpy()
    # the last 1.6 s, all wheelsets in the full curve: the dry friction of the wedges and the
    # centre bowl sticks and slips (a slow stick-slip oscillation of some per cent) and
    # remembers the transition (hysteresis), while the steady state is the friction's
    # envelope from the square truck: the mean within 15 % of the largest Tγ, not the 2 %
    # of the frictionless locomotive (tests/physics/test_vehicle.py)
    tg = df[[f"tgamma_n_{w}" for w in WHEELS8]].to_numpy()[-8:].mean(axis=0)
    assert np.abs(tg - ref).max() < 0.15 * ref.max()
    assert np.argmax(tg) == np.argmax(ref) == 0      # 11l, the outer leading wheel
