"""The surrogate pipeline for another vehicle than the locomotive: the ore wagon.

One mechanism serves both (surrogate.doe.surrogate_vehicle): the wagon's design space, the
generation of its 8 Tγ columns, its features, sidecar and loading, training and the registry.
An analytic stand-in of the wagon's physics (tests/surrogate/analytic.py) keeps it fast; the
shipped wagon model against the real physics is test_shipped_wagon.py.
"""

import json

import numpy as np
import pandas as pd
import pytest

from physics.conditions import COLUMNS, TGAMMA_COLUMNS
from physics.errors import InputError
from physics.vehicle import vehicle_model
from surrogate.doe import (
    ID_COLUMN,
    LOCOMOTIVE,
    check_plan,
    load_design_space,
    sobol_plan,
    surrogate_vehicle,
    vehicle_name,
)
from surrogate.generate import (
    generate,
    load_training_data,
    physics_fingerprint_of,
    physics_version,
    read_chunk,
)
from surrogate.model import (
    WAGON_FEATURES,
    TgammaEnsemble,
    default_model_path,
    load_model,
    mirror_swap_index,
    read_sidecar,
)
from surrogate.registry import list_models, staleness
from surrogate.train import train
from tests.surrogate.analytic import (
    POISON_FRICTION,
    WAGON_COLUMNS,
    analytic_tgamma,
    analytic_wagon_tgamma,
    constant_balance,
)

WAGON = "wagon_ore_92t"


# ----------------------------------------------------------------------------- vehicles
def test_vehicle_names_kinds_and_wheels():
    loco = surrogate_vehicle(None)
    assert loco.name == LOCOMOTIVE and loco.kind == "locomotive"
    assert loco.tgamma_columns == TGAMMA_COLUMNS and loco.physics_vehicle is None
    for alias in ("locomotive", "locomotive_ahmad2023", "locomotive_ahmad2023_multibody"):
        assert surrogate_vehicle(alias) == loco and vehicle_name(alias) == LOCOMOTIVE
    wagon = surrogate_vehicle(WAGON)
    assert wagon.kind == "wagon" and not wagon.has_traction
    assert wagon.tgamma_columns == WAGON_COLUMNS       # physics.tgamma's 8 columns, in order
    assert wagon.wheels == vehicle_model(WAGON).wheel_names
    assert surrogate_vehicle(wagon) is wagon
    with pytest.raises(InputError) as err:
        surrogate_vehicle("tram_x")
    assert err.value.field == "vehicle"


def test_wagon_validation_notch_zero_and_own_default_coupler_force():
    wagon = surrogate_vehicle(WAGON)
    rows = pd.DataFrame({"speed_m_s": [10.0, 20.0], "notch": [0, 0],
                         "curvature_1_m": [0.0, 1 / 500], "cant_m": [0.0, 0.05]})
    frame = wagon.validate(rows)
    # the wagon's own steady balance (minus its resistances, 1 to 4 kN), not the locomotive's
    expected = vehicle_model(WAGON).default_coupler_force_n(rows["speed_m_s"].to_numpy(),
                                                            rows["curvature_1_m"].to_numpy())
    np.testing.assert_allclose(frame["coupler_force_n"], expected)
    assert (frame["coupler_force_n"] < 0).all() and (frame["coupler_force_n"] > -5e3).all()
    with pytest.raises(InputError) as err:
        wagon.validate(rows.assign(notch=[0, 4]))
    assert (err.value.row, err.value.field) == (2, "notch")


