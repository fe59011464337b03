"""What the store and ``models/`` hold about models, training sets, retraining and calibration.

Read-only views for the app's "Models and data" page (decision-support layer): the served
model and the registry's versions with their metrics, the model files under ``models/`` and
whether they are stale, the training-set versions they and the retraining runs name, the last
retraining runs with their gate decisions, and the damage calibration in use. Every function
returns a DataFrame (empty, with its columns, where nothing exists yet) or a dict.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import sqlalchemy as sa

from surrogate import store as st

#: Columns of :func:`retrain_runs`, :func:`gate_decisions`, :func:`calibrations`.
RUN_COLUMNS = ("id", "started_utc", "finished_utc", "status", "served_model", "candidate_model",
               "training_set_hash", "message")
GATE_COLUMNS = ("id", "retrain_run_id", "gate", "decision", "reason", "decided_utc",
                "candidate_metrics", "served_metrics")
CALIBRATION_COLUMNS = ("id", "version", "rail_grade", "method", "status", "created_utc",
                       "promoted_utc", "reason", "parameters", "uncertainty", "cv_metrics",
                       "retrain_run_id")
TRAINING_SET_COLUMNS = ("dataset_hash", "used_by", "path", "n_rows", "physics_version")


def flatten_metrics(metrics, prefix: str = "", *, max_depth: int = 3) -> dict:
    """Scalar leaves of a nested metrics dict as ``{"a.b.c": value}`` (lists left out)."""
    out = {}
    if not isinstance(metrics, dict) or max_depth < 0:
        return out
    for k, v in metrics.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten_metrics(v, f"{name}.", max_depth=max_depth - 1))
        elif isinstance(v, bool | int | float | str) or v is None:
            out[name] = v
    return out


def headline_metrics(metrics) -> dict:
    """The few numbers that compare models: worst R², worst MAE [N], regime agreement.

    Reads a model sidecar's ``metrics`` (``network.worst.r2`` ...) or flat keys
    (``worst_r2``, ``worst_mae_n``, ``regime_agreement``) as a registry row may hold them.
    """
    flat = flatten_metrics(metrics or {})

    def pick(*names):
        for n in names:
            v = flat.get(n)
            if isinstance(v, int | float) and not isinstance(v, bool):
                return float(v)
        return math.nan

    return {"worst_r2": pick("network.worst.r2", "worst_r2", "r2"),
            "worst_mae_n": pick("network.worst.mae_n", "worst_mae_n", "mae_n"),
            "regime_agreement": pick("regime_agreement.overall", "regime_agreement")}


def _read(store: st.Store, table: sa.Table, columns, order, limit=None) -> pd.DataFrame:
    q = sa.select(*[table.c[c] for c in columns]).order_by(order)
    if limit is not None:
        q = q.limit(int(limit))
    with store.engine.connect() as conn:
        rows = [tuple(r) for r in conn.execute(q)]
    return pd.DataFrame.from_records(rows, columns=list(columns))


def registry(store: st.Store) -> pd.DataFrame:
    """The registry's model versions, newest first, with :func:`headline_metrics` columns."""
    reg = st.list_models(store)
    head = pd.DataFrame([headline_metrics(m) for m in reg["metrics"]],
                        columns=["worst_r2", "worst_mae_n", "regime_agreement"],
                        index=reg.index)
    return pd.concat([reg, head], axis=1).iloc[::-1].reset_index(drop=True)


def model_files(folder=None) -> pd.DataFrame:
    """The model files under ``models/`` (:func:`surrogate.registry.list_models`)."""
    from surrogate.registry import list_models

    return list_models(folder)


def model_detail(path=None) -> dict:
    """A model file's sidecar parts a reader needs: per-output metrics, the training domain
    (bounds of the domain features), dataset, hyperparameters, versions."""
    from surrogate.model import DEFAULT_MODEL
    from surrogate.registry import read_sidecar

    side = read_sidecar(DEFAULT_MODEL if path is None else path)
    metrics = side.get("metrics", {}) or {}
    net = metrics.get("network", {}) or {}
    per_output = pd.DataFrame([{"output": k, **v} for k, v in net.items()
                               if isinstance(v, dict) and k != "worst"])
    bounds = pd.DataFrame([{"feature": k, "low": v[0], "high": v[1]}
                           for k, v in (side.get("bounds") or {}).items()])
    return {"per_output": per_output, "bounds": bounds,
            "regime_agreement": metrics.get("regime_agreement", {}),
            "uncertainty": metrics.get("uncertainty", {}),
            "dataset": side.get("dataset", {}), "dataset_hash": side.get("dataset_hash"),
            "physics_version": side.get("physics_version"),
            "created_utc": side.get("created_utc"), "git_commit": side.get("git_commit"),
            "hyperparameters": side.get("hyperparameters", {}),
            "training_time_s": side.get("training_time_s")}


