"""Model files: atomic saves, the weights' hash, and one-line errors for damaged pairs.

Every malformed file is made here, from a freshly saved model; each case asserts one line
naming the file (and the key), and that loading changed nothing on disk.
"""

import hashlib
import io
import json
import logging
import math
import shutil

import numpy as np
import pandas as pd
import pytest
import torch

from physics.conditions import COLUMNS, TGAMMA_COLUMNS
from physics.errors import InputError
from surrogate.doe import sobol_plan
from surrogate.model import TgammaEnsemble, load_model
from tests.surrogate.analytic import analytic_tgamma, constant_balance


def _fit(seed):
    plan = sobol_plan(120, seed=seed, coupler_balance=constant_balance)[list(COLUMNS)]
    model = TgammaEnsemble(n_members=2, hidden=(8,), max_epochs=3, random_state=seed)
    return model.fit(plan, analytic_tgamma(plan)), plan


@pytest.fixture(scope="module")
def two_models():
    (a, plan), (b, _) = _fit(1), _fit(2)
    return a, b, plan


def _snapshot(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def _one_line_error(path, *fragments):
    folder = path.parent
    before = _snapshot(folder)
    with pytest.raises(InputError) as info:
        load_model(path)
    message = str(info.value)
    assert "\n" not in message, message
    for fragment in fragments:
        assert fragment in message, message
    assert _snapshot(folder) == before  # loading never writes
    return message


def test_save_records_the_weights_hash_and_leaves_nothing_else(two_models, tmp_path):
    a, _, _ = two_models
    a.save(tmp_path / "m")
    side = json.loads((tmp_path / "m.json").read_text())
    assert side["weights_sha256"] == hashlib.sha256((tmp_path / "m.pt").read_bytes()).hexdigest()
    # no temporary, pending or lock file is left beside the pair
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.json", "m.pt"]


def test_mixed_pair_is_refused(two_models, tmp_path):
    a, b, _ = two_models
    a.save(tmp_path / "a")
    b.save(tmp_path / "b")
    shutil.copy(tmp_path / "b.json", tmp_path / "a.json")
    _one_line_error(tmp_path / "a", "a.pt", "does not match its sidecar a.json", "different saves")


def test_every_moment_of_an_interrupted_save_loads_the_old_or_the_new_pair(two_models, tmp_path):
    # The on-disk states a save passes through (TgammaEnsemble.save's Notes), built by hand;
    # the SIGKILL tests in test_reliability_crash.py reach them with a real kill.
    a, b, plan = two_models
    old = tmp_path / "old"
    new = tmp_path / "new"
    a.save(old / "m")
    b.save(new / "m")
    pred_a, pred_b = a.predict(plan), b.predict(plan)
    work = tmp_path / "work"
    # 1. the new sidecar is pending, the weights not yet renamed: the old pair
    shutil.copytree(old, work)
    shutil.copy(new / "m.json", work / "m.json.pending")
    pd.testing.assert_frame_equal(load_model(work / "m").predict(plan), pred_a)
    # 2. new weights renamed, the sidecar still pending: the new pair
    shutil.copy(new / "m.pt", work / "m.pt")
    pd.testing.assert_frame_equal(load_model(work / "m").predict(plan), pred_b)
    # the next save completes (or drops) what was pending, then writes its own pair
    a.save(work / "m")
    assert sorted(p.name for p in work.iterdir()) == ["m.json", "m.pt"]
    pd.testing.assert_frame_equal(load_model(work / "m").predict(plan), pred_a)
    # 3. a first save ever, killed after the weights: only .pt and the pending sidecar
    first = tmp_path / "first"
    first.mkdir()
    shutil.copy(new / "m.pt", first / "m.pt")
    shutil.copy(new / "m.json", first / "m.json.pending")
    pd.testing.assert_frame_equal(load_model(first / "m").predict(plan), pred_b)


def test_reserved_metadata_keys_are_refused(two_models, tmp_path):
    a, _, _ = two_models
    with pytest.raises(ValueError, match="weights_sha256"):
        a.save(tmp_path / "m", metadata={"weights_sha256": "0" * 64})
    assert not (tmp_path / "m.pt").exists()


# -- damaged weights ---------------------------------------------------------------------

def _rehash(base, blob):
    """Write ``blob`` as the weights and make the sidecar's hash match it."""
    base.with_suffix(".pt").write_bytes(blob)
    side = json.loads(base.with_suffix(".json").read_text())
    side["weights_sha256"] = hashlib.sha256(blob).hexdigest()
    base.with_suffix(".json").write_text(json.dumps(side))


class _Payload:
    def __reduce__(self):
        return (print, ("this would run on load",))


def _torch_bytes(obj):
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    return buffer.getvalue()


@pytest.mark.parametrize("case", ["empty", "truncated", "random"])
def test_damaged_weights_fail_the_hash_check(two_models, tmp_path, case):
    a, _, _ = two_models
    base = a.save(tmp_path / "m")
    pt = base.with_suffix(".pt")
    blob = pt.read_bytes()
    pt.write_bytes({"empty": b"", "truncated": blob[: len(blob) // 2],
                    "random": np.random.default_rng(0).bytes(len(blob))}[case])
    _one_line_error(base, "m.pt", "does not match its sidecar m.json")


@pytest.mark.parametrize("case, fragment", [
    ("empty", "is empty (0 bytes)"),
    ("truncated", "is not a readable torch state_dict (truncated or damaged"),
    ("random", "is not a torch state_dict file (not a zip archive"),
    ("pickle", "holds Python objects other than tensors: refused"),
    ("nan", "holds NaN or infinite values"),
    ("integers", "not floating point"),
    ("shapes", "weights do not match the sidecar"),
])
def test_weights_that_match_their_hash_are_still_checked(two_models, tmp_path, case, fragment):
    # someone rewrote the hash too: the weights themselves are still validated
    a, _, _ = two_models
    base = a.save(tmp_path / "m")
    blob = base.with_suffix(".pt").read_bytes()
    state = torch.load(io.BytesIO(blob), weights_only=True)
    key = next(iter(state))
    bad = {"empty": b"", "truncated": blob[: len(blob) // 2],
           "random": np.random.default_rng(1).bytes(2000),
           "pickle": _torch_bytes({**state, key: _Payload()}),
           "nan": _torch_bytes({**state, key: torch.full_like(state[key], math.nan)}),
           "integers": _torch_bytes({**state, key: state[key].to(torch.int64)}),
           "shapes": _torch_bytes({**state, key: state[key][:, :1]})}[case]
    _rehash(base, bad)
    message = _one_line_error(base, "m.pt", fragment)
    assert "weights_only=False" not in message


# -- damaged sidecars --------------------------------------------------------------------

def _edit(side, path, value):
    *parents, last = path
    target = side
    for k in parents:
        target = target[k]
    if value is _DELETE:
        del target[last]
    else:
        target[last] = value


_DELETE = object()


@pytest.mark.parametrize("path, value, field, fragment", [
    (("scalers",), _DELETE, "scalers", "missing"),
    (("weights_sha256",), _DELETE, "weights_sha256", "missing"),
    (("bounds", "speed_m_s", 0), None, "bounds.speed_m_s[0]", "must be a number, got null"),
    (("bounds", "notch"), [8, -8], "bounds.notch", "lower bound 8 above upper bound -8"),
    (("scalers", "feature_mean"), [0.0] * 3, "scalers.feature_mean", "must have 11 values"),
    (("scalers", "target_scale"), "wide", "scalers.target_scale", "must be 12 values"),
    (("scalers", "feature_scale", 4), 0.0, "scalers.feature_scale[4]", "must be > 0"),
    (("scalers", "feature_mean", 2), math.nan, "scalers.feature_mean[2]", "must be finite"),
    (("hyperparameters", "n_members"), 1, "hyperparameters.n_members", "must be >= 2"),
    (("hyperparameters", "hidden"), "128", "hyperparameters.hidden", "must be an array"),
    (("hyperparameters", "mirror"), "yes", "hyperparameters.mirror", "true or false"),
    (("hyperparameters", "dropout"), 0.1, "hyperparameters.dropout", "unknown key"),
    (("feature_constants", "n_axles"), 6.5, "feature_constants.n_axles", "an integer"),
    (("features",), {"speed_m_s": "m/s"}, "features", "must be 11 values, got an object"),
    (("weights_sha256",), "abc", "weights_sha256", "SHA-256"),
    (("format",), "railtwin-surrogate/0", "format", "not a railtwin-surrogate/1 sidecar"),
])
def test_malformed_sidecar_names_the_key(two_models, tmp_path, path, value, field, fragment):
    a, _, _ = two_models
    base = a.save(tmp_path / "m")
    js = base.with_suffix(".json")
    side = json.loads(js.read_text())
    _edit(side, path, value)
    js.write_text(json.dumps(side))  # json writes NaN as the non-standard token NaN
    _one_line_error(base, "m.json", f"field '{field}'", fragment)


@pytest.mark.parametrize("text, fragment", [
    ("[1, 2, 3]", "the sidecar must be an object, got an array"),
    ("", "not valid JSON"),
    ('{"format": "railtwin-surrogate/1"', "not valid JSON"),
    ("\xff\xfe{}", "not valid JSON"),
])
def test_sidecar_that_is_not_an_object(two_models, tmp_path, text, fragment):
    a, _, _ = two_models
    base = a.save(tmp_path / "m")
    base.with_suffix(".json").write_text(text)
    _one_line_error(base, "m.json", fragment)


def test_shipped_sidecar_passes_the_schema_and_its_hash():
    model = load_model()
    side = json.loads(model.path_.with_suffix(".json").read_text())
    assert side["weights_sha256"] == hashlib.sha256(
        model.path_.with_suffix(".pt").read_bytes()).hexdigest()


# -- predict() edge cases (issue 13, deliverable 6) ---------------------------------------

@pytest.mark.parametrize("batch_size", [-5, 0, 2.5, True, "64"])
def test_predict_refuses_a_bad_batch_size(two_models, batch_size):
    a, _, plan = two_models
    with pytest.raises(InputError, match=r"field 'batch_size': must be a positive integer"):
        a.predict(plan, batch_size=batch_size)


def test_predict_small_batches_give_the_same_values(two_models):
    a, _, plan = two_models
    small, whole = a.predict(plan, batch_size=7), a.predict(plan)
    # float32 GEMMs of other shapes round differently: 1e-5 relative, far below the 2 N budget
    np.testing.assert_allclose(small[list(TGAMMA_COLUMNS)], whole[list(TGAMMA_COLUMNS)],
                               rtol=1e-5)
    assert (small["out_of_domain"] == whole["out_of_domain"]).all()


def test_predict_warns_about_unknown_columns(two_models, caplog):
    a, _, plan = two_models
    misspelt = plan.rename(columns={"friction_coefficient": "friction"})
    with caplog.at_level(logging.WARNING, logger="surrogate.model"):
        a.predict(misspelt)
    text = caplog.text
    assert "['friction'] are not used" in text and "'friction_coefficient'?" in text
    assert "take their defaults" in text
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="surrogate.model"):
        a.predict(plan)
    assert "not used" not in caplog.text


def test_predict_refuses_an_overflowing_condition(two_models):
    a, _, plan = two_models
    far = plan.iloc[:3].copy()
    far.iloc[1, list(far.columns).index("coupler_force_n")] = 1e300
    with pytest.raises(InputError, match=r"row 2: the surrogate's output is not finite.*"
                                         r"coupler_force_n = 1e\+300"):
        a.predict(far)


def test_save_to_an_unwritable_place_is_one_line(two_models, tmp_path):
    a, _, _ = two_models
    (tmp_path / "file").write_text("not a folder")
    with pytest.raises(InputError, match=r"file/sub: cannot be written \(") as info:
        a.save(tmp_path / "file" / "sub" / "m")
    assert "\n" not in str(info.value)