# --------------------------------------------------------------------------------- DOE
def test_wagon_design_space_and_plan():
    space = load_design_space(vehicle=WAGON)
    assert space.notch == (0, 0)
    assert load_design_space().notch == (-8, 8)              # the locomotive's, unchanged
    plan = sobol_plan(1024, seed=1, vehicle=WAGON)
    assert (plan["notch"] == 0).all()
    f = plan["coupler_force_n"].to_numpy()
    # +-300 kN (data/doe/design_space.toml: the wagons' FLong in the LTS of both scenarios)
    assert np.abs(f).max() <= 300e3 and f.min() < -290e3 and f.max() > 290e3
    balance = surrogate_vehicle(WAGON).coupler_balance(
        speed_m_s=plan["speed_m_s"], notch=0, curvature_1_m=plan["curvature_1_m"])
    inside = np.abs(f) < 299e3
    dev = (f - balance)[inside]
    assert np.abs(dev).max() <= 300e3 + 1e-6 and dev.std() > 150e3   # uniform: 173 kN
    # the track dimensions are the locomotive's plan's (the same Sobol' points)
    loco = sobol_plan(1024, seed=1, coupler_balance=constant_balance)
    for c in ("speed_m_s", "curvature_1_m", "cant_m", "friction_coefficient"):
        np.testing.assert_array_equal(plan[c], loco[c])


def test_a_wagon_plan_with_a_notch_is_refused(tmp_path):
    plan = sobol_plan(20, seed=2, vehicle=WAGON)
    plan.loc[7, "notch"] = 3
    with pytest.raises(InputError) as err:
        check_plan(plan, vehicle=WAGON)
    assert (err.value.row, err.value.field) == (8, "notch")
    check_plan(plan)                 # a locomotive plan may have it
    path = tmp_path / "plan.csv"
    plan.to_csv(path, index=False)
    with pytest.raises(InputError) as err:
        generate(plan=path, out_dir=tmp_path / "out", vehicle=WAGON, n_jobs=1,
                 physics=analytic_wagon_tgamma)
    assert err.value.row == 9 and err.value.field == "notch"     # the file's line
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_wagon_design_space_table_checked(tmp_path):
    text = (load_design_space.__globals__["DESIGN_SPACE_FILE"]).read_text()
    bad = tmp_path / "space.toml"
    bad.write_text(text.replace("notch = [0, 0]", "notch = [-2, 2]"))
    with pytest.raises(InputError) as err:
        load_design_space(bad, vehicle=WAGON)
    assert err.value.field == "vehicles.wagon_ore_92t.notch"
    with pytest.raises(InputError) as err:
        load_design_space(bad, vehicle="locomotive_ahmad2023_multibody_x")
    assert err.value.field == "vehicle"


# -------------------------------------------------------------------------- generation
@pytest.fixture(scope="module")
def wagon_folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("wagon") / "training"
    plan = sobol_plan(300, seed=4, vehicle=WAGON)
    plan.loc[[5, 101], "friction_coefficient"] = POISON_FRICTION
    report = generate(plan=plan, out_dir=out, chunk_size=100, n_jobs=1,
                      physics=analytic_wagon_tgamma, vehicle=WAGON)
    return out, plan, report


def test_generate_writes_the_wagon_columns_and_records_the_vehicle(wagon_folder):
    out, plan, report = wagon_folder
    assert report["vehicle"] == WAGON and report["n_ok"] == 298 and report["n_failed"] == 2
    data = load_training_data(out)
    assert data.attrs["vehicle"] == WAGON
    assert data.attrs["tgamma_columns"] == list(WAGON_COLUMNS)
    assert list(data.columns) == [ID_COLUMN, *COLUMNS, *WAGON_COLUMNS]
    ok = plan[~plan[ID_COLUMN].isin([5, 101])].reset_index(drop=True)
    np.testing.assert_array_equal(data[list(WAGON_COLUMNS)],
                                  analytic_wagon_tgamma(ok[list(COLUMNS)]))
    frame, meta = read_chunk(out / "chunk_00000.parquet")   # columns from its metadata
    assert meta["vehicle"] == WAGON and "tgamma_11l" in frame
    assert json.loads((out / "manifest.json").read_text())["vehicle"] == WAGON
    # rerun: resumes (nothing computed); the same plan for another vehicle is another set
    again = generate(plan=plan, out_dir=out, chunk_size=100, n_jobs=1,
                     physics=analytic_wagon_tgamma, vehicle=WAGON)
    assert again["n_computed"] == 0
    with pytest.raises(InputError) as err:
        generate(plan=plan.assign(notch=0), out_dir=out, chunk_size=100, n_jobs=1,
                 physics=analytic_wagon_tgamma)
    assert "vehicle wagon_ore_92t here, locomotive_ahmad2023 now" in err.value.reason


