r"""A damage calibration applied to a scan: the inspected crack depth the predicted damage means.

``railtwin retrain`` fits, per rail grade, a monotone (isotonic) map from the predicted
accumulated Miner damage at an inspection's date and place to the crack depth the inspection
found, with the spread of held-out inspections around it (:mod:`surrogate.retrain`), and keeps
it in the store (``damage_calibrations``) when it predicts held-out inspections better than no
calibration. :func:`apply_calibration` adds to a scan's segments, from their
``initial_damage`` (the damage state as of the scan's date), the calibrated depth, its 5-95 %
range and its Table 1 class, and names the calibration in the summary.

The map is the fitted isotonic regression itself: linear interpolation between its knots,
constant beyond the first and last (scikit-learn's ``IsotonicRegression(out_of_bounds="clip")``
predicts the same).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd

from physics.damage import SEVERITY_LEVELS
from physics.errors import InputError

#: Columns :func:`apply_calibration` adds, with their meaning.
CALIBRATED_COLUMNS = {
    "calibrated_crack_depth_mm": "crack depth [mm] the damage state means by the damage "
                                 "calibration (isotonic fit of inspected depth on predicted "
                                 "Miner damage)",
    "calibrated_crack_depth_p05_mm": "5 % bound of the inspected depth around it [mm] (held-out "
                                     "inspections' residuals)",
    "calibrated_crack_depth_p95_mm": "95 % bound [mm]",
    "calibrated_severity": "Table 1 class of the calibrated depth (none 0 mm, light < 0.5, "
                           "medium <= 1, heavy <= 3, severe > 3 mm)",
}


def severity_of_depth(depth_mm) -> np.ndarray:
    """Table 1 class of crack depths [mm], as inspections are classed (vectorised).

    ``none`` at 0 (or below), light < 0.5 mm, medium <= 1 mm, heavy <= 3 mm, severe beyond
    (:data:`surrogate.ingest.DEPTH_CLASSES_MM`, what ``railtwin ingest`` applies); NaN gives
    None.
    """
    from surrogate.ingest import DEPTH_CLASSES_MM

    d = np.asarray(depth_mm, dtype=float)
    out = np.full(d.shape, "severe", dtype=object)
    done = d <= 0
    out[done] = "none"
    for name, bound, inclusive in DEPTH_CLASSES_MM:
        hit = ~done & ((d <= bound) if inclusive else (d < bound))
        out[hit] = name
        done |= hit
    out[np.isnan(d)] = None
    return out


def severity_index(severity) -> np.ndarray:
    """Ordinal index of Table 1 classes (none 0 ... severe 4) [-]."""
    order = {s: i for i, s in enumerate(SEVERITY_LEVELS)}
    return np.array([order[s] for s in np.asarray(severity, dtype=object)], dtype=int)


@dataclasses.dataclass(frozen=True)
class DamageCalibration:
    """A stored damage calibration (what :func:`apply_calibration` needs).

    Attributes
    ----------
    version, rail_grade, method : str
    damage : tuple of float
        Knots: predicted Miner damage [-], increasing.
    depth_mm : tuple of float
        Knots: calibrated crack depth [mm], not decreasing.
    residual_bins : tuple of str
        Table 1 classes of the calibrated depth with their own residual quantiles.
    residual_q05_mm, residual_q95_mm : tuple of float
        5 % and 95 % quantiles of (inspected - calibrated depth) per class [mm].
    id : int or None
        ``damage_calibrations.id``.
    """

    version: str
    rail_grade: str
    method: str
    damage: tuple
    depth_mm: tuple
    residual_bins: tuple
    residual_q05_mm: tuple
    residual_q95_mm: tuple
    id: int | None = None

    def __post_init__(self):
        x, y = np.asarray(self.damage, float), np.asarray(self.depth_mm, float)
        if x.ndim != 1 or x.shape != y.shape or not len(x) or not np.all(np.isfinite(x)) \
                or not np.all(np.isfinite(y)) or np.any(np.diff(x) < 0) \
                or np.any(np.diff(y) < -1e-12):
            raise InputError("damage calibration knots must be finite, of equal length, "
                             "increasing in damage and not decreasing in depth",
                             field="parameters.knots")
        if not (len(self.residual_bins) == len(self.residual_q05_mm)
                == len(self.residual_q95_mm)):
            raise InputError("residual quantiles do not match their bins",
                             field="uncertainty.residual_by_class")

    @classmethod
    def from_record(cls, row: dict) -> DamageCalibration:
        """From a ``damage_calibrations`` row (:func:`surrogate.store.served_calibration`)."""
        try:
            knots = row["parameters"]["knots"]
            res = row["uncertainty"]["residual_by_class"]
            return cls(version=str(row["version"]), rail_grade=str(row["rail_grade"]),
                       method=str(row["method"]), damage=tuple(knots["damage"]),
                       depth_mm=tuple(knots["depth_mm"]), residual_bins=tuple(res["class"]),
                       residual_q05_mm=tuple(res["q05_mm"]),
                       residual_q95_mm=tuple(res["q95_mm"]), id=row.get("id"))
        except (KeyError, TypeError) as exc:
            raise InputError(f"damage calibration {row.get('version')!r} lacks {exc}",
                             field="damage_calibrations") from None

    def depth(self, damage) -> np.ndarray:
        """Calibrated crack depth [mm] of Miner damage sums (clipped to the knots' range)."""
        return np.interp(np.asarray(damage, dtype=float), self.damage, self.depth_mm)

    def interval(self, damage) -> tuple[np.ndarray, np.ndarray]:
        """5 % and 95 % bounds of the inspected depth [mm] (>= 0)."""
        d = self.depth(damage)
        cls_ = severity_of_depth(d)
        lo, hi = np.zeros_like(d), np.zeros_like(d)
        for name, q05, q95 in zip(self.residual_bins, self.residual_q05_mm,
                                  self.residual_q95_mm, strict=True):
            hit = cls_ == name
            lo[hit], hi[hit] = d[hit] + q05, d[hit] + q95
        return np.clip(lo, 0.0, None), np.clip(hi, 0.0, None)

    def describe(self) -> dict:
        return {"id": self.id, "version": self.version, "rail_grade": self.rail_grade,
                "method": self.method, "applied_to": "initial_damage (the damage state as of "
                                                     "the scan's date)",
                "columns": CALIBRATED_COLUMNS}


def apply_calibration(result, calibration: DamageCalibration):
    """A scan result with the calibrated columns (:data:`CALIBRATED_COLUMNS`) of its
    ``initial_damage``, the summary naming the calibration (``summary["calibration"]``).

    Raises
    ------
    InputError
        A calibration of another rail grade than the scan's.
    """
    from surrogate.scan.engine import ScanResult

    summary = dict(result.summary)
    grade = (summary.get("accounting") or {}).get("rail_grade")
    if grade is not None and grade != calibration.rail_grade:
        raise InputError(f"the damage calibration {calibration.version!r} is of "
                         f"{calibration.rail_grade} rail, the scan of {grade}",
                         field="rail_grade")
    seg = result.segments.copy()
    d0 = pd.to_numeric(seg["initial_damage"], errors="coerce").to_numpy(float)
    depth = calibration.depth(d0)
    lo, hi = calibration.interval(d0)
    seg["calibrated_crack_depth_mm"] = depth
    seg["calibrated_crack_depth_p05_mm"] = lo
    seg["calibrated_crack_depth_p95_mm"] = hi
    seg["calibrated_severity"] = pd.Categorical(severity_of_depth(depth),
                                                categories=list(SEVERITY_LEVELS))
    summary["calibration"] = dict(calibration.describe(), severity_counts={
        rail: {s: int(((seg["rail"].astype(str) == rail)
                       & (seg["calibrated_severity"] == s)).sum()) for s in SEVERITY_LEVELS}
        for rail in ("left", "right")})
    if isinstance(summary.get("columns"), dict):
        summary["columns"] = {**summary["columns"], **CALIBRATED_COLUMNS}
    return ScanResult(segments=seg, grinding_plan=result.grinding_plan, summary=summary)
