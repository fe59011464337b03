"""Model versions: what is under ``models/``, what each was trained on, whether it is stale.

A model is a ``NAME.pt`` + ``NAME.json`` pair (:mod:`surrogate.model`). Its sidecar records
the physics version string and the behavioural fingerprint of the physics it was trained on
(``physics_fingerprint``: Tγ on fixed probe conditions, :mod:`physics.version`) and the
dataset hash. A model is *stale* when the physics it replaces has changed since: another
declared physics version, or fingerprint values outside the tolerance of
:func:`physics.version.compare_fingerprints` (a last-digit difference between machines is
not a change). A sidecar without a fingerprint falls back to comparing the version string
(:func:`surrogate.generate.physics_version`). Each vehicle's model is compared with its own
vehicle's physics (the sidecar's ``vehicle``; none recorded: the locomotive).
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import pandas as pd

from physics.errors import InputError
from surrogate.doe import LOCOMOTIVE
from surrogate.generate import physics_version
from surrogate.model import DEFAULT_MODEL, model_base

log = logging.getLogger(__name__)

MODELS_DIR = DEFAULT_MODEL.parent


def read_sidecar(path) -> dict:
    """The JSON sidecar of the model at ``path`` (base path, ``.pt`` or ``.json``)."""
    js = model_base(path).with_suffix(".json")
    if not js.is_file():
        raise InputError("model sidecar not found", file=js)
    try:
        return json.loads(js.read_text())
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON: {exc}", file=js) from None


def staleness(side: dict) -> str | None:
    """Why the model of sidecar ``side`` no longer matches the physics (None: current).

    Parameters
    ----------
    side : dict
        A model sidecar (:func:`read_sidecar`).

    Returns
    -------
    str or None
        One line: the fingerprint difference (:func:`physics.version.compare_fingerprints`),
        or, without a recorded fingerprint, that the version string differs.
    """
    from physics.version import compare_fingerprints

    record = side.get("physics_fingerprint")
    if isinstance(record, dict):
        return compare_fingerprints(record)
    current = physics_version(vehicle=sidecar_vehicle_name(side))
    if side.get("physics_version") == current:
        return None
    return (f"no physics fingerprint recorded and the physics version "
            f"{side.get('physics_version')!r} is not the current {current!r}")


def sidecar_vehicle_name(side: dict) -> str:
    """The vehicle a sidecar's model stands for (none recorded: the locomotive)."""
    record = side.get("vehicle")
    name = record.get("name") if isinstance(record, dict) else None
    return name if isinstance(name, str) and name else LOCOMOTIVE


def is_stale(path=None) -> bool:
    """True when the model (default: the shipped one) was trained on another physics.

    Logs a warning with the reason (:func:`staleness`).
    """
    path = DEFAULT_MODEL if path is None else path
    reason = staleness(read_sidecar(path))
    if reason is not None:
        log.warning("model %s is stale: %s", model_base(path), reason)
    return reason is not None


def list_models(folder=None) -> pd.DataFrame:
    """One row per model in ``folder`` (default ``models/``), newest first.

    Columns: ``name``, ``path``, ``vehicle``, ``created_utc``, ``physics_version``,
    ``physics_fingerprint`` (digest, or None), ``stale``, ``stale_reason``,
    ``dataset_hash``, ``n_rows``, ``n_members``, ``worst_r2``, ``worst_mae_n``,
    ``regime_agreement``.
    """
    folder = MODELS_DIR if folder is None else Path(folder)
    rows = []
    for js in sorted(folder.glob("*.json")):
        if not js.with_suffix(".pt").is_file():
            continue
        side = read_sidecar(js)
        metrics = side.get("metrics", {})
        worst = metrics.get("network", {}).get("worst", {})
        record = side.get("physics_fingerprint")
        reason = staleness(side)
        rows.append({
            "name": js.stem, "path": str(js.with_suffix("")),
            "vehicle": sidecar_vehicle_name(side), "created_utc": side.get("created_utc"),
            "physics_version": side.get("physics_version"),
            "physics_fingerprint": record.get("digest") if isinstance(record, dict) else None,
            "stale": reason is not None, "stale_reason": reason,
            "dataset_hash": side.get("dataset_hash"),
            "n_rows": side.get("dataset", {}).get("n_rows"),
            "n_members": side.get("hyperparameters", {}).get("n_members"),
            "worst_r2": worst.get("r2"), "worst_mae_n": worst.get("mae_n"),
            "regime_agreement": metrics.get("regime_agreement", {}).get("overall"),
        })
    frame = pd.DataFrame(rows, columns=["name", "path", "vehicle", "created_utc",
                                        "physics_version",
                                        "physics_fingerprint", "stale", "stale_reason",
                                        "dataset_hash", "n_rows", "n_members", "worst_r2",
                                        "worst_mae_n", "regime_agreement"])
    return frame.sort_values("created_utc", ascending=False, na_position="last",
                             ignore_index=True)