def _seven_wheels(conditions):
    return analytic_wagon_tgamma(conditions).drop(columns="tgamma_22r")


def test_physics_missing_a_wagon_column_fails_each_row(tmp_path):
    plan = sobol_plan(10, seed=5, vehicle=WAGON)
    report = generate(plan=plan, out_dir=tmp_path / "t", n_jobs=1, physics=_seven_wheels,
                      vehicle=WAGON)
    assert report["n_ok"] == 0 and report["n_failed"] == 10
    # the locomotive's 12 columns are a superset of the wagon's 8: only those 8 are kept
    report = generate(plan=plan, out_dir=tmp_path / "u", n_jobs=1, physics=analytic_tgamma,
                      vehicle=WAGON)
    assert report["n_ok"] == 10
    assert list(load_training_data(tmp_path / "u").columns) == [ID_COLUMN, *COLUMNS,
                                                                 *WAGON_COLUMNS]


def test_physics_version_and_fingerprint_per_vehicle():
    loco, wagon = physics_version(), physics_version(vehicle=WAGON)
    assert loco.startswith("railtwin-physics-") and "+fp." in loco and WAGON not in loco
    assert wagon.startswith("railtwin-physics-") and f"+{WAGON}+fp." in wagon
    assert physics_fingerprint_of(wagon, vehicle=WAGON)["vehicle"] == WAGON
    assert physics_fingerprint_of(wagon) is None            # not the locomotive's version
    assert physics_fingerprint_of(loco)["vehicle"] is None


# ------------------------------------------------------------------------------- model
@pytest.fixture(scope="module")
def wagon_model(wagon_folder, tmp_path_factory):
    out, _, _ = wagon_folder
    path = tmp_path_factory.mktemp("models") / "tgamma_wagon"
    report = train(out, path, n_members=3, max_epochs=60, hidden=(32, 32), batch_size=32,
                   baseline=False)
    return path, report


def test_trained_wagon_model_has_its_outputs_features_and_sidecar(wagon_model, wagon_folder):
    path, report = wagon_model
    assert report["vehicle"] == WAGON
    side = read_sidecar(path.with_suffix(".json"))
    assert side["vehicle"] == {"name": WAGON, "kind": "wagon",
                               "wheels": ["11l", "11r", "12l", "12r", "21l", "21r", "22l",
                                          "22r"]}
    assert [f["name"] for f in side["features"]] == list(WAGON_FEATURES)
    assert set(side["metrics"]["network"]) == {*WAGON_COLUMNS, "worst"}
    assert side["physics_fingerprint"] is None   # the stand-in physics has no fingerprint
    model = load_model(path)
    assert model.vehicle_ == surrogate_vehicle(WAGON)
    data = load_training_data(wagon_folder[0])
    test = data[data[ID_COLUMN].isin(side["split"]["test_ids"])]
    pred = model.predict(test[list(COLUMNS)])
    assert list(pred.columns) == [*WAGON_COLUMNS, *(f"{c}_std" for c in WAGON_COLUMNS),
                                  "out_of_domain", "out_of_domain_feature"]
    err = np.abs(pred[list(WAGON_COLUMNS)].to_numpy() - test[list(WAGON_COLUMNS)].to_numpy())
    scale = test[list(WAGON_COLUMNS)].to_numpy().std()
    assert err.mean() < 0.2 * scale          # it learnt something (a small, short fit)


