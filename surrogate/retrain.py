r"""The retraining job (``railtwin retrain``): the twin learns from the field, in two gated parts.

The paper's digital twin is to be "enhanced using measured and corresponding simulated data over
the time of operation" (Ahmad et al. 2023, section 7). Decision-support layer: it reads the
store (:mod:`surrogate.store`) and uses the surrogate core; the CLI only parses and prints.

**a. Surrogate** (:func:`retrain_surrogate`)

1. *Conditions seen in operation.* Each ingested operation log (a locomotive event recorder's
   time, chainage, speed and notch) is replayed by the whole-train LTS driven by the **logged
   notch schedule by chainage** (:func:`notch_schedule`: the notch of each sample holds until
   the next sample's chainage, the LTS's :class:`~physics.longitudinal.NotchScheduleDriver`),
   from the first moving sample at its logged speed; the logged speed is the check
   (:func:`reconstruct_run` reports the RMS and largest speed difference by chainage, and the
   difference in running time). Every locomotive's speed, notch and coupler force FLong
   (the LTS) and the track's curvature, cant and friction at its position
   (:data:`physics.conditions.COLUMNS`) are taken every ``record_interval_s``.
2. *Where the served model is weakest.* The served model (the registry's, verified by hash)
   predicts them all; conditions outside its training domain come first, then the most
   uncertain (mean ensemble standard deviation over the 12 wheels), one per cell of a grid
   over the condition space (near-duplicates and conditions already in its training set
   left out), up to ``budget`` (:func:`select_conditions`).
3. *Labels from the physics*, through :func:`surrogate.generate.generate` (joblib, or the
   Dask scheduler when given; resumable chunks: labels already computed are never
   recomputed), into a new folder: the **new training-set version** is the served model's
   set (its folders, unchanged) plus that folder (:func:`training_set_frame`).
4. *A candidate*, fine-tuned from the served weights (``init="served"``, the default; or
   trained afresh, ``"scratch"``) on the served model's training and validation rows plus
   the new points of the training blocks (the new points are split by 2 km blocks of
   chainage, so the test points are places the candidate did not see).
5. *The gate* (:func:`surrogate_gate`): candidate and served model on the same fixed held-out
   set (the served model's test ids) and on the new test points. Promote only if the
   candidate is no worse on the held-out set (MAE within ``held_out_tolerance``, relative,
   and damage-regime agreement within ``regime_tolerance``) and has a lower MAE on the new
   points, by more than their sampling noise (the bootstrap 95 % interval of the paired
   difference below zero: :func:`paired_difference`). Both sets of metrics and the decision
   go to the store (``gate_decisions``, ``retrain_runs``, the candidate's ``models`` row), and
   a promotion is atomic (:func:`surrogate.store.add_model_version`).

**b. Damage calibration** (:func:`retrain_calibration`): the predicted accumulated damage at
each inspection's date and place (:func:`surrogate.store.damage_state` from the stored scans of
the rail grade) against the inspected crack depth: an isotonic regression of depth on the Miner
damage (monotone: more predicted damage never means a shallower crack, and nothing else is
assumed about the shape), per rail grade, with its uncertainty (held-out residual quantiles and
a bootstrap band), cross-validated by site; kept (served) only if it classifies held-out
inspections better than no calibration: a lower mean absolute error in Table 1 classes, by
more than the sampling noise (the bootstrap 95 % interval over sites of the difference below
zero).

Crash safety (issue 14): a run holds a lock on its work folder; everything it computes is kept
there (the replayed conditions, the selection, the labels folder, the candidate), written
atomically, under a key of its inputs, so a rerun after ``kill -9`` resumes; the store changes
only in transactions, and the served model only by an atomic promotion.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import math
import os
import socket
import time
from pathlib import Path

import numpy as np
import pandas as pd

from physics.conditions import COLUMNS, TGAMMA_COLUMNS
from physics.errors import InputError
from surrogate import generate as gen
from surrogate import store as st
from surrogate.atomic import locked, make_folder, write_bytes_atomic

log = logging.getLogger(__name__)

#: Format of the files a retraining run keeps in its work folder.
WORK_FORMAT = "railtwin-retrain/1"
#: Environment variable naming the folder of the retraining runs' work (else beside the store).
WORK_ENV = "RAILTWIN_RETRAIN_DIR"
#: The parts of a run.
PARTS = ("surrogate", "calibration")
#: Speeds below this are left out of the selection [m/s]: a standing locomotive makes no wheel
#: pass (damage counts per passage) and steady creepage is undefined at rest.
MIN_SPEED_M_S = 1.0
#: Resolution of the de-duplicating grid over the condition space (SI, the condition columns;
#: notch: whole notches).
#: ``damage_calibrations.method`` of the fits of :func:`retrain_calibration` (<= 64 characters).
CALIBRATION_METHOD = "isotonic: inspected crack depth [mm] on predicted Miner damage"
SELECTION_CELL = {"speed_m_s": 0.5, "notch": 1.0, "curvature_1_m": 5e-5, "cant_m": 0.005,
                  "friction_coefficient": 0.01, "coupler_force_n": 10e3}


def _default_physics():
    """The physics that labels new points (``physics.tgamma``; a test harness replaces it)."""
    import physics

    return physics.tgamma


def default_work_dir() -> Path:
    """The retraining runs' work: ``$RAILTWIN_RETRAIN_DIR``, else ``retrain/`` beside the
    default database (``$XDG_DATA_HOME/railtwin/retrain``)."""
    text = os.environ.get(WORK_ENV, "").strip()
    return Path(text).expanduser() if text else st.default_db_path().parent / "retrain"


@dataclasses.dataclass(frozen=True)
class RetrainSettings:
    """Settings of ``railtwin retrain`` (SI units).

    Attributes
    ----------
    parts : tuple of str
        ``"surrogate"`` and/or ``"calibration"``.
    budget : int
        New conditions labelled by the physics per run, at most.
    record_interval_s, time_step_s : float
        LTS recording interval (one condition per locomotive each) and time step [s].
    friction_coefficient : float or None
        Peak friction of the conditions; None: the route's column, else 0.44. The logs do not
        record it (a replay with adhesion 0.35 or 0.44 tracks the logged speed equally well).
    max_tracking_rms_kmh : float
        A replay whose speed differs from the log by more (RMS) is left out, with a warning.
    block_m : float
        Length of the chainage blocks that split the new points [m].
    new_test_fraction, new_validation_fraction : float
        Shares of the blocks whose points test the models and stop the training early.
    init : str
        ``"served"``: fine-tune from the served weights; ``"scratch"``: a fresh initialisation
        with the served hyperparameters.
    epochs, patience : int
        Epochs at most and early-stopping patience of the candidate.
    learning_rate : float
        The candidate's initial learning rate (fine-tuning: a tenth of a fresh training's).
    new_share : float
        Share of the training rows the new points make up (they are repeated to reach it, so
        that a few hundred points weigh against thousands).
    held_out_tolerance : float
        The candidate's held-out MAE may exceed the served model's by this fraction of it.
    regime_tolerance : float
        ... and its regime agreement fall short by this much.
    rail_grade : str
        Rail grade of the regime agreement and of the calibration.
    chunk_size : int
        Conditions per labelling chunk (what a crash can lose, per worker).
    cv_folds : int
        Folds of the calibration's cross-validation (grouped by site).
    min_inspections : int
        Fewest inspections with a crack depth to fit a calibration.
    seed : int
        Seed of the splits, the training and the bootstrap.
    """

    parts: tuple = PARTS
    budget: int = 240
    record_interval_s: float = 2.0
    time_step_s: float = 0.025
    friction_coefficient: float | None = None
    max_tracking_rms_kmh: float = 5.0
    block_m: float = 2000.0
    new_test_fraction: float = 0.25
    new_validation_fraction: float = 0.15
    init: str = "served"
    epochs: int = 60
    patience: int = 15
    learning_rate: float = 3e-4
    new_share: float = 0.1
    held_out_tolerance: float = 0.02
    regime_tolerance: float = 0.003
    rail_grade: str = "premium"
    chunk_size: int = 20
    cv_folds: int = 5
    min_inspections: int = 20
    seed: int = 0

    def __post_init__(self):
        bad = [p for p in self.parts if p not in PARTS]
        if bad or not self.parts:
            raise InputError(f"parts must be some of {list(PARTS)}, got {list(self.parts)}",
                             field="part")
        if self.init not in ("served", "scratch"):
            raise InputError(f"must be 'served' or 'scratch', got {self.init!r}", field="init")
        for name, lo in (("budget", 1), ("epochs", 1), ("patience", 0), ("chunk_size", 1),
                         ("cv_folds", 2), ("min_inspections", 2)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise InputError(f"must be an integer >= {lo}, got {v!r}", field=name)
        for name, lo, hi in (("record_interval_s", 0.0, 60.0), ("time_step_s", 0.0, 0.1),
                             ("block_m", 0.0, 1e6), ("learning_rate", 0.0, 1.0),
                             ("max_tracking_rms_kmh", 0.0, 100.0)):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and lo < v <= hi):
                raise InputError(f"must be in ({lo:g}, {hi:g}], got {v!r}", field=name)
        for name in ("new_test_fraction", "new_validation_fraction", "new_share",
                     "held_out_tolerance", "regime_tolerance"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and 0.0 <= v < 1.0):
                raise InputError(f"must be in [0, 1), got {v!r}", field=name)
        if self.new_test_fraction <= 0 or self.new_test_fraction + \
                self.new_validation_fraction >= 1:
            raise InputError("new_test_fraction must be > 0 and leave blocks to train on",
                             field="new_test_fraction")
        mu = self.friction_coefficient
        if mu is not None and not (isinstance(mu, int | float) and 0 < mu <= 1):
            raise InputError(f"must be in (0, 1], got {mu!r}", field="friction")

    def describe(self) -> dict:
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v)
                for f in dataclasses.fields(self)}

    def _surrogate_key(self) -> dict:
        """The settings that change what the surrogate part computes (its work key)."""
        skip = {"parts", "cv_folds", "min_inspections"}
        return {k: v for k, v in self.describe().items() if k not in skip}

    def _labels_key(self) -> dict:
        """The settings that change which points are labelled (the work folder's key: a run
        with other training or gate settings reuses the labels)."""
        keep = ("budget", "record_interval_s", "time_step_s", "friction_coefficient",
                "max_tracking_rms_kmh", "chunk_size")
        return {k: getattr(self, k) for k in keep}


def _hash_json(obj) -> str:
    return hashlib.sha256(json.dumps(st.jsonable(obj), sort_keys=True).encode()).hexdigest()


# ============================================================================ replaying logs
def notch_schedule(samples: pd.DataFrame, lead_half_length_m: float):
    """The logged notch as a schedule by the head's chainage, and the first sample used.

    Parameters
    ----------
    samples : pandas.DataFrame
        ``time_s, chainage_m, speed_m_s, notch`` of an operation log (chainage of the logging
        locomotive's centre, the lead; not decreasing).
    lead_half_length_m : float
        Half the lead vehicle's length [m] (head = centre + this).

    Returns
    -------
    (physics.longitudinal.NotchScheduleDriver, int)
        The driver and the index of the first sample the replay starts from.

    Raises
    ------
    InputError
        A log in which the train never moves.

    Notes
    -----
    Sample-and-hold: the notch logged at sample i holds over [s_i, s_(i+1)) of the head's
    chainage (a step: schedule points s_i and s_(i+1) - 1 cm). At a standstill sample the
    notch of the next sample applies (a train at rest moved on only because the driver
    opened the throttle before the next sample). The replay starts at the last standstill
    sample before the train moves (or the first sample), with its logged speed.
    """
    from physics.longitudinal import NotchScheduleDriver

    s = samples["chainage_m"].to_numpy(float) + float(lead_half_length_m)
    v = samples["speed_m_s"].to_numpy(float)
    n = samples["notch"].to_numpy(int).copy()
    moving = np.flatnonzero(np.diff(s) > 0)
    if not moving.size:
        raise InputError("the train does not move in this log (chainage constant)",
                         field="chainage_m")
    first = int(moving[0])
    rest = (v <= 0.05)[:-1]
    n[:-1] = np.where(rest, np.where(n[1:] != 0, n[1:], n[:-1]), n[:-1])
    # one point per distinct chainage (the last notch logged there), from ``first`` on
    keep = np.r_[np.diff(s[first:]) > 0, True]
    idx = np.flatnonzero(keep) + first
    pts, notch = [], []
    for j, i in enumerate(idx):
        if j:
            pts.append(s[i] - 0.01)
            notch.append(int(n[idx[j - 1]]))
        pts.append(s[i])
        notch.append(int(n[i]))
    return NotchScheduleDriver(chainage_m=tuple(pts), notch=tuple(notch)), first


@dataclasses.dataclass(frozen=True)
class RunReplay:
    """A log replayed by the LTS (:func:`reconstruct_run`).

    Attributes
    ----------
    conditions : pandas.DataFrame
        One row per locomotive and record: :data:`physics.conditions.COLUMNS` and
        ``vehicle`` (1-based), ``time_s``, ``chainage_m`` (the vehicle's centre).
    tracking : dict
        ``speed_rms_kmh``, ``speed_max_kmh``, ``speed_mean_kmh`` (LTS - log, at the logged
        chainages the replay passed), ``time_log_s``, ``time_lts_s`` (running time over the
        replayed distance), ``n_samples``, ``start_m``, ``end_m``, ``driver``.
    """

    conditions: pd.DataFrame
    tracking: dict


def reconstruct_run(route, train, samples: pd.DataFrame, *, friction_coefficient=None,
                    record_interval_s: float = 2.0, time_step_s: float = 0.025,
                    source: str = "operation log") -> RunReplay:
    """Every locomotive's operating conditions along a logged run, by the LTS.

    Parameters
    ----------
    route : physics.track.Route
    train : physics.longitudinal.Train
    samples : pandas.DataFrame
        ``time_s, chainage_m, speed_m_s, notch`` (SI; :func:`surrogate.store.
        operation_log_samples_table`): the lead locomotive's event recorder.
    friction_coefficient : float, optional
        Peak friction of the conditions and the LTS adhesion (default: the route's
        ``friction_coefficient`` column, else 0.44).
    record_interval_s, time_step_s : float
        LTS recording interval and time step [s].
    source : str
        Name for messages.

    Returns
    -------
    RunReplay

    Raises
    ------
    InputError
        A log that does not fit on the route with the train behind it, or a replay that does
        not get through (the train stops: logs with stops are not replayed by chainage).

    Notes
    -----
    The LTS runs on the route padded with level tangent track where the train overhangs its
    ends (:func:`surrogate.scan.engine.pad_route`), driven by :func:`notch_schedule`, from the
    first moving sample to the last sample's chainage. FLong = Fc_rear - Fc_front per
    locomotive (the paper's Eq. 3), as in the route scan.
    """
    from physics.constants import DEFAULT_FRICTION_COEFFICIENT
    from physics.longitudinal import Scenario, check_scenario
    from surrogate.scan.engine import _lts_run, pad_route

    lead = train.vehicles[0]
    driver, first = notch_schedule(samples, 0.5 * lead.length_m)
    t = samples["time_s"].to_numpy(float)
    x = samples["chainage_m"].to_numpy(float)
    v = samples["speed_m_s"].to_numpy(float)
    head0 = float(x[first] + 0.5 * lead.length_m)
    head1 = float(x[-1] + 0.5 * lead.length_m)
    if not (route.start_m <= x[first] and x[-1] <= route.end_m):
        raise InputError(f"the log ({x[first]:.0f} to {x[-1]:.0f} m) leaves the route "
                         f"({route.start_m:.0f} to {route.end_m:.0f} m)", file=source,
                         field="chainage_m")
    before = max(0.0, route.start_m - (head0 - train.length_m - 100.0))
    after = max(0.0, head1 + 100.0 - route.end_m)
    lts_route = pad_route(route, before, after)
    mu = friction_coefficient
    adhesion = mu if mu is not None else (
        float(np.median(route.friction_rows)) if route.has_friction
        else DEFAULT_FRICTION_COEFFICIENT)
    duration = float(t[-1] - t[first])
    scen = Scenario(name=f"replay {source}", route=lts_route, train=train, driver=driver,
                    start_chainage_m=head0, end_chainage_m=head1,
                    initial_speed_m_s=float(v[first]), time_step_s=float(time_step_s),
                    record_interval_s=float(record_interval_s),
                    max_time_s=float(max(3.0 * duration, 600.0)),
                    adhesion_coefficient=float(adhesion), source=source)
    try:
        check_scenario(scen)
    except InputError as exc:
        raise InputError(exc.reason, file=source, field=exc.field) from None
    sim, t_rec, x_rec, v_rec, fl_rec, notch_rec = _lts_run(scen, record_interval_s, None, 1.0)
    reached = sim.state.head_chainage_m
    if reached < head1 - 1.0:
        raise InputError(f"the replay by the logged notch did not get through: the LTS train "
                         f"stopped with its head at {reached:.0f} m of {head1:.0f} m (a log "
                         "with a stop cannot be replayed by chainage)", file=source,
                         field="notch")
    # the check: the replay's lead speed against the log, by chainage
    lx = x_rec[:, 0]
    ok = np.r_[True, np.diff(lx) > 0]
    passed = (x >= lx[ok][0]) & (x <= lx[ok][-1])
    passed[:first] = False
    diff_kmh = (np.interp(x[passed], lx[ok], v_rec[ok, 0]) - v[passed]) * 3.6
    t_lts = np.interp(x[passed], lx[ok], t_rec[ok])
    tracking = {"speed_rms_kmh": float(np.sqrt(np.mean(diff_kmh ** 2))),
                "speed_max_kmh": float(np.max(np.abs(diff_kmh))),
                "speed_mean_kmh": float(np.mean(diff_kmh)),
                "time_log_s": float(t[passed][-1] - t[passed][0]),
                "time_lts_s": float(t_lts[-1] - t_lts[0]),
                "n_samples": int(passed.sum()), "start_m": float(x[first]),
                "end_m": float(x[-1]), "adhesion_coefficient": float(adhesion),
                "driver": "logged notch schedule by chainage (sample-and-hold)"}
    frames = []
    for j in train.locomotive_index:
        xj = x_rec[:, j]
        on = (xj >= route.start_m) & (xj <= route.end_m)
        xs = xj[on]
        fric = (np.full(xs.shape, float(mu)) if mu is not None
                else np.asarray(route.friction_coefficient(
                    xs, default=DEFAULT_FRICTION_COEFFICIENT), dtype=float))
        frames.append(pd.DataFrame({
            "speed_m_s": v_rec[on, j].astype(float), "notch": notch_rec[on].astype(int),
            "curvature_1_m": np.asarray(route.curvature_1_m(xs), dtype=float),
            "cant_m": np.asarray(route.cant_m(xs), dtype=float),
            "friction_coefficient": fric, "coupler_force_n": fl_rec[on, j].astype(float),
            "vehicle": int(j) + 1, "time_s": t_rec[on], "chainage_m": xs}))
    return RunReplay(conditions=pd.concat(frames, ignore_index=True), tracking=tracking)


# =============================================================================== selection
def _cells(frame: pd.DataFrame) -> pd.Series:
    """The de-duplicating grid cell of each condition (a hashable key per row)."""
    parts = [np.floor(frame[c].to_numpy(float) / SELECTION_CELL[c]).astype(np.int64)
             for c in COLUMNS]
    return pd.Series(list(zip(*parts, strict=True)), index=frame.index)


def select_conditions(conditions: pd.DataFrame, prediction: pd.DataFrame, *, budget: int,
                      exclude: pd.DataFrame | None = None) -> pd.DataFrame:
    """The conditions to label: out of the served model's domain first, then most uncertain.

    Parameters
    ----------
    conditions : pandas.DataFrame
        Candidate conditions (:data:`physics.conditions.COLUMNS` and any other columns).
    prediction : pandas.DataFrame
        The served model's :meth:`~surrogate.model.TgammaEnsemble.predict` of them.
    budget : int
        How many to pick at most.
    exclude : pandas.DataFrame, optional
        Conditions already labelled (the served model's training set): their grid cells are
        not picked again.

    Returns
    -------
    pandas.DataFrame
        The picked rows of ``conditions`` with ``std_n`` (mean ensemble standard deviation
        over the 12 wheels [N]), ``out_of_domain`` and ``reason``, in the order picked.

    Notes
    -----
    Rows slower than :data:`MIN_SPEED_M_S` are left out. One row per cell of
    :data:`SELECTION_CELL` (the most uncertain of the cell), so that a long run at one
    condition does not fill the budget with near-copies.
    """
    from surrogate.model import STD_COLUMNS

    cand = conditions.copy()
    cand["std_n"] = prediction[list(STD_COLUMNS)].to_numpy(float).mean(axis=1)
    cand["out_of_domain"] = prediction["out_of_domain"].to_numpy(bool)
    cand["reason"] = np.where(cand["out_of_domain"],
                              "out of domain: " + prediction["out_of_domain_feature"].astype(
                                  str).to_numpy(), "uncertain")
    cand = cand.loc[cand["speed_m_s"].to_numpy(float) >= MIN_SPEED_M_S]
    cand["_cell"] = _cells(cand)
    if exclude is not None and len(exclude):
        cand = cand.loc[~cand["_cell"].isin(set(_cells(exclude)))]
    cand = cand.sort_values(["out_of_domain", "std_n"], ascending=[False, False],
                            kind="stable")
    cand = cand.drop_duplicates("_cell", keep="first")
    return cand.head(int(budget)).drop(columns="_cell")


# ============================================================================ training sets
_ROOT = Path(__file__).resolve().parents[1]


def _data_columns():
    from surrogate.doe import ID_COLUMN

    return [ID_COLUMN, *COLUMNS, *TGAMMA_COLUMNS]


def training_set_parts(side: dict) -> list:
    """The folders of a model's training set, from its sidecar.

    A model from ``railtwin retrain`` lists them (``training_set.parts``: the set it
    started from plus each labelled folder); one from ``railtwin train`` names its folder
    (``dataset.path``, relative to the working directory or the repository).

    Raises
    ------
    InputError
        A sidecar that names no training set.
    """
    ts = side.get("training_set")
    if isinstance(ts, dict) and ts.get("parts"):
        return [dict(p) for p in ts["parts"]]
    path = (side.get("dataset") or {}).get("path")
    if not path:
        raise InputError("the served model's sidecar names no training set (dataset.path): "
                         "it cannot be retrained", field="dataset.path")
    p = Path(path)
    if not p.is_dir() and (_ROOT / p).is_dir():
        p = _ROOT / p
    return [{"path": str(p.absolute())}]


def training_set_frame(parts) -> pd.DataFrame:
    """All rows of a training set made of several generated folders, sorted by id.

    Each folder is read and checked by :func:`surrogate.generate.load_training_data`;
    ``attrs``: ``physics_versions`` (per folder), ``n_failed``, ``parts`` (each with its
    ``plan_hash`` and ``n_rows``).

    Raises
    ------
    InputError
        A folder that is not a complete generated set, or a ``condition_id`` in two folders.
    """
    from surrogate.doe import ID_COLUMN

    frames, versions, n_failed, described = [], [], 0, []
    for part in parts:
        path = Path(part["path"])
        f = gen.load_training_data(path)
        _, stored = gen.read_stored_plan(path)
        frames.append(f[_data_columns()])
        versions += list(f.attrs["physics_versions"])
        n_failed += int(f.attrs["n_failed"])
        described.append({"path": str(path.absolute()), "plan_hash": stored["plan_hash"],
                          "n_rows": int(len(f)), "physics_version": stored["physics_version"]})
    data = pd.concat(frames, ignore_index=True)
    dup = data[ID_COLUMN].duplicated()
    if dup.any():
        raise InputError(f"condition_id {int(data[ID_COLUMN][dup].iloc[0])} is in two of the "
                         "training set's folders", file=described[-1]["path"], field=ID_COLUMN)
    data = data.sort_values(ID_COLUMN).reset_index(drop=True)
    data.attrs.update({"physics_versions": versions, "n_failed": n_failed, "parts": described})
    return data


def served_split(side: dict, served: pd.DataFrame) -> dict:
    """The served model's train / validation / test condition ids (its held-out set fixed).

    ``split.test_ids`` of the sidecar is the held-out set; the validation ids are the
    sidecar's ``split.validation_ids`` or, for a model from ``railtwin train``, those of
    :func:`surrogate.train.split_indices` with its seed (checked to give its test ids),
    else a seeded 15 % of the rest.

    Raises
    ------
    InputError
        No test ids recorded, or test ids not in the training set.
    """
    from surrogate.doe import ID_COLUMN
    from surrogate.train import VALIDATION_FRACTION, split_indices

    split = side.get("split") or {}
    test = np.asarray(split.get("test_ids") or [], dtype=np.int64)
    if not test.size:
        raise InputError("the served model's sidecar records no test ids (split.test_ids): "
                         "its held-out set is unknown, so no candidate can be compared with "
                         "it", field="split.test_ids")
    ids = served[ID_COLUMN].to_numpy(np.int64)
    lost = ~np.isin(test, ids)
    if lost.any():
        raise InputError(f"test id {int(test[lost][0])} of the served model is not in its "
                         "training set (the set changed?)", field="split.test_ids")
    val = split.get("validation_ids")
    if val is not None:
        val = np.asarray(val, dtype=np.int64)
    else:
        seed = int(split.get("seed", 0))
        try:
            _, va, te = split_indices(len(served), seed=seed)
            same = np.array_equal(np.sort(ids[te]), np.sort(test))
        except InputError:
            same = False
        if same:
            val = ids[va]
        else:
            rest = ids[~np.isin(ids, test)]
            rng = np.random.default_rng(seed)
            val = np.sort(rng.choice(rest, size=max(1, int(round(VALIDATION_FRACTION
                                                                  * len(ids)))),
                                     replace=False))
    train = ids[~np.isin(ids, test) & ~np.isin(ids, val)]
    return {"train": train, "validation": np.sort(val), "test": np.sort(test)}


def block_split(meta: pd.DataFrame, *, block_m: float, test_fraction: float,
                validation_fraction: float, seed: int) -> dict:
    """New points split into train / validation / test by blocks of chainage.

    Parameters
    ----------
    meta : pandas.DataFrame
        ``condition_id``, ``chainage_m`` of the new points.
    block_m : float
        Block length [m]: points of one block (from any run or locomotive) stay together, so
        the test points are places the candidate did not train on.

    Returns
    -------
    dict
        ``train``, ``validation``, ``test``: condition ids; ``n_blocks``; ``by``
        (``"block"``, or ``"row"`` when there are fewer than 3 blocks).
    """
    from surrogate.doe import ID_COLUMN

    ids = meta[ID_COLUMN].to_numpy(np.int64)
    block = np.floor(meta["chainage_m"].to_numpy(float) / block_m).astype(np.int64)
    rng = np.random.default_rng(seed)
    units = np.unique(block)
    by = "block"
    if len(units) < 3:
        units, block, by = ids.copy(), ids.copy(), "row"
    order = rng.permutation(units)
    n = len(order)
    n_test = min(n - 1, max(1, int(round(test_fraction * n))))
    n_val = min(n - 1 - n_test, int(round(validation_fraction * n)))
    if validation_fraction > 0 and n_val == 0 and n - n_test >= 2:
        n_val = 1
    groups = {"test": order[:n_test], "validation": order[n_test:n_test + n_val],
              "train": order[n_test + n_val:]}
    out = {k: np.sort(ids[np.isin(block, g)]) for k, g in groups.items()}
    out.update({"n_blocks": int(len(np.unique(block))) if by == "block" else 0, "by": by})
    return out


# ================================================================================ the gate
def gate_metrics(model, conditions: pd.DataFrame, y: np.ndarray, rail_grade: str,
                 prediction: pd.DataFrame | None = None) -> dict:
    """What the gate compares, of one model on one set: errors [N] and regime agreement.

    ``n``; ``mae_n`` (mean absolute error over every row and wheel), ``rmse_n``,
    ``worst_mae_n`` (the worst wheel's MAE), ``worst_r2``, ``max_error_n``;
    ``regime_agreement`` (share of (row, wheel) pairs in the physics' RCF damage regime,
    :func:`surrogate.train.regime_agreement`); ``mean_std_n`` and ``out_of_domain_share``
    of the model on them.
    """
    from surrogate.model import STD_COLUMNS
    from surrogate.train import regime_agreement, regression_metrics

    pred = model.predict(conditions) if prediction is None else prediction
    yh = pred[list(TGAMMA_COLUMNS)].to_numpy(float)
    err = yh - y
    out = {"n": int(len(y)), "mae_n": float(np.abs(err).mean()),
           "rmse_n": float(np.sqrt((err ** 2).mean())), "max_error_n": float(np.abs(err).max()),
           "regime_agreement": float(regime_agreement(y, yh, rail_grade)["overall"]),
           "mean_std_n": float(pred[list(STD_COLUMNS)].to_numpy(float).mean()),
           "out_of_domain_share": float(pred["out_of_domain"].mean())}
    if len(y) >= 2:
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a wheel of constant Tγ: no R²
            worst = regression_metrics(y, yh)["worst"]
        out.update({"worst_mae_n": worst["mae_n"], "worst_r2": worst["r2"]})
    return out


def paired_difference(served_pred, candidate_pred, y: np.ndarray, *, seed: int,
                      n_boot: int = 1000) -> dict:
    """Candidate minus served MAE on the same rows [N], with a bootstrap 95 % interval.

    Rows are resampled (each row's mean absolute error over its 12 wheels, paired), so the
    interval is the sampling uncertainty of the difference on a set of this size.
    """
    a = np.abs(served_pred[list(TGAMMA_COLUMNS)].to_numpy(float) - y).mean(axis=1)
    b = np.abs(candidate_pred[list(TGAMMA_COLUMNS)].to_numpy(float) - y).mean(axis=1)
    d = b - a
    rng = np.random.default_rng(seed)
    boots = d[rng.integers(0, len(d), size=(n_boot, len(d)))].mean(axis=1)
    lo, hi = np.quantile(boots, [0.025, 0.975])
    return {"mae_difference_n": float(d.mean()), "ci95_n": [float(lo), float(hi)],
            "n": int(len(d))}


def surrogate_gate(served: dict, candidate: dict, *, held_out_tolerance: float,
                   regime_tolerance: float, new_points_ci95=None) -> tuple[str, str]:
    """The surrogate gate's decision, ``("promote" | "keep", reason)``.

    Parameters
    ----------
    served, candidate : dict
        Each ``{"held_out": gate_metrics, "new_points": gate_metrics}`` on the same sets.
    held_out_tolerance : float
        The candidate's held-out MAE may exceed the served one's by this fraction of it.
    regime_tolerance : float
        ... and its held-out regime agreement fall short by this much.
    new_points_ci95 : (float, float), optional
        Bootstrap 95 % interval of MAE_c - MAE_s on the new points (:func:`paired_difference`);
        when given, "better" also needs its upper end below zero (an improvement beyond the
        sampling noise of a few dozen points).

    Notes
    -----
    Promote iff MAE_c(held) <= (1 + tol) MAE_s(held), agreement_c(held) >= agreement_s(held)
    - tol_regime, and MAE_c(new) < MAE_s(new) (with the interval's upper end < 0).
    """
    hs, hc = served["held_out"], candidate["held_out"]
    ns, nc = served["new_points"], candidate["new_points"]
    limit = (1.0 + held_out_tolerance) * hs["mae_n"]
    checks = [
        (hc["mae_n"] <= limit,
         f"held-out MAE {hc['mae_n']:.3f} N vs {hs['mae_n']:.3f} N (limit {limit:.3f} N, "
         f"+{100 * held_out_tolerance:g} %)"),
        (hc["regime_agreement"] >= hs["regime_agreement"] - regime_tolerance,
         f"held-out regime agreement {hc['regime_agreement']:.4f} vs "
         f"{hs['regime_agreement']:.4f} (tolerance {regime_tolerance:g})"),
        (nc["mae_n"] < ns["mae_n"] and (new_points_ci95 is None or new_points_ci95[1] < 0),
         f"new-point MAE {nc['mae_n']:.3f} N vs {ns['mae_n']:.3f} N (must be lower"
         + ("" if new_points_ci95 is None else
            f"; difference 95 % interval {new_points_ci95[0]:+.3f} to "
            f"{new_points_ci95[1]:+.3f} N, must be below 0") + ")"),
    ]
    ok = all(c for c, _ in checks)
    failed = [t for c, t in checks if not c]
    reason = ("; ".join(t for _, t in checks) if ok
              else "not promoted: " + "; ".join(failed))
    return ("promote" if ok else "keep"), reason


# ================================================================== work folder (resumable)
def _write_frame(frame: pd.DataFrame, path: Path, meta: dict) -> None:
    """Parquet with ``meta`` (JSON) in its schema, written atomically and durably."""
    import io

    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pandas(frame, preserve_index=False)
    table = table.replace_schema_metadata({**(table.schema.metadata or {}),
                                           b"railtwin": json.dumps(st.jsonable(meta)).encode()})
    buf = io.BytesIO()
    pq.write_table(table, buf)
    write_bytes_atomic(path, buf.getvalue())


def _read_frame(path: Path, key: str) -> tuple[pd.DataFrame, dict] | None:
    """A frame written by :func:`_write_frame` for ``key`` (None: absent, damaged or another
    key's: recomputed)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    if not path.is_file():
        return None
    try:
        table = pq.read_table(path)
        meta = json.loads((table.schema.metadata or {}).get(b"railtwin", b"{}"))
    except (OSError, ValueError, pa.ArrowException):
        log.warning("%s is damaged: computing it again", path)
        return None
    if meta.get("key") != key or meta.get("format") != WORK_FORMAT:
        return None
    return table.to_pandas(), meta


def _route_file(store: st.Store, route: str, folder: Path) -> Path:
    """The newest stored version of ``route`` as a file in ``folder`` (named after it)."""
    with store.engine.connect() as conn:
        rv = st.latest_route_versions(conn, [route]).get(route)
    if rv is None:
        raise InputError(f"route {route!r} is not in the store", field="route")
    path = folder / f"route-{rv.version_id}" / f"{route}.csv"
    if not path.is_file():
        make_folder(path.parent)
        write_bytes_atomic(path, st.route_content(store, rv.version_id).encode("utf-8"))
    return path


def _train_file(name: str, train_path) -> Path:
    from physics.params import DATA_DIR

    if train_path is not None:
        return Path(train_path)
    path = DATA_DIR / "trains" / f"{name}.toml"
    if not path.is_file():
        raise InputError(f"no train file for the logged train {name!r} (looked for {path}); "
                         "give one with --train", field="train")
    return path


def _log_inputs(store: st.Store, train_path) -> list:
    """The stored operation logs: what each replay depends on (hashes), in log-id order."""
    logs = st.operation_logs_table(store)
    out = []
    for row in logs.sort_values("log_id").itertuples():
        samples = st.operation_log_samples_table(store, row.log_id)
        with store.engine.connect() as conn:
            rv = st.latest_route_versions(conn, [row.route])[row.route]
        tp = _train_file(row.train, train_path)
        out.append({"log_id": int(row.log_id), "route": row.route, "date": row.date,
                    "train": row.train, "run_key": row.run_key,
                    "samples_hash": gen.frame_hash(samples), "route_hash": rv.content_hash,
                    "train_file": str(tp), "train_hash": st.file_sha256(tp),
                    "n_samples": int(len(samples))})
    return out


def _replays(store, logs, work: Path, settings: RetrainSettings, key: str) -> tuple:
    """Every log replayed (cached per log in the work folder); (conditions, tracking)."""
    from physics.longitudinal import load_train
    from physics.track import load_route

    frames, tracking = [], []
    for info in logs:
        lkey = _hash_json({"key": key, "log": info})
        path = work / "replays" / f"log_{info['log_id']:06d}.parquet"
        got = _read_frame(path, lkey)
        if got is None:
            route = load_route(_route_file(store, info["route"], work))
            train = load_train(info["train_file"])
            samples = st.operation_log_samples_table(store, info["log_id"])
            src = f"operation log {info['log_id']} ({info['route']}, {info['date']}, " \
                  f"{info['run_key']})"
            try:
                rep = reconstruct_run(route, train, samples,
                                      friction_coefficient=settings.friction_coefficient,
                                      record_interval_s=settings.record_interval_s,
                                      time_step_s=settings.time_step_s, source=src)
            except InputError as exc:
                log.warning("%s is left out: %s", src, exc.reason)
                tracking.append({"log_id": info["log_id"], "used": False,
                                 "reason": exc.reason})
                continue
            make_folder(path.parent)
            _write_frame(rep.conditions, path, {"format": WORK_FORMAT, "key": lkey,
                                                "tracking": rep.tracking})
            cond, meta = rep.conditions, {"tracking": rep.tracking}
        else:
            cond, meta = got
        tr = dict(meta["tracking"], log_id=info["log_id"], used=True)
        if tr["speed_rms_kmh"] > settings.max_tracking_rms_kmh:
            tr.update(used=False, reason=f"the replay's speed differs from the log by "
                                         f"{tr['speed_rms_kmh']:.1f} km/h RMS (limit "
                                         f"{settings.max_tracking_rms_kmh:g})")
            log.warning("operation log %s is left out: %s", info["log_id"], tr["reason"])
        else:
            frames.append(cond.assign(log_id=info["log_id"]))
        tracking.append(tr)
    conditions = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
    return conditions, tracking


def _check_physics(side: dict, version: str, physics_fn, served: dict) -> None:
    """Labels must come from the physics the served model was trained on."""
    from surrogate.registry import staleness

    if version != side.get("physics_version"):
        raise InputError(f"the served model {served['version']!r} was trained on physics "
                         f"{side.get('physics_version')!r}, the labels would be computed with "
                         f"{version!r}: a training set cannot mix them; rebuild the set and "
                         "train afresh (railtwin generate, railtwin train)",
                         field="physics_version")
    import physics

    if physics_fn is physics.tgamma:
        reason = staleness(side)
        if reason is not None:
            raise InputError(f"the served model {served['version']!r} is stale ({reason}); "
                             "rebuild the set and train afresh (railtwin generate, railtwin "
                             "train)", field="physics_version")


def _candidate(work: Path, key: str, train_set_hash: str):
    """The candidate a previous attempt of this run saved (None: none, or not this run's)."""
    from surrogate.model import TgammaEnsemble

    base = work / "candidate"
    if not base.with_suffix(".pt").is_file():
        return None
    try:
        model = TgammaEnsemble.load(base)
    except InputError as exc:
        log.warning("the saved candidate is not usable (%s): training it again", exc.reason)
        return None
    meta = model.metadata_.get("retrain", {}) or {}
    if meta.get("key") != key or model.metadata_.get("dataset_hash") != train_set_hash:
        return None
    return model


def retrain_surrogate(store: st.Store, run_id: int, settings: RetrainSettings, *,
                      work_root: Path, models_dir=None, train_path=None, physics=None,
                      n_jobs: int = -1, scheduler=None, on_progress=None) -> dict:
    """Part a: new points from the operation logs, a candidate, the gate, the registry.

    See the module docstring for the steps. The caller holds the lock of ``work_root``.

    Returns
    -------
    dict
        ``status`` (``"done"`` or ``"skipped"`` with ``reason``); ``decision`` and
        ``reason`` of the gate; ``served`` and ``candidate`` (registry versions), their
        ``metrics`` on the held-out set and the new points, ``paired`` differences;
        ``tracking`` per log; ``n_candidates``, ``n_selected``, ``n_labelled`` (computed by
        this process), ``n_label_failures``; ``training_set_hash``; ``work``; ``timings_s``.
    """
    from surrogate.doe import ID_COLUMN
    from surrogate.model import TgammaEnsemble
    from surrogate.registry import load_verified_model

    timings = {}
    t0 = time.perf_counter()

    def progress(frac):
        if on_progress is not None:
            on_progress(frac, 1.0)

    served = st.served_model_entry(store, models_dir=models_dir)
    model = load_verified_model(served["path"], file_hash=served["file_hash"],
                                sidecar_hash=served["sidecar_hash"], version=served["version"])
    side = model.metadata_
    logs = _log_inputs(store, train_path)
    if not logs:
        return {"status": "skipped", "reason": "no operation logs in the store (railtwin "
                                                "ingest runs FILE)", "served": served["version"]}
    physics_fn = _default_physics() if physics is None else physics
    version = gen.physics_version(physics_fn)
    _check_physics(side, version, physics_fn, served)
    logs_hash = _hash_json(logs)
    labels_key = _hash_json({"served": [served["version"], served["file_hash"]],
                             "logs": logs, "settings": settings._labels_key(),
                             "physics": version})
    key = _hash_json({"labels": labels_key, "settings": settings._surrogate_key()})
    done = st.list_retrain_runs(store)
    done = done[(done["work_key"] == key) & (done["status"] == "done")]
    base_retrain = side.get("retrain") or {}
    if len(done) or (base_retrain.get("logs_hash") == logs_hash
                     and base_retrain.get("settings") == settings._surrogate_key()):
        why = (f"run {int(done['id'].iloc[-1])}" if len(done) else
               f"the served model {served['version']!r} was trained on them")
        return {"status": "skipped", "served": served["version"],
                "reason": f"the operation logs in the store and the served model are those "
                          f"of an earlier retraining ({why}): nothing new to learn"}
    work = work_root / f"run-{labels_key[:16]}"
    make_folder(work)
    with store.begin() as conn:
        st.update_retrain_run(conn, run_id, work_key=key, served_model_id=served["id"])

    # 1. the conditions seen in operation
    conditions, tracking = _replays(store, logs, work, settings, labels_key)
    timings["replay_s"] = time.perf_counter() - t0
    progress(0.15)
    if conditions.empty:
        return {"status": "skipped", "reason": "no operation log could be replayed",
                "tracking": tracking, "served": served["version"]}

    # 2. selection (cached: the labels' plan must not change when a rerun resumes)
    t1 = time.perf_counter()
    served_parts = training_set_parts(side)
    served_set = training_set_frame(served_parts)
    if gen.frame_hash(served_set[_data_columns()]) != side.get("dataset_hash"):
        raise InputError("the served model's training set is not the one it was trained on "
                         "(its dataset hash differs): a folder of it was changed",
                         file=served_parts[0]["path"], field="dataset_hash")
    sel_path = work / "selected.parquet"
    got = _read_frame(sel_path, labels_key)
    if got is None:
        pred = model.predict(conditions[list(COLUMNS)])
        selected = select_conditions(conditions, pred, budget=settings.budget,
                                     exclude=served_set[list(COLUMNS)])
        first_id = int(served_set[ID_COLUMN].max()) + 1
        selected.insert(0, ID_COLUMN, np.arange(first_id, first_id + len(selected)))
        n_candidates = int(len(conditions))
        _write_frame(selected.reset_index(drop=True), sel_path,
                     {"format": WORK_FORMAT, "key": labels_key, "n_candidates": n_candidates,
                      "n_out_of_domain": int(pred["out_of_domain"].sum())})
        n_ood = int(pred["out_of_domain"].sum())
    else:
        selected, meta = got
        n_candidates, n_ood = int(meta["n_candidates"]), int(meta["n_out_of_domain"])
    timings["selection_s"] = time.perf_counter() - t1
    progress(0.2)
    if selected.empty:
        return {"status": "skipped", "reason": "no replayed condition left to label (all "
                                                "slow or already in the training set)",
                "tracking": tracking, "served": served["version"]}

    # 3. labels from the physics (a resumable generated folder)
    t1 = time.perf_counter()
    labels_dir = work / "labels"

    def label_progress(done_, total):
        progress(0.2 + 0.5 * done_ / max(total, 1))

    report = gen.generate(plan=selected[[ID_COLUMN, *COLUMNS]], out_dir=labels_dir,
                          chunk_size=settings.chunk_size, n_jobs=n_jobs, scheduler=scheduler,
                          physics=physics_fn, on_progress=label_progress)
    timings["labels_s"] = time.perf_counter() - t1
    parts = [*served_parts, {"path": str(labels_dir.absolute())}]
    full = training_set_frame(parts)
    train_set_hash = gen.frame_hash(full[_data_columns()])
    new = full.loc[full[ID_COLUMN] >= int(selected[ID_COLUMN].min())]
    new_meta = selected.set_index(ID_COLUMN).loc[new[ID_COLUMN].to_numpy()].reset_index()
    if len(new) < 3:
        return {"status": "skipped", "reason": f"only {len(new)} new point(s) could be "
                                                "labelled (the physics failed on the rest)",
                "tracking": tracking, "served": served["version"]}

    # 4. splits and the candidate
    old_split = served_split(side, served_set)
    new_split = block_split(new_meta, block_m=settings.block_m,
                            test_fraction=settings.new_test_fraction,
                            validation_fraction=settings.new_validation_fraction,
                            seed=settings.seed)
    by_id = full.set_index(ID_COLUMN)

    def rows(ids):
        f = by_id.loc[np.asarray(ids, dtype=np.int64)]
        return f[list(COLUMNS)], f[list(TGAMMA_COLUMNS)]

    n_old_train, n_new_train = len(old_split["train"]), len(new_split["train"])
    repeat = 1
    if n_new_train and settings.new_share > 0:
        repeat = max(1, int(math.ceil(settings.new_share / (1.0 - settings.new_share)
                                      * n_old_train / n_new_train)))
    train_ids = np.concatenate([old_split["train"], np.tile(new_split["train"], repeat)])
    val_ids = np.concatenate([old_split["validation"], new_split["validation"]])
    t1 = time.perf_counter()
    candidate = _candidate(work, key, train_set_hash)
    reused = candidate is not None
    if candidate is None:
        hp = dict(side.get("hyperparameters") or model.get_params())
        hp.update(hidden=tuple(hp["hidden"]), max_epochs=settings.epochs,
                  patience=settings.patience, learning_rate=settings.learning_rate,
                  random_state=settings.seed)
        candidate = TgammaEnsemble(**hp)

        def fit_progress(epoch, total):
            progress(0.7 + 0.25 * epoch / max(total, 1))

        tc, ty = rows(train_ids)
        candidate.fit(tc, ty, validation=rows(val_ids), on_progress=fit_progress,
                      init_from=model if settings.init == "served" else None)
    timings["training_s"] = time.perf_counter() - t1

    # 5. the gate: both models on the same held-out set and new test points
    t1 = time.perf_counter()
    sets = {"held_out": old_split["test"], "new_points": new_split["test"]}
    metrics, preds = {"served": {}, "candidate": {}}, {}
    for name, ids in sets.items():
        c, y = rows(ids)
        yv = y.to_numpy(float)
        for who, m in (("served", model), ("candidate", candidate)):
            preds[who, name] = m.predict(c)
            metrics[who][name] = gate_metrics(m, c, yv, settings.rail_grade,
                                              prediction=preds[who, name])
    paired = {name: paired_difference(preds["served", name], preds["candidate", name],
                                      rows(ids)[1].to_numpy(float), seed=settings.seed)
              for name, ids in sets.items()}
    decision, reason = surrogate_gate(metrics["served"], metrics["candidate"],
                                      held_out_tolerance=settings.held_out_tolerance,
                                      regime_tolerance=settings.regime_tolerance,
                                      new_points_ci95=paired["new_points"]["ci95_n"])
    timings["evaluation_s"] = time.perf_counter() - t1
    if not reused:
        _save_candidate(candidate, work, served=served, side=side, key=key,
                        logs_hash=logs_hash, settings=settings, version=version, full=full,
                        train_set_hash=train_set_hash, parts=full.attrs["parts"],
                        old_split=old_split, new_split=new_split, val_ids=val_ids,
                        repeat=repeat, metrics=metrics, paired=paired,
                        training_time_s=timings["training_s"])

    # 6. the registry: the candidate recorded, promoted or kept, in one transaction
    gate_record = {"held_out_tolerance": settings.held_out_tolerance,
                   "regime_tolerance": settings.regime_tolerance, "paired": paired}
    with store.begin() as conn:
        row = st.add_model_version(
            conn, work / "candidate", models_dir=models_dir,
            version=f"tgamma_ensemble-retrain-{_weights_hash(work / 'candidate')[:12]}",
            serve=decision == "promote", reason=f"railtwin retrain run {run_id}: {reason}",
            expect_served_id=served["id"])
        st.add_gate_decision(conn, run_id, gate="surrogate", decision=decision,
                             candidate_metrics={**metrics["candidate"], "version":
                                                row["version"], **gate_record},
                             served_metrics={**metrics["served"], "version":
                                             served["version"]}, reason=reason)
        st.update_retrain_run(conn, run_id, candidate_model_id=row["id"],
                              training_set_hash=train_set_hash)
    timings["total_s"] = time.perf_counter() - t0
    progress(1.0)
    return {"status": "done", "decision": decision, "reason": reason,
            "served": served["version"], "candidate": row["version"],
            "candidate_status": row["status"], "metrics": metrics, "paired": paired,
            "tracking": tracking, "n_candidates": n_candidates, "n_out_of_domain": n_ood,
            "n_selected": int(len(selected)), "n_labelled": int(report["n_computed"]),
            "n_label_failures": int(report["n_failed"]), "n_new_points": int(len(new)),
            "new_split": {k: int(len(new_split[k])) for k in ("train", "validation", "test")},
            "new_split_by": new_split["by"], "oversampling": repeat,
            "candidate_reused": reused, "training_set_hash": train_set_hash,
            "work": str(work), "timings_s": timings}


def _weights_hash(base: Path) -> str:
    from surrogate.registry import read_sidecar

    return str(read_sidecar(base)["weights_sha256"])


def _save_candidate(candidate, work: Path, *, served, side, key, logs_hash, settings,
                    version, full, train_set_hash, parts, old_split, new_split, val_ids,
                    repeat, metrics, paired, training_time_s) -> None:
    """Save the candidate in the work folder, its sidecar describing the new training set."""
    from surrogate.train import regime_agreement, regression_metrics

    test_ids = np.concatenate([old_split["test"], new_split["test"]])
    by_id = full.set_index(_data_columns()[0])
    c = by_id.loc[test_ids]
    y = c[list(TGAMMA_COLUMNS)].to_numpy(float)
    yh = candidate.predict(c[list(COLUMNS)])[list(TGAMMA_COLUMNS)].to_numpy(float)
    meta = {
        "physics_version": version,
        "physics_fingerprint": gen.physics_fingerprint_of(version),
        "physics_version_of_training_data": sorted({p["physics_version"] or "" for p in parts}),
        "git_commit": gen.git_commit(),
        "dataset_hash": train_set_hash,
        "dataset": {"path": None, "n_rows": int(len(full)),
                    "n_failed": int(full.attrs["n_failed"])},
        "training_set": {"parts": parts},
        "split": {"seed": int(settings.seed), "n_train": int(len(old_split["train"])
                                                             + len(new_split["train"])),
                  "n_validation": int(len(val_ids)), "n_test": int(len(test_ids)),
                  "test_ids": test_ids.astype(int).tolist(),
                  "validation_ids": np.sort(val_ids).astype(int).tolist(),
                  "new_test_ids": new_split["test"].astype(int).tolist()},
        "metrics": {"network": regression_metrics(y, yh),
                    "regime_agreement": regime_agreement(y, yh, settings.rail_grade),
                    "gate": {"served": metrics["served"], "candidate": metrics["candidate"],
                             "paired": paired}},
        "retrain": {"key": key, "logs_hash": logs_hash, "base_model": served["version"],
                    "base_file_hash": served["file_hash"], "init": settings.init,
                    "settings": settings._surrogate_key(), "oversampling": int(repeat),
                    "n_new_points": int(len(new_split["train"]) + len(new_split["validation"])
                                        + len(new_split["test"]))},
        "training_time_s": float(training_time_s),
        "created_utc": st.utcnow().isoformat(timespec="seconds") + "+00:00",
    }
    candidate.save(work / "candidate", metadata=meta)


# ======================================================================= damage calibration
def _grade_scans(store: st.Store, rail_grade: str) -> pd.DataFrame:
    scans = st.list_scans(store)
    if scans.empty:
        return scans
    grade = [(s or {}).get("rail_grade") for s in scans["settings"]]
    return scans.loc[[g == rail_grade for g in grade]]


def inspection_damage(store: st.Store, rail_grade: str) -> tuple[pd.DataFrame, list]:
    """The predicted accumulated damage at each inspection's date and place.

    For each route with inspections and stored scans of ``rail_grade``: the damage state as
    of each inspection date (:func:`surrogate.store.damage_state`, the newest scan of the
    grade of each train in the traffic, the newest of the route for MGT without a train), at
    the segment and rail of each inspection.

    Returns
    -------
    (pandas.DataFrame, list)
        One row per inspection: ``route, date, chainage_m, rail, method, severity,
        crack_depth_mm`` (NaN without one), ``damage`` [-], ``site`` (route and chainage:
        both rails of a site share their traffic and grinding), ``scan_ids``; and notes on
        routes or inspections left out (no scan of the grade, outside the scanned stretch).
    """
    grade_scans = _grade_scans(store, rail_grade)
    rows, notes = [], []
    for route in sorted(set(st.list_routes(store)["name"])):
        insp = st.records(store, "inspections", route)
        if insp.empty:
            continue
        mine = grade_scans.loc[grade_scans["route"] == route]
        if mine.empty:
            notes.append(f"route {route}: {len(insp)} inspections left out (no stored scan of "
                         f"{rail_grade} rail: run railtwin scan --db)")
            continue
        by_train = {t: int(g["scan_id"].iloc[-1]) for t, g in mine.groupby("train")}
        trf = st.records(store, "traffic", route)
        missing = sorted(set(trf["train"]) - set(by_train) - {st.ANY_TRAIN})
        if missing:
            notes.append(f"route {route}: inspections left out (traffic of train(s) "
                         f"{missing} has no stored scan of {rail_grade} rail)")
            continue
        ref = int(mine["scan_id"].iloc[-1])
        for day, group in insp.groupby("date", sort=True):
            state = st.damage_state(store, route, day, scans_by_train=by_train,
                                    reference_scan=ref)
            for rail, g in group.groupby("rail"):
                part = state.loc[state["rail"] == rail].sort_values("start_m")
                a, b = part["start_m"].to_numpy(float), part["end_m"].to_numpy(float)
                c = g["chainage_m"].to_numpy(float)
                k = np.clip(np.searchsorted(a, c, side="right") - 1, 0, max(len(a) - 1, 0))
                inside = (len(a) > 0) & (c >= a[k]) & (c < b[k]) if len(a) else \
                    np.zeros(len(c), bool)
                if (~inside).any():
                    notes.append(f"route {route}: {int((~inside).sum())} inspection(s) of "
                                 f"{day} outside the scanned stretch")
                d = part["damage"].to_numpy(float)[k]
                for rec, dmg, ok in zip(g.to_dict("records"), d, inside, strict=True):
                    if not ok:
                        continue
                    depth = rec["crack_depth_m"]
                    rows.append({"route": route, "date": day, "chainage_m": rec["chainage_m"],
                                 "rail": rail, "method": rec["method"],
                                 "severity": rec["severity"],
                                 "crack_depth_mm": (np.nan if depth is None
                                                    or (isinstance(depth, float)
                                                        and math.isnan(depth))
                                                    else 1e3 * float(depth)),
                                 "damage": float(dmg),
                                 "site": f"{route}@{rec['chainage_m']:.1f}",
                                 "scan_ids": sorted(set(by_train.values()) | {ref})})
    cols = ["route", "date", "chainage_m", "rail", "method", "severity", "crack_depth_mm",
            "damage", "site", "scan_ids"]
    return pd.DataFrame(rows, columns=cols), notes


def fit_isotonic(damage, depth_mm) -> dict:
    """Isotonic regression of crack depth [mm] on Miner damage [-]: its knots.

    Returns
    -------
    dict
        ``damage`` and ``depth_mm``: the fit's thresholds (sklearn
        ``IsotonicRegression(increasing=True, y_min=0, out_of_bounds="clip")``); the
        calibration is linear between them, constant beyond
        (:meth:`surrogate.scan.calibration.DamageCalibration.depth`).

    References
    ----------
    Barlow R.E. et al., 1972, Statistical inference under order restrictions, Wiley (the
    pool-adjacent-violators algorithm, as scikit-learn implements it).
    """
    from sklearn.isotonic import IsotonicRegression

    fit = IsotonicRegression(increasing=True, y_min=0.0, out_of_bounds="clip").fit(
        np.asarray(damage, dtype=float), np.asarray(depth_mm, dtype=float))
    return {"damage": fit.X_thresholds_.astype(float).tolist(),
            "depth_mm": fit.y_thresholds_.astype(float).tolist()}


def _knots_depth(knots: dict, damage) -> np.ndarray:
    return np.interp(np.asarray(damage, dtype=float), knots["damage"], knots["depth_mm"])


def class_metrics(severity_true, depth_pred_mm, depth_true_mm) -> dict:
    """How predicted depths class inspections: ``class_mae`` (mean absolute difference of
    the Table 1 class index, none 0 ... severe 4), ``exact_share`` (same class), ``n``; and
    ``depth_mae_mm`` over the inspections with a measured depth (``n_depth``)."""
    from surrogate.scan.calibration import severity_index, severity_of_depth

    obs = severity_index(severity_true)
    pred = severity_index(severity_of_depth(depth_pred_mm))
    has = np.isfinite(np.asarray(depth_true_mm, dtype=float))
    dp, dt = np.asarray(depth_pred_mm, float), np.asarray(depth_true_mm, float)
    return {"n": int(len(obs)), "class_mae": float(np.abs(pred - obs).mean()),
            "exact_share": float((pred == obs).mean()), "n_depth": int(has.sum()),
            "depth_mae_mm": float(np.abs(dp[has] - dt[has]).mean()) if has.any() else None}


def cross_validate_calibration(data: pd.DataFrame, *, rail_grade: str, folds: int,
                               seed: int) -> dict:
    """Out-of-fold calibrated depths against no calibration, by site (GroupKFold).

    Returns
    -------
    dict
        ``calibrated`` and ``uncalibrated`` (:func:`class_metrics` on the held-out
        inspections; uncalibrated: the damage model's own depth, 2 mm x Miner damage,
        :func:`physics.damage.crack_depth_mm`), ``folds``, ``oof_depth_mm`` (array).

    Notes
    -----
    Each fold fits :func:`fit_isotonic` on the inspections with a measured depth of the
    other folds' sites and predicts every inspection of its own sites (those with a severity
    only too). Sites, not inspections, are held out: the inspections of one place over time
    (and both of its rails) are not independent.
    """
    from sklearn.model_selection import GroupKFold

    from physics.damage import crack_depth_mm

    groups = data["site"].to_numpy()
    k = int(min(folds, len(np.unique(groups))))
    oof = np.full(len(data), np.nan)
    has = np.isfinite(data["crack_depth_mm"].to_numpy(float))
    dmg = data["damage"].to_numpy(float)
    depth = data["crack_depth_mm"].to_numpy(float)
    for tr, te in GroupKFold(n_splits=k).split(dmg, groups=groups):
        fit = tr[has[tr]]
        if len(fit) < 2:
            oof[te] = 0.0 if not len(fit) else depth[fit].mean()
            continue
        oof[te] = _knots_depth(fit_isotonic(dmg[fit], depth[fit]), dmg[te])
    base = np.asarray(crack_depth_mm(dmg, rail_grade), dtype=float)
    return {"calibrated": class_metrics(data["severity"], oof, depth),
            "uncalibrated": class_metrics(data["severity"], base, depth),
            "difference": _class_error_difference(data, oof, base, seed=seed),
            "folds": k, "oof_depth_mm": oof}


def _class_error_difference(data, calibrated_mm, base_mm, *, seed: int,
                            n_boot: int = 1000) -> dict:
    """Calibrated minus uncalibrated class MAE with a bootstrap 95 % interval over sites
    (for the record: the gate compares the two means)."""
    from surrogate.scan.calibration import severity_index, severity_of_depth

    obs = severity_index(data["severity"])
    d = (np.abs(severity_index(severity_of_depth(calibrated_mm)) - obs)
         - np.abs(severity_index(severity_of_depth(base_mm)) - obs)).astype(float)
    sites = data["site"].to_numpy()
    uniq, inv = np.unique(sites, return_inverse=True)
    per_site = np.bincount(inv, weights=d)
    n_site = np.bincount(inv)
    rng = np.random.default_rng(seed)
    pick = rng.integers(0, len(uniq), size=(n_boot, len(uniq)))
    boots = per_site[pick].sum(axis=1) / n_site[pick].sum(axis=1)
    lo, hi = np.quantile(boots, [0.025, 0.975])
    return {"class_mae_difference": float(d.mean()), "ci95": [float(lo), float(hi)],
            "n_sites": int(len(uniq))}


def calibration_uncertainty(data: pd.DataFrame, oof_depth_mm: np.ndarray, *, seed: int,
                            n_boot: int = 200) -> dict:
    """The calibration's uncertainty: held-out residual quantiles per class and a bootstrap
    band of the fitted curve.

    Returns
    -------
    dict
        ``residual_by_class``: per Table 1 class of the out-of-fold calibrated depth, the
        5 %, 50 % and 95 % quantiles of (inspected - calibrated depth) [mm] over the
        inspections with a depth (a class with fewer than 8 uses all of them); ``band``: the
        5 % and 95 % of the isotonic fit over ``n_boot`` resamples of the sites, at
        ``damage`` points (the fit's uncertainty from the finite number of sites).
    """
    from physics.damage import SEVERITY_LEVELS
    from surrogate.scan.calibration import severity_of_depth

    has = np.isfinite(data["crack_depth_mm"].to_numpy(float))
    res = data["crack_depth_mm"].to_numpy(float)[has] - oof_depth_mm[has]
    cls_ = severity_of_depth(oof_depth_mm[has])
    pooled = np.quantile(res, [0.05, 0.5, 0.95]) if len(res) else np.zeros(3)
    out = {"class": [], "q05_mm": [], "q50_mm": [], "q95_mm": [], "n": []}
    for name in SEVERITY_LEVELS:
        r = res[cls_ == name]
        q = np.quantile(r, [0.05, 0.5, 0.95]) if len(r) >= 8 else pooled
        out["class"].append(name)
        out["q05_mm"].append(float(q[0]))
        out["q50_mm"].append(float(q[1]))
        out["q95_mm"].append(float(q[2]))
        out["n"].append(int(len(r)))
    dmg = data["damage"].to_numpy(float)[has]
    depth = data["crack_depth_mm"].to_numpy(float)[has]
    sites = data["site"].to_numpy()[has]
    grid = np.unique(np.quantile(dmg, np.linspace(0, 1, 21))) if len(dmg) else np.zeros(1)
    rng = np.random.default_rng(seed)
    uniq = np.unique(sites)
    curves = []
    for _ in range(n_boot):
        pick = rng.choice(uniq, size=len(uniq), replace=True)
        idx = np.concatenate([np.flatnonzero(sites == s) for s in pick])
        if len(np.unique(dmg[idx])) < 2:
            continue
        curves.append(_knots_depth(fit_isotonic(dmg[idx], depth[idx]), grid))
    band = (np.quantile(np.array(curves), [0.05, 0.95], axis=0) if curves
            else np.zeros((2, len(grid))))
    return {"residual_by_class": out, "pooled_q05_q50_q95_mm": [float(v) for v in pooled],
            "band": {"damage": grid.tolist(), "depth_p05_mm": band[0].tolist(),
                     "depth_p95_mm": band[1].tolist(), "n_boot": len(curves)}}


def retrain_calibration(store: st.Store, run_id: int, settings: RetrainSettings) -> dict:
    """Part b: fit, cross-validate and gate a damage calibration of ``settings.rail_grade``.

    Returns
    -------
    dict
        ``status`` (``"done"``, ``"skipped"`` with ``reason``), ``decision``, ``reason``,
        ``version``, ``calibration_id``, ``cv`` (calibrated and uncalibrated held-out
        metrics), ``n_inspections``, ``n_depth``, ``notes``.
    """
    from surrogate.scan.calibration import severity_of_depth

    grade = settings.rail_grade
    data, notes = inspection_damage(store, grade)
    n_depth = int(np.isfinite(data["crack_depth_mm"].to_numpy(float)).sum()) if len(data) \
        else 0
    if n_depth < settings.min_inspections:
        return {"status": "skipped", "notes": notes,
                "reason": f"{n_depth} inspections with a crack depth and a predicted damage "
                          f"of {grade} rail (at least {settings.min_inspections} needed)"}
    inputs = data.drop(columns=["scan_ids"]).assign(date=data["date"].astype(str))
    inputs_hash = _hash_json({"grade": grade, "folds": settings.cv_folds,
                              "seed": settings.seed, "scans": data["scan_ids"].iloc[0],
                              "rows": inputs.to_dict("records")})
    known = st.list_calibrations(store)
    same = known[(known["inspections_hash"] == inputs_hash) & (known["rail_grade"] == grade)]
    if len(same):
        row = same.iloc[-1]
        return {"status": "skipped", "notes": notes, "version": row["version"],
                "reason": f"calibration {row['version']!r} ({row['status']}) was fitted on "
                          "these inspections and predictions already"}
    cv = cross_validate_calibration(data, rail_grade=grade, folds=settings.cv_folds,
                                    seed=settings.seed)
    oof = cv.pop("oof_depth_mm")
    has = np.isfinite(data["crack_depth_mm"].to_numpy(float))
    knots = fit_isotonic(data["damage"].to_numpy(float)[has],
                         data["crack_depth_mm"].to_numpy(float)[has])
    unc = calibration_uncertainty(data, oof, seed=settings.seed)
    cal, base = cv["calibrated"], cv["uncalibrated"]
    diff = cv["difference"]
    # better: a lower held-out class MAE, by more than the sampling noise over the sites
    promote = cal["class_mae"] < base["class_mae"] and diff["ci95"][1] < 0
    verdict = (f"held-out class MAE {cal['class_mae']:.3f} calibrated vs "
               f"{base['class_mae']:.3f} without calibration (difference "
               f"{diff['class_mae_difference']:+.3f}, 95 % interval over sites "
               f"{diff['ci95'][0]:+.3f} to {diff['ci95'][1]:+.3f}, must be below 0; exact class "
               f"{100 * cal['exact_share']:.0f} % vs {100 * base['exact_share']:.0f} %; "
               f"{cv['folds']}-fold by site, {cal['n']} inspections)")
    reason = verdict if promote else "not kept: " + verdict
    version = f"{grade}-isotonic-{inputs_hash[:12]}"
    served_cal = st.served_calibration(store, grade)
    fitted_classes = severity_of_depth(_knots_depth(knots, data["damage"]))
    parameters = {"knots": knots, "input": "predicted Miner damage at the inspection "
                                           "(damage_state)",
                  "output": "crack depth [mm]", "scans": data["scan_ids"].iloc[0],
                  "routes": sorted(set(data["route"])), "n_fit": int(has.sum()),
                  "fitted_class_counts": {s: int((fitted_classes == s).sum())
                                          for s in pd.unique(fitted_classes)}}
    cv_metrics = {**cv, "metric": "mean absolute error in Table 1 classes (none 0 ... "
                                  "severe 4) of held-out inspections",
                  "group": "site (route and chainage)", "baseline": "no calibration: "
                  "2 mm x Miner damage (physics.damage.crack_depth_mm)"}
    with store.begin() as conn:
        cid = st.add_calibration(conn, version=version, rail_grade=grade,
                                 method=CALIBRATION_METHOD,
                                 parameters=parameters, uncertainty=unc, cv_metrics=cv_metrics,
                                 inspections_hash=inputs_hash, retrain_run_id=run_id,
                                 serve=promote, reason=reason)
        st.add_gate_decision(conn, run_id, gate="calibration",
                             decision="promote" if promote else "keep",
                             candidate_metrics={**cal, "version": version},
                             served_metrics={"no_calibration": base,
                                             "served_calibration": (served_cal or {}).get(
                                                 "version")}, reason=reason)
    return {"status": "done", "decision": "promote" if promote else "keep", "reason": reason,
            "version": version, "calibration_id": cid, "cv": cv, "n_inspections": int(len(data)),
            "n_depth": n_depth, "notes": notes, "uncertainty": unc}


# ============================================================================= the whole job
def _part_line(name: str, part: dict) -> str:
    if part.get("status") != "done":
        return f"{name}: skipped ({part.get('reason')})"
    return f"{name}: {part['decision']} ({part['reason']})"


def retrain(store: st.Store, *, settings: RetrainSettings | None = None, work_dir=None,
            models_dir=None, train_path=None, physics=None, n_jobs: int = -1, scheduler=None,
            on_progress=None) -> dict:
    """``railtwin retrain``: the damage calibration, then the surrogate, each gated.

    Parameters
    ----------
    store : surrogate.store.Store
        The open store (operation logs, inspections, scans, the registry).
    settings : RetrainSettings, optional
    work_dir : path, optional
        Folder of the runs' work (:func:`default_work_dir`); one sub-folder per set of
        inputs, kept (its ``labels`` folder is part of the training set of a candidate).
    models_dir : path, optional
        Folder of the registry's model files (:func:`surrogate.store.default_models_dir`).
    train_path : path, optional
        Train file of every log (default ``data/trains/<the log's train>.toml``).
    physics : callable, optional
        Labelling physics (default ``physics.tgamma``; tests give a stand-in).
    n_jobs, scheduler
        Labelling workers (:func:`surrogate.generate.generate`): local processes, or a Dask
        scheduler address or client.
    on_progress : callable(done, total), optional

    Returns
    -------
    dict
        ``run_id``, ``parts`` (:func:`retrain_calibration`, :func:`retrain_surrogate`
        reports), ``message``, ``wall_time_s``.

    Raises
    ------
    InputError
        Bad settings or inputs (the run is recorded as failed with the message), or another
        ``railtwin retrain`` using the same work folder.

    Notes
    -----
    ``kill -9`` at any moment leaves the store and the served model as they were or with a
    whole decision recorded; the run stays ``running`` until a rerun (which resumes from the
    work folder) marks it interrupted.
    """
    settings = RetrainSettings() if settings is None else settings
    work_root = Path(default_work_dir() if work_dir is None else work_dir).absolute()
    make_folder(work_root)
    t0 = time.perf_counter()
    with locked(work_root, what="retraining work folder"):
        run_id = st.start_retrain_run(store, settings={
            "settings": settings.describe(), "work_dir": str(work_root),
            "models_dir": str(Path(models_dir or st.default_models_dir()).absolute()),
            "train": None if train_path is None else str(train_path),
            "scheduler": None if scheduler is None else str(scheduler),
            "pid": os.getpid(), "host": socket.gethostname()})
        parts = {}
        try:
            if "calibration" in settings.parts:
                parts["calibration"] = retrain_calibration(store, run_id, settings)
            if "surrogate" in settings.parts:
                parts["surrogate"] = retrain_surrogate(
                    store, run_id, settings, work_root=work_root, models_dir=models_dir,
                    train_path=train_path, physics=physics, n_jobs=n_jobs,
                    scheduler=scheduler, on_progress=on_progress)
        except InputError as exc:
            st.finish_retrain_run(store, run_id, status="failed", message=str(exc))
            raise
        except Exception as exc:
            st.finish_retrain_run(store, run_id, status="failed",
                                  message=f"{type(exc).__name__}: {exc}"[:2000])
            raise
        message = "; ".join(_part_line(k, v) for k, v in parts.items())
        st.finish_retrain_run(store, run_id, status="done", message=message)
    return {"run_id": run_id, "parts": parts, "message": message,
            "wall_time_s": time.perf_counter() - t0}
