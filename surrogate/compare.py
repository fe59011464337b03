"""Compare two route scans of the same route: side by side and as a difference.

The what-if planners ask for (decision-support layer): the same route scanned dry and wet,
on premium and normal rail, with another train or another speed limit. :func:`compare_scans`
is a pure function of two :class:`~surrogate.scan.ScanResult`; :func:`read_scan_dir` reads a
scan's output folder back into one, and :func:`compare_to_dir` writes a comparison
(``railtwin compare A B --out DIR`` and the app's Route scan page call these).

Why a comparison of two scan folders rather than a ``scan --compare`` option: a scan is the
costly part (the LTS of the whole train) and its folder already holds every number the
comparison needs, so any two scans, including ones run last month or by someone else, compare
without running again, and the scans stay ordinary scan outputs.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pandas as pd

from physics.constants import DEFAULT_FRICTION_COEFFICIENT
from physics.damage import SEVERITY_LEVELS
from physics.errors import InputError
from surrogate.scan import PLAN_COLUMNS, RAILS, SCAN_FORMAT, ScanResult
from surrogate.scan.report import _jsonable

#: Format tag of ``comparison.json``.
COMPARE_FORMAT = "railtwin-compare/1"
#: Values compared per segment and rail: column -> (label with unit, higher is worse?).
COMPARED = {
    "rcf_per_100mgt": ("RCF index per 100 MGT [-]", True),
    "mgt_to_heavy": ("MGT to heavy RCF [MGT]", False),
    "tgamma_n": ("mean Tγ per wheel pass [N]", None),
    "damage_per_pass": ("Miner damage per train pass [-]", True),
    "mean_speed_kmh": ("mean speed [km/h]", None),
}
#: Columns of :attr:`Comparison.segments` besides the per-value ``_a``, ``_b``, ``_diff``.
KEY_COLUMNS = ("start_m", "end_m", "rail", "high_low", "curvature_1_m", "severity_a",
               "severity_b", "severity_change")
#: The settings that tell two scenarios apart, in the order shown.
SCENARIO_FIELDS = ("train", "rail_grade", "friction_coefficient", "direction", "driver",
                   "wagon_fraction", "traffic_mgt_per_year", "as_of", "model", "route")


@dataclasses.dataclass(frozen=True)
class Comparison:
    """What :func:`compare_scans` returns.

    Attributes
    ----------
    labels : tuple of str
        The names of the two scenarios (A, B).
    segments : pandas.DataFrame
        One row per segment and rail (the grid both scans share): :data:`KEY_COLUMNS` and,
        for each value of :data:`COMPARED`, ``<value>_a``, ``<value>_b`` and ``<value>_diff``
        (B − A; for ``mgt_to_heavy``: +inf where only A reaches heavy, −inf where only B
        does, NaN where neither does). ``severity_change`` is an integer, the Table 1 classes
        B is above (+) or below (−) A.
    rails : pandas.DataFrame
        One row per rail and scenario side by side: segments per severity class, peak RCF
        per 100 MGT and where, least MGT to heavy, grinding sites and their length [km],
        segments worse and better in B.
    differences : list of dict
        What differs between the two scenarios' settings: ``{"setting", "a", "b"}``.
    plans : dict
        ``{"a": DataFrame, "b": DataFrame}``: the two grinding plans.
    """

    labels: tuple
    segments: pd.DataFrame
    rails: pd.DataFrame
    differences: list
    plans: dict

    def summary(self) -> dict:
        """JSON-ready: labels, differences and the per-rail table."""
        return {"format": COMPARE_FORMAT, "labels": list(self.labels),
                "differences": self.differences,
                "rails": _jsonable(self.rails.to_dict("records")),
                "segments": int(len(self.segments) // 2),
                "segments_worse": int((self.segments["severity_change"] > 0).sum()),
                "segments_better": int((self.segments["severity_change"] < 0).sum())}


def _severity_code(col) -> np.ndarray:
    order = {s: i for i, s in enumerate(SEVERITY_LEVELS)}
    return np.array([order.get(str(s), -1) for s in col], dtype=int)


def _mgt_difference(a, b) -> np.ndarray:
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    fa, fb = np.isfinite(a), np.isfinite(b)
    out = np.full(a.shape, np.nan)
    both = fa & fb
    out[both] = b[both] - a[both]
    out[fa & ~fb] = np.inf
    out[~fa & fb] = -np.inf
    return out


def _scenario(summary: dict) -> dict:
    s = summary.get("settings", {}) or {}
    model = summary.get("model") or {}
    route = summary.get("route", {}) or {}
    mu = s.get("friction_coefficient")
    if mu is None:
        mu = ("the route's column" if route.get("has_friction_column")
              else DEFAULT_FRICTION_COEFFICIENT)
    return {"train": (summary.get("train") or {}).get("name"),
            "rail_grade": s.get("rail_grade"),
            "friction_coefficient": mu,
            "direction": s.get("direction"), "driver": s.get("driver"),
            "wagon_fraction": s.get("wagon_fraction"),
            "traffic_mgt_per_year": s.get("traffic_mgt_per_year"),
            "as_of": summary.get("as_of"),
            "model": model.get("dataset_hash") or model.get("created_utc"),
            "route": Path(str(route.get("file") or route.get("name") or "")).name or None}


def scenario_differences(a: dict, b: dict) -> list:
    """The settings in which two scan summaries differ: ``[{"setting", "a", "b"}]``."""
    sa, sb = _scenario(a), _scenario(b)
    return [{"setting": k, "a": sa[k], "b": sb[k]} for k in SCENARIO_FIELDS if sa[k] != sb[k]]


def compare_scans(a: ScanResult, b: ScanResult, labels=("A", "B")) -> Comparison:
    """Side-by-side and difference table of two scans of the same route (B − A).

    Parameters
    ----------
    a, b : ScanResult
        Scans on the same segment grid (the same route and stretch and segment length;
        any train, rail grade, friction, speed limits or driver).
    labels : tuple of two str
        Names of the scenarios, e.g. ``("dry", "wet")``.

    Returns
    -------
    Comparison

    Raises
    ------
    InputError
        Two labels not given as two different names; scans on different segment grids
        (naming the first segment that differs).
    """
    labels = tuple(str(x).strip() for x in labels)
    if len(labels) != 2 or not all(labels) or labels[0] == labels[1]:
        raise InputError(f"need two different, non-empty labels, got {labels!r}",
                         field="labels")
    key = ["rail", "start_m"]
    sa = a.segments.assign(rail=a.segments["rail"].astype(str)).sort_values(key)
    sb = b.segments.assign(rail=b.segments["rail"].astype(str)).sort_values(key)
    ga = sa[["rail", "start_m", "end_m"]].reset_index(drop=True)
    gb = sb[["rail", "start_m", "end_m"]].reset_index(drop=True)
    if len(ga) != len(gb) or not (ga["rail"].equals(gb["rail"])
                                  and np.allclose(ga["start_m"], gb["start_m"], atol=1e-6)
                                  and np.allclose(ga["end_m"], gb["end_m"], atol=1e-6)):
        n = min(len(ga), len(gb))
        diff = np.flatnonzero((ga["rail"][:n] != gb["rail"][:n]).to_numpy()
                              | ~np.isclose(ga["start_m"][:n], gb["start_m"][:n], atol=1e-6)
                              | ~np.isclose(ga["end_m"][:n], gb["end_m"][:n], atol=1e-6))
        where = (f"first at the {ga['rail'][diff[0]]} rail, {ga['start_m'][diff[0]]:.0f} m"
                 if diff.size else f"{len(ga)} against {len(gb)} rows")
        raise InputError("the two scans are not on the same segments (the same route, "
                         f"stretch and segment length are needed): {where}", field="scans")
    sa, sb = sa.reset_index(drop=True), sb.reset_index(drop=True)
    out = pd.DataFrame({"start_m": sa["start_m"], "end_m": sa["end_m"], "rail": sa["rail"],
                        "high_low": sa["high_low"].astype(str),
                        "curvature_1_m": sa["curvature_1_m"],
                        "severity_a": sa["severity"].astype(str),
                        "severity_b": sb["severity"].astype(str)})
    out["severity_change"] = _severity_code(sb["severity"]) - _severity_code(sa["severity"])
    for col in COMPARED:
        va, vb = sa[col].to_numpy(float), sb[col].to_numpy(float)
        out[f"{col}_a"] = va
        out[f"{col}_b"] = vb
        out[f"{col}_diff"] = _mgt_difference(va, vb) if col.startswith("mgt_") else vb - va
    out = out.sort_values(["start_m", "rail"], kind="stable").reset_index(drop=True)
    rails = _rail_table(out, a, b, labels)
    return Comparison(labels=labels, segments=out, rails=rails,
                      differences=scenario_differences(a.summary, b.summary),
                      plans={"a": a.grinding_plan, "b": b.grinding_plan})


def _rail_table(seg: pd.DataFrame, a: ScanResult, b: ScanResult, labels) -> pd.DataFrame:
    rows = []
    for rail in RAILS:
        f = seg[seg["rail"] == rail]
        if f.empty:
            continue
        for tag, res, label in (("a", a, labels[0]), ("b", b, labels[1])):
            plan = res.grinding_plan
            plan = plan[plan["rail"].astype(str) == rail]
            rate = f[f"rcf_per_100mgt_{tag}"]
            i = int(rate.to_numpy().argmax())
            heavy = f[f"mgt_to_heavy_{tag}"]
            row = {"rail": rail, "scenario": label}
            sev = f[f"severity_{tag}"]
            for s in SEVERITY_LEVELS:
                row[f"segments_{s}"] = int((sev == s).sum())
            row.update({
                "peak_rcf_per_100mgt": float(rate.iloc[i]),
                "peak_start_m": float(f["start_m"].iloc[i]),
                "min_mgt_to_heavy": float(heavy.min()),
                "grinding_sites": int(len(plan)),
                "grinding_km": float(plan["length_m"].sum()) / 1e3 if len(plan) else 0.0,
                "segments_worse": (int((f["severity_change"] > 0).sum()) if tag == "b"
                                   else None),
                "segments_better": (int((f["severity_change"] < 0).sum()) if tag == "b"
                                    else None)})
            rows.append(row)
    return pd.DataFrame(rows)


# ------------------------------------------------------------------------------ file edges
def read_scan_dir(path) -> ScanResult:
    """Read a scan's output folder (``railtwin scan --out DIR``) back into a ScanResult.

    Reads ``summary.json``, ``segments.parquet`` (the exact values and kinds) and
    ``grinding_plan.csv``.

    Raises
    ------
    InputError
        Not a folder, not a single route's scan output (a network folder names its route
        folders), or a missing or unreadable file.
    """
    p = Path(path)
    js = p / "summary.json"
    if not p.is_dir():
        raise InputError("not a folder", file=p, field="scan")
    if not js.is_file():
        raise InputError("no summary.json: not a scan output folder (railtwin scan --out)",
                         file=p, field="scan")
    try:
        summary = json.loads(js.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"cannot be read: {exc}", file=js) from None
    if not isinstance(summary, dict) or summary.get("format") != SCAN_FORMAT:
        raise InputError(f"not a {SCAN_FORMAT} scan summary", file=js, field="format")
    if summary.get("kind") == "network":
        folders = [r.get("folder") for r in summary.get("routes", [])]
        raise InputError(f"a scan of several routes: compare one route's folder ({folders})",
                         file=p, field="scan")
    try:
        seg = pd.read_parquet(p / "segments.parquet")
        plan = pd.read_csv(p / "grinding_plan.csv", keep_default_na=False,
                           na_values={c: [""] for c in PLAN_COLUMNS
                                      if c not in ("rail", "high_low", "reason",
                                                   "peak_severity")})
    except FileNotFoundError as exc:
        raise InputError("missing file of a scan output", file=exc.filename) from None
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot be read: {' '.join(str(exc).split())[:200]}",
                         file=p) from None
    missing = [c for c in ("start_m", "end_m", "rail", "severity", *COMPARED)
               if c not in seg.columns]
    if missing:
        raise InputError(f"segments.parquet lacks {missing}", file=p / "segments.parquet",
                         field=missing[0])
    plan["due_date"] = pd.to_datetime(plan["due_date"], errors="coerce")
    for c in ("high_low", "reason"):
        if c in plan:
            plan[c] = plan[c].fillna("").astype(str)
    return ScanResult(segments=seg, grinding_plan=plan, summary=summary)


def _is_comparison(path: Path) -> bool:
    js = path / "comparison.json"
    try:
        return js.is_file() and json.loads(js.read_text()).get("format") == COMPARE_FORMAT
    except (OSError, ValueError):
        return False


def compare_to_dir(dir_a, dir_b, out_dir, labels=("A", "B")) -> Comparison:
    """Compare two scan folders and write ``comparison.csv`` and ``comparison.json``.

    ``out_dir`` is written atomically (:func:`surrogate.scan.report.atomic_output_dir`: a
    temporary folder renamed at the end; an existing folder is replaced only if it is empty
    or a previous comparison).
    """
    import os

    from surrogate.scan.report import atomic_output_dir

    cmp_ = compare_scans(read_scan_dir(dir_a), read_scan_dir(dir_b), labels=labels)
    with atomic_output_dir(out_dir, replaceable=_is_comparison,
                           what="a comparison") as tmp:
        cmp_.segments.to_csv(tmp / "comparison.csv", index=False, float_format="%.6g")
        summary = cmp_.summary()
        summary["scans"] = {"a": str(dir_a), "b": str(dir_b)}
        with (tmp / "comparison.json").open("w") as fh:
            json.dump(summary, fh, indent=2)
            fh.flush()
            os.fsync(fh.fileno())
    return cmp_


__all__ = ["COMPARED", "KEY_COLUMNS", "Comparison", "compare_scans", "scenario_differences",
           "read_scan_dir", "compare_to_dir"]