def test_wagon_model_predictions_mirror_notch_and_default_coupler(wagon_model):
    model = load_model(wagon_model[0])
    rows = pd.DataFrame({"speed_m_s": [12.0, 18.0], "notch": [0, 0],
                         "curvature_1_m": [1 / 600, 1 / 900], "cant_m": [0.05, 0.02],
                         "friction_coefficient": [0.4, 0.3], "coupler_force_n": [5e4, -8e4]})
    right = model.predict(rows)[list(WAGON_COLUMNS)].to_numpy()
    left = model.predict(rows.assign(curvature_1_m=-rows["curvature_1_m"]))
    swap = np.array(WAGON_COLUMNS)[mirror_swap_index(WAGON_COLUMNS)]
    np.testing.assert_array_equal(left[list(swap)].to_numpy(), right)
    with pytest.raises(InputError) as err:
        model.predict(rows.assign(notch=[0, 2]))
    assert (err.value.row, err.value.field) == (2, "notch")
    no_f = model.predict(rows.drop(columns="coupler_force_n"))
    balance = vehicle_model(WAGON).default_coupler_force_n(rows["speed_m_s"].to_numpy(),
                                                           rows["curvature_1_m"].to_numpy())
    np.testing.assert_array_equal(no_f.to_numpy(),
                                  model.predict(rows.assign(coupler_force_n=balance)).to_numpy())


def test_a_wagon_sidecar_is_checked_against_its_own_schema(wagon_model, tmp_path):
    path = wagon_model[0]
    side = json.loads(path.with_suffix(".json").read_text())
    for change, field in (
            (lambda s: s["scalers"]["target_scale"].append(1.0), "scalers.target_scale"),
            (lambda s: s["vehicle"].update(kind="tram"), "vehicle.kind"),
            (lambda s: s["vehicle"]["wheels"].pop(), "scalers.target_mean"),
            (lambda s: s["feature_constants"].update(n_axles=4), "feature_constants.n_axles"),
            (lambda s: s["outputs"].reverse(), "outputs")):
        bad = json.loads(json.dumps(side))
        change(bad)
        js = tmp_path / "m.json"
        js.write_text(json.dumps(bad))
        with pytest.raises(InputError) as err:
            read_sidecar(js)
        assert err.value.field == field, (field, err.value)


def test_the_locomotive_sidecar_without_a_vehicle_still_loads_as_the_locomotive():
    side = json.loads(default_model_path().with_suffix(".json").read_text())
    model = load_model()
    if "vehicle" not in side:        # the shipped locomotive model predates the record
        assert model.vehicle_ == surrogate_vehicle(None)
    assert model.tgamma_columns_ == TGAMMA_COLUMNS
    assert default_model_path(WAGON).name == "tgamma_wagon_ore_92t"


def test_a_fit_with_the_wrong_constants_or_targets_is_refused():
    plan = sobol_plan(64, seed=6, vehicle=WAGON)
    y = analytic_wagon_tgamma(plan[list(COLUMNS)])
    from surrogate.model import load_feature_constants

    with pytest.raises(InputError) as err:
        TgammaEnsemble(n_members=2, hidden=(4,), max_epochs=1).fit(
            plan[list(COLUMNS)], y, vehicle=WAGON, constants=load_feature_constants())
    assert err.value.field == "constants"
    with pytest.raises(InputError) as err:       # a wagon's 8 targets for the locomotive
        TgammaEnsemble(n_members=2, hidden=(4,), max_epochs=1).fit(plan[list(COLUMNS)], y)
    assert err.value.field == "tgamma_13l"


# ---------------------------------------------------------------------------- registry
def test_registry_lists_and_judges_each_vehicle(wagon_model):
    path = wagon_model[0]
    models = list_models(path.parent)
    assert list(models["vehicle"]) == [WAGON]
    side = json.loads(path.with_suffix(".json").read_text())
    # the stand-in's version is not the wagon physics': stale against the wagon's version
    reason = staleness(side)
    assert reason is not None and physics_version(vehicle=WAGON) in reason