def training_sets(store: st.Store | None = None, *, models_folder=None) -> pd.DataFrame:
    """The training-set versions named by the model files, the registry and retraining runs.

    Returns
    -------
    pandas.DataFrame
        :data:`TRAINING_SET_COLUMNS`, one row per dataset hash (``used_by`` lists the model
        files, registry versions and retraining runs that name it); the training folder a
        model names (its ``manifest.json``; a relative path is from the repository root)
        gives the physics version, the model's sidecar ``n_rows``.
    """
    from physics.params import DATA_DIR

    rows = {}

    def add(digest, who, path=None, n_rows=None, physics=None):
        if not digest:
            return
        r = rows.setdefault(digest, {"dataset_hash": digest, "used_by": [], "path": path,
                                     "n_rows": n_rows, "physics_version": physics})
        r["used_by"].append(who)
        for k, v in (("path", path), ("n_rows", n_rows), ("physics_version", physics)):
            if r[k] is None and v is not None:
                r[k] = v

    def manifest_version(path):
        """The physics version in the manifest of a model's training folder (a relative path
        from the repository root, as sidecars record it), or None."""
        if not path:
            return None
        folder = Path(path)
        if not folder.is_absolute():
            folder = DATA_DIR.parent / folder
        try:
            return json.loads((folder / "manifest.json").read_text()).get("physics_version")
        except (OSError, ValueError, AttributeError):
            return None

    for f in model_files(models_folder).itertuples():
        ds = model_detail(Path(f.path))["dataset"] or {}
        add(f.dataset_hash, f"model file {f.name}", ds.get("path"), ds.get("n_rows"),
            manifest_version(ds.get("path")))
    if store is not None:
        for r in st.list_models(store).itertuples():
            add(r.training_set_hash, f"registry {r.version}")
        for r in retrain_runs(store).itertuples():
            add(r.training_set_hash, f"retrain run {r.id}")
    out = pd.DataFrame(list(rows.values()), columns=list(TRAINING_SET_COLUMNS))
    out["used_by"] = [", ".join(u) for u in out["used_by"]]
    return out


def retrain_runs(store: st.Store, limit: int | None = 20) -> pd.DataFrame:
    """The last retraining runs, newest first (:data:`RUN_COLUMNS`; models by version)."""
    t, m = st.retrain_runs, st.models
    cand = m.alias("candidate")
    srv = m.alias("served")
    q = (sa.select(t.c.id, t.c.started_utc, t.c.finished_utc, t.c.status,
                   srv.c.version.label("served_model"), cand.c.version.label("candidate_model"),
                   t.c.training_set_hash, t.c.message)
         .outerjoin(srv, srv.c.id == t.c.served_model_id)
         .outerjoin(cand, cand.c.id == t.c.candidate_model_id)
         .order_by(t.c.id.desc()))
    if limit is not None:
        q = q.limit(int(limit))
    with store.engine.connect() as conn:
        rows = [tuple(r) for r in conn.execute(q)]
    return pd.DataFrame.from_records(rows, columns=list(RUN_COLUMNS))


def gate_decisions(store: st.Store, run_ids=None) -> pd.DataFrame:
    """Gate decisions (:data:`GATE_COLUMNS`), newest first, optionally of some runs."""
    g = st.gate_decisions
    q = sa.select(*[g.c[c] for c in GATE_COLUMNS]).order_by(g.c.id.desc())
    if run_ids is not None:
        q = q.where(g.c.retrain_run_id.in_([int(i) for i in run_ids]))
    with store.engine.connect() as conn:
        rows = [tuple(r) for r in conn.execute(q)]
    return pd.DataFrame.from_records(rows, columns=list(GATE_COLUMNS))


def calibrations(store: st.Store) -> pd.DataFrame:
    """The damage calibrations, newest first (:data:`CALIBRATION_COLUMNS`)."""
    c = st.damage_calibrations
    return _read(store, c, CALIBRATION_COLUMNS, c.c.id.desc())


def calibration_in_use(store: st.Store) -> pd.DataFrame:
    """The served calibration per rail grade (none: the scan's damage is uncalibrated)."""
    cal = calibrations(store)
    return cal[cal["status"] == "served"].reset_index(drop=True)


def store_fingerprint(store: st.Store) -> tuple:
    """Largest ids of the tables a page shows: changes whenever anything is stored (a cache
    key for views of the store)."""
    tables = (st.ingests, st.scans, st.route_versions, st.models, st.retrain_runs,
              st.gate_decisions, st.damage_calibrations)
    with store.engine.connect() as conn:
        ids = [conn.execute(sa.select(sa.func.max(t.c.id))).scalar() for t in tables]
        served = conn.execute(sa.select(st.models.c.id).where(
            st.models.c.status == "served")).scalar()
    return tuple(int(i) if i is not None else 0 for i in ids) + (int(served or 0),)


def as_text(value) -> str:
    """A metrics or parameters value for a table cell (JSON, compact)."""
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return ""
    if isinstance(value, dict | list):
        return json.dumps(st.jsonable(value), separators=(", ", ": "))[:400]
    return str(value)


__all__ = ["RUN_COLUMNS", "GATE_COLUMNS", "CALIBRATION_COLUMNS", "TRAINING_SET_COLUMNS",
           "flatten_metrics", "headline_metrics", "registry", "model_files", "model_detail",
           "training_sets", "retrain_runs", "gate_decisions", "calibrations",
           "calibration_in_use", "store_fingerprint", "as_text"]
