"""The route scan on the store: start from today's damage state, save the run, plan grinding.

The paper's digital twin is "updated by setting RCF as zero" after grinding (section 7): the
store holds the traffic and the grinding records (:mod:`surrogate.ingest`) and the scans'
damage rates, and :func:`surrogate.store.damage_state` turns them into the Miner damage on
each rail segment since its last grinding. This module (decision-support layer) connects that
state with the route scan; ``railtwin scan --db`` and the app's Maintenance page call it:

- :func:`apply_damage_state` re-does a scan's accounting from a damage state (MGT and dates
  to light, medium and heavy counted from it; the grinding plan from it), without running
  the scan again: the damage per pass does not depend on the state.
- :func:`scan_with_store` scans a route file, takes the state as of the scan's ``as_of``
  (default today) with today's damage rates for the scanned train, applies it, and saves the
  run into the store (:func:`surrogate.store.save_scan`); :func:`scan_to_dir_with_store`
  writes its outputs too.
- :func:`plan_from_stored_scan` is the grinding plan of a stored scan from the state as of
  a date (no scan run); :func:`rail_state` the state along a route with its crack depth and
  Table 1 class; :func:`recorded_traffic_mgt_per_year` the recent traffic from the records.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import logging
import math
from pathlib import Path

import numpy as np
import pandas as pd

from physics.damage import crack_depth_mm, rail_damage_accounting
from physics.errors import InputError
from surrogate import store as st
from surrogate.scan import GrindingSettings, ScanResult, ScanSettings, grinding_plan
from surrogate.scan.settings import RAILS, as_of_date, dates_at

log = logging.getLogger(__name__)

#: Days of traffic records :func:`recorded_traffic_mgt_per_year` averages over.
TRAFFIC_WINDOW_DAYS = 365


def _initial_on_segments(segments: pd.DataFrame, state: pd.DataFrame | None) -> pd.DataFrame:
    """The state's ``damage`` (and ``last_ground``) on the scan's segments (route order)."""
    grid = segments[["start_m", "end_m"]].assign(rail=segments["rail"].astype(str))
    if state is None or len(state) == 0:
        return grid.assign(damage=0.0, last_ground=pd.NaT).reset_index(drop=True)
    src = state.assign(rail=state["rail"].astype(str))
    mapped = st.remap_segments(src, grid, ["damage"])
    if "last_ground" in src.columns:
        key = src.set_index(["rail", "start_m", "end_m"])["last_ground"]
        idx = pd.MultiIndex.from_frame(grid[["rail", "start_m", "end_m"]])
        mapped["last_ground"] = pd.to_datetime(key.reindex(idx).to_numpy())
    else:
        mapped["last_ground"] = pd.NaT
    return mapped


def apply_damage_state(result: ScanResult, state: pd.DataFrame | None,
                       settings: ScanSettings, *, source: str = "state") -> ScanResult:
    """A scan's accounting and grinding plan started from a damage state.

    Parameters
    ----------
    result : ScanResult
        A scan (any initial damage; its ``damage_per_pass`` is kept).
    state : pandas.DataFrame or None
        ``start_m, end_m, rail, damage`` [-] (Miner damage, 1 = a visible 2 mm crack) and
        optionally ``last_ground`` (:func:`surrogate.store.damage_state`), on any grid that
        covers the scan's segments (length-weighted onto them); None: no damage.
    settings : ScanSettings
        The accounting's settings: its rail grade (must be the scan's), traffic (dates),
        ``as_of`` and grinding plan settings.
    source : str
        Where the state comes from (the summary's ``initial_damage.source``).

    Returns
    -------
    ScanResult
        ``initial_damage``, ``mgt_to_light|medium|heavy`` and ``date_*`` recomputed
        (:func:`physics.damage.rail_damage_accounting` with the state as Σ_0), a
        ``last_ground`` column when the state has one, the grinding plan from them, and the
        summary's ``as_of``, ``settings``, per-rail least MGT to heavy, ``grinding`` and
        ``initial_damage`` updated.

    Raises
    ------
    InputError
        Another rail grade than the scan's; a state that does not cover the segments.
    """
    summary = dict(result.summary)
    grade = (summary.get("accounting") or {}).get("rail_grade",
                                                  (summary.get("settings") or {})
                                                  .get("rail_grade"))
    if grade is not None and grade != settings.rail_grade:
        raise InputError(f"the scan is of {grade} rail, the settings of "
                         f"{settings.rail_grade}: the damage per pass depends on the grade",
                         field="rail_grade")
    mgt_pass = float(summary["train"]["gross_mgt_per_pass"])
    seg = result.segments.copy().reset_index(drop=True)
    init = _initial_on_segments(seg, state)
    d0 = np.clip(init["damage"].to_numpy(float), 0.0, None)
    acc = rail_damage_accounting(seg["damage_per_pass"].to_numpy(float), mgt_pass,
                                 settings.rail_grade, initial_damage=d0)
    seg["initial_damage"] = d0
    for lvl in ("light", "medium", "heavy"):
        seg[f"mgt_to_{lvl}"] = acc[f"mgt_to_{lvl}"]
        if f"date_{lvl}" in seg.columns:
            seg[f"date_{lvl}"] = dates_at(acc[f"mgt_to_{lvl}"], settings)
    if state is not None and "last_ground" in state.columns:
        seg["last_ground"] = init["last_ground"].to_numpy()
    plan = grinding_plan(seg, settings)
    if "last_ground" in seg.columns and len(plan):
        plan["last_ground"] = [_last_ground(seg, p) for p in plan.itertuples()]
    totals = {r: dict(v) for r, v in (summary.get("totals") or {}).items()}
    for rail in RAILS:
        f = seg[seg["rail"].astype(str) == rail]
        if rail in totals and len(f):
            m = float(f["mgt_to_heavy"].min())
            totals[rail]["min_mgt_to_heavy"] = m if math.isfinite(m) else None
    horizon = settings.grinding.resolved_horizon_mgt(settings.traffic_mgt_per_year)
    summary.update({
        "as_of": as_of_date(settings).isoformat(), "settings": settings.describe(),
        "totals": totals,
        "grinding": {"horizon_mgt": horizon, "sites": int(len(plan)),
                     "length_m": float(plan["length_m"].sum()) if len(plan) else 0.0,
                     "first_due_mgt": float(plan["due_mgt"].min()) if len(plan) else None},
        "initial_damage": {"source": source, "as_of": as_of_date(settings).isoformat(),
                           "max": float(d0.max()) if d0.size else 0.0,
                           "segments_damaged": int((d0 > 0).sum())}})
    return ScanResult(segments=seg, grinding_plan=plan, summary=summary)


def _last_ground(seg, site):
    """The oldest last grinding over a site's segments (NaT if a part was never ground)."""
    f = seg[(seg["rail"].astype(str) == site.rail) & (seg["end_m"] > site.start_m)
            & (seg["start_m"] < site.end_m)]
    lg = pd.to_datetime(f["last_ground"])
    return pd.NaT if lg.isna().any() or lg.empty else lg.min()


# ------------------------------------------------------------------------------- traffic
def _train_masses(store: st.Store, route: str) -> dict:
    """``{train: gross mass [kg]}`` of the trains with a stored scan on the route (newest)."""
    scans = st.list_scans(store, route=route)
    out = {}
    for row in scans.itertuples():
        if row.train_mass_kg is not None and math.isfinite(float(row.train_mass_kg)):
            out[row.train] = float(row.train_mass_kg)
    return out


def recorded_traffic_mgt_per_year(store: st.Store, route: str, as_of=None, *,
                                  train_masses_kg: dict | None = None,
                                  window_days: int = TRAFFIC_WINDOW_DAYS) -> float | None:
    """The route's traffic over the last ``window_days`` of records up to ``as_of`` [MGT/year].

    Parameters
    ----------
    store : Store
    route : str
        Route name in the store.
    as_of : datetime.date, optional
        Default today.
    train_masses_kg : dict, optional
        ``{train: gross mass [kg]}`` for traffic given as passes; default the masses of the
        trains' stored scans on the route.
    window_days : int

    Returns
    -------
    float or None
        MGT per year (365.25 days), None when there is no traffic in the window.

    Raises
    ------
    InputError
        Passes of a train of unknown mass (no stored scan and not in ``train_masses_kg``).

    Notes
    -----
    Each record's amount is spread evenly over its days (as :func:`surrogate.store.
    accumulated_damage` does). The window ends at the earlier of ``as_of`` and the end of
    the last record (traffic after the records is unknown, not zero) and starts
    ``window_days`` before, or at the first record (a shorter history is not diluted).
    """
    as_of = as_of or dt.date.today()
    if route not in set(st.list_routes(store)["name"]):
        return None
    trf = st.records(store, "traffic", route)
    if trf.empty:
        return None
    masses = _train_masses(store, route)
    masses.update(train_masses_kg or {})
    s = np.array([d.toordinal() for d in trf["start_date"]])
    e = np.array([d.toordinal() for d in trf["end_date"]])
    w1 = min(as_of.toordinal(), int(e[s <= as_of.toordinal()].max(initial=s.min() - 1)))
    w0 = max(w1 - int(window_days) + 1, int(s.min()))
    if w0 > w1:
        return None
    days = e - s + 1
    inside = np.clip(np.minimum(e, w1) - np.maximum(s, w0) + 1, 0, None)
    total = 0.0
    for row, frac in zip(trf.itertuples(), inside / days, strict=True):
        if frac <= 0:
            continue
        if row.passes is not None and not pd.isna(row.passes):
            if row.train not in masses:
                raise InputError(f"passes of train {row.train!r} on route {route!r}: its "
                                 "mass is unknown (no stored scan of it)", field="train")
            total += frac * float(row.passes) * masses[row.train] / 1e9
        else:
            total += frac * float(row.traffic_mass_kg) / 1e9
    if total <= 0:
        return None
    return total * 365.25 / (w1 - w0 + 1)


# ------------------------------------------------------------------------ scan on the store
@dataclasses.dataclass(frozen=True)
class StoreScan:
    """What :func:`scan_with_store` returns.

    Attributes
    ----------
    result : ScanResult
        The scan from the damage state (its summary has a ``store`` entry).
    scan_id : int or None
        The saved scan's id (None with ``save=False``).
    state : pandas.DataFrame or None
        The damage state on the scan's segments (None: the route had no records).
    route : str
        The route's name in the store.
    traffic_source : str or None
        ``"given"`` (settings), ``"records"`` (:func:`recorded_traffic_mgt_per_year`) or None.
    """

    result: ScanResult
    scan_id: int | None
    state: pd.DataFrame | None
    route: str
    traffic_source: str | None


def _model_identity(store, model_path, summary):
    """(registry version or None, SHA-256 of the weights or None) of the scan's model."""
    model = summary.get("model") or {}
    path = model.get("path")
    if not path:
        return None, None
    pt = Path(path).with_suffix(".pt")
    if not pt.is_file():
        return None, None
    digest = st.file_sha256(pt)
    reg = st.list_models(store)
    hit = reg[reg["file_hash"] == digest] if len(reg) else reg
    return (str(hit["version"].iloc[-1]) if len(hit) else None), digest


def scan_with_store(route_path, store: st.Store, *, train_path=None, model_path=None,
                    settings: ScanSettings | None = None, save: bool = True,
                    on_progress=None, vehicle_model_paths=None) -> StoreScan:
    """Scan a route file from the store's damage state and save the run (``scan --db``).

    Parameters
    ----------
    route_path : path
        The route CSV; its name in the store is the file's stem.
    store : Store
        The open store.
    train_path : path, optional
        Default the shipped train.
    model_path : path, optional
        Default the model the store's registry serves, verified by hash
        (:func:`surrogate.store.load_served_model`; the shipped model on first use).
    settings : ScanSettings, optional
        ``as_of`` (default today) is the date of the state; without
        ``traffic_mgt_per_year`` the recorded traffic of the last year gives the dates
        (:func:`recorded_traffic_mgt_per_year`), when there is one.
    save : bool
        Save the scan (:func:`surrogate.store.save_scan`), default True.
    on_progress : callable(done, total), optional
    vehicle_model_paths : sequence of path, optional
        Surrogates of vehicle types (:func:`surrogate.scan.scan_file`); default the shipped
        ``models/tgamma_<type>`` of each wagon type.

    Returns
    -------
    StoreScan

    Raises
    ------
    InputError
        As :func:`surrogate.scan.scan_file`; traffic of another train with no stored scan.

    Notes
    -----
    One scan, then the state: :func:`surrogate.store.damage_state` with today's damage rates
    of the scanned train (its traffic; and MGT without a train), other trains' from their
    newest stored scans, on the scan's segments; then :func:`apply_damage_state`; then the
    store's served damage calibration of the rail grade, when there is one
    (:func:`surrogate.scan.apply_calibration`; the saved scan names it).
    """
    from surrogate.scan import DamageCalibration, apply_calibration, scan_file

    settings = ScanSettings() if settings is None else settings
    as_of = as_of_date(settings)
    if settings.as_of is None:
        settings = dataclasses.replace(settings, as_of=as_of)
    served = None
    if model_path is None:      # the registry's served model, verified by hash
        _, served = st.load_served_model(store)
        model_path = served["path"]
    first = scan_file(route_path, train_path=train_path, model_path=model_path,
                      settings=settings, on_progress=on_progress,
                      vehicle_model_paths=vehicle_model_paths)
    route = st.route_name_for(route_path)
    train = first.summary["train"]["name"]
    known = route in set(st.list_routes(store)["name"])
    state = None
    if known:
        state = st.damage_state(store, route, as_of, segments=first.segments,
                                rates={train: first.segments})
    traffic_source = "given" if settings.traffic_mgt_per_year is not None else None
    if settings.traffic_mgt_per_year is None and known:
        rate = recorded_traffic_mgt_per_year(
            store, route, as_of,
            train_masses_kg={train: first.summary["train"]["mass_t"] * 1e3})
        if rate is not None:
            settings = dataclasses.replace(settings, traffic_mgt_per_year=rate)
            traffic_source = "records"
    result = apply_damage_state(first, state, settings,
                                source="store" if state is not None else "none")
    rec = st.served_calibration(store, settings.rail_grade)
    calibration = DamageCalibration.from_record(rec) if rec else None
    if calibration is not None:
        result = apply_calibration(result, calibration)
    summary = dict(result.summary)
    store_info = {"url": st.display_url(store.url), "route": route, "as_of": as_of.isoformat(),
                  "state_sources": dict((state.attrs.get("sources") or {})
                                        if state is not None else {}),
                  "traffic_mgt_per_year": settings.traffic_mgt_per_year,
                  "traffic_source": traffic_source, "scan_id": None}
    scan_id = None
    if save:
        version, digest = ((served["version"], served["file_hash"]) if served is not None
                           else _model_identity(store, model_path, summary))
        train_file = (summary.get("train") or {}).get("file")
        from surrogate.generate import physics_version

        scan_id = st.save_scan(
            store, route=route_path, train=train, segments=result.segments,
            physics_version=summary.get("physics_version") or physics_version(),
            model_version=version, model_hash=digest,
            train_hash=st.file_sha256(train_file) if train_file else None,
            train_mass_kg=summary["train"]["mass_t"] * 1e3, settings=settings.describe(),
            wall_time_s=(summary.get("timings_s") or {}).get("engine_total_s"),
            calibration_id=None if calibration is None else calibration.id)
        store_info["scan_id"] = scan_id
    summary["store"] = store_info
    result = ScanResult(segments=result.segments, grinding_plan=result.grinding_plan,
                        summary=summary)
    return StoreScan(result=result, scan_id=scan_id, state=state, route=route,
                     traffic_source=traffic_source)


def scan_to_dir_with_store(route_path, out_dir, store: st.Store, **kwargs) -> StoreScan:
    """:func:`scan_with_store` and the scan's files in ``out_dir`` (written atomically).

    The scan is saved in the store before the files are written (a failure writing them
    leaves a complete stored scan and no half-written folder).
    """
    from surrogate.scan.report import atomic_output_dir, write_outputs

    with atomic_output_dir(out_dir) as tmp:
        run = scan_with_store(route_path, store, **kwargs)
        summary = write_outputs(run.result, tmp)
    return dataclasses.replace(run, result=dataclasses.replace(run.result, summary=summary))


# -------------------------------------------------------------------- what the store holds
def _stored_settings(meta: dict, as_of, traffic_mgt_per_year, grinding) -> ScanSettings:
    s = meta.get("settings") or {}
    g = s.get("grinding") or {}
    if grinding is None:
        grinding = GrindingSettings(**{k: g[k] for k in ("horizon_mgt", "horizon_years",
                                                         "min_site_m", "bridge_gap_m")
                                       if k in g})
    return ScanSettings(rail_grade=s.get("rail_grade", "premium"),
                        segment_m=float(s.get("segment_m", 40.0)),
                        traffic_mgt_per_year=traffic_mgt_per_year, as_of=as_of,
                        grinding=grinding)


def stored_scan_result(store: st.Store, scan_id: int) -> tuple[dict, ScanResult]:
    """A stored scan as ``(metadata, ScanResult)`` (the summary holds what the store has:
    route, train and its mass, settings)."""
    meta, seg = st.load_scan(store, scan_id)
    seg = seg.sort_values(["start_m", "rail"], kind="stable").reset_index(drop=True)
    settings = meta.get("settings") or {}
    mass = meta.get("train_mass_kg")
    if mass is None or not math.isfinite(float(mass)):
        raise InputError(f"stored scan {scan_id} has no train mass: its MGT cannot be "
                         "counted", field="scan")
    summary = {"route": {"name": meta["route"], "direction": settings.get("direction")},
               "train": {"name": meta["train"], "mass_t": float(mass) / 1e3,
                         "gross_mgt_per_pass": float(mass) / 1e9},
               "accounting": {"rail_grade": settings.get("rail_grade", "premium")},
               "settings": settings, "physics_version": meta.get("physics_version"),
               "model": {"version": meta.get("model_version")}, "totals": {},
               "stored_scan": {"scan_id": int(scan_id),
                               "created_utc": str(meta.get("created_utc"))}}
    return meta, ScanResult(segments=seg, grinding_plan=pd.DataFrame(), summary=summary)


def plan_from_stored_scan(store: st.Store, scan_id: int, as_of=None, *,
                          traffic_mgt_per_year: float | None = None,
                          grinding: GrindingSettings | None = None) -> StoreScan:
    """The grinding plan of a stored scan from the store's damage state as of a date.

    Parameters
    ----------
    store : Store
    scan_id : int
        The stored scan (its rates and rail grade).
    as_of : datetime.date or str, optional
        Default today.
    traffic_mgt_per_year : float, optional
        Default the recorded traffic of the last year (:func:`recorded_traffic_mgt_per_year`).
    grinding : GrindingSettings, optional
        Default the stored scan's.

    Returns
    -------
    StoreScan
        With ``scan_id`` the stored scan's (nothing is saved).
    """
    as_of = as_of or dt.date.today()
    if isinstance(as_of, str):
        as_of = st.parse_iso_date(as_of, field="as_of")
    meta, base = stored_scan_result(store, scan_id)
    route, train = meta["route"], meta["train"]
    state = st.damage_state(store, route, as_of, segments=base.segments,
                            scans_by_train={train: int(scan_id)}, reference_scan=int(scan_id))
    source = "given" if traffic_mgt_per_year is not None else None
    if traffic_mgt_per_year is None:
        traffic_mgt_per_year = recorded_traffic_mgt_per_year(store, route, as_of)
        source = "records" if traffic_mgt_per_year is not None else None
    settings = _stored_settings(meta, as_of, traffic_mgt_per_year, grinding)
    result = apply_damage_state(base, state, settings, source="store")
    return StoreScan(result=result, scan_id=int(scan_id), state=state, route=route,
                     traffic_source=source)


def rail_state(store: st.Store, route: str, as_of=None, *, scan_id: int | None = None,
               rail_grade: str | None = None) -> pd.DataFrame:
    """The damage state along a route: Miner damage, crack depth and its Table 1 class.

    Parameters
    ----------
    store : Store
    route : str
        Route name in the store.
    as_of : datetime.date or str, optional
        Default today.
    scan_id : int, optional
        The stored scan whose grid and rates to use (default the route's newest).
    rail_grade : str, optional
        For the crack depth (default the scan's grade).

    Returns
    -------
    pandas.DataFrame
        ``start_m, end_m, rail, damage, last_ground, crack_depth_mm, state_severity``;
        ``attrs``: ``as_of``, ``sources``, ``scan_id``.

    Raises
    ------
    InputError
        The route is not in the store, or has no stored scan (run ``railtwin scan --db``).

    Notes
    -----
    crack depth = 2 mm × Σ (:func:`physics.damage.crack_depth_mm`); its class by Table 1's
    depth bounds (:func:`surrogate.ingest.severity_from_depth`: light < 0.5 mm, medium
    <= 1 mm, heavy <= 3 mm, severe beyond).
    """
    from surrogate.ingest import severity_from_depth

    as_of = as_of or dt.date.today()
    scans = st.list_scans(store, route=route)
    if scans.empty:
        raise InputError(f"no scan of route {route!r} in the store: run railtwin scan "
                         "--db (or the scan on this page) first", field="route")
    sid = int(scans["scan_id"].iloc[-1]) if scan_id is None else int(scan_id)
    row = scans[scans["scan_id"] == sid]
    if row.empty:
        raise InputError(f"no scan {sid} of route {route!r} in the store", field="scan")
    grade = rail_grade or (row["settings"].iloc[0] or {}).get("rail_grade", "premium")
    train = str(row["train"].iloc[0])
    grid = st.scan_rates(store, sid)
    state = st.damage_state(store, route, as_of, segments=grid, scans_by_train={train: sid},
                            reference_scan=sid)
    out = state.sort_values(["start_m", "rail"], kind="stable").reset_index(drop=True)
    depth = np.asarray(crack_depth_mm(out["damage"].to_numpy(float), grade), dtype=float)
    out["crack_depth_mm"] = depth
    out["state_severity"] = [severity_from_depth(float(d)) for d in depth]
    out.attrs.update(state.attrs)
    out.attrs["scan_id"] = sid
    out.attrs["rail_grade"] = grade
    return out


# ------------------------------------------------------------------ records typed in a form
#: Columns of a one-record file per kind (the :mod:`surrogate.ingest` formats).
FORM_COLUMNS = {
    "grinding": ("date", "route", "start_m", "end_m", "rail", "metal_removed_mm"),
    "inspections": ("date", "route", "chainage_m", "rail", "method", "severity",
                    "crack_depth_mm"),
}


def form_record_csv(kind: str, record: dict) -> str:
    """A record typed into a form as the CSV text :func:`surrogate.ingest.ingest` reads.

    The app writes it to a file and ingests that file, so a typed record goes through the
    same validation as ``railtwin ingest`` (nothing is checked here beyond the kind and the
    columns; empty or None values are empty cells).

    Parameters
    ----------
    kind : {"grinding", "inspections"}
    record : dict
        Values by the columns of :data:`FORM_COLUMNS` in the file's units (mm, m, ISO dates).

    Raises
    ------
    InputError
        Another kind, or a key that is not a column of the kind.
    """
    import csv
    import io

    if kind not in FORM_COLUMNS:
        raise InputError(f"records of kind {kind!r} are not typed in a form; valid are "
                         f"{list(FORM_COLUMNS)}", field="kind")
    cols = FORM_COLUMNS[kind]
    extra = [k for k in record if k not in cols]
    if extra:
        raise InputError(f"unknown column(s) {extra}; the {kind} columns are {list(cols)}",
                         field=extra[0])
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)

    def cell(v):
        if v is None or (isinstance(v, float) and math.isnan(v)):
            return ""
        if isinstance(v, dt.date):
            return v.isoformat()
        return f"{v:.10g}" if isinstance(v, float) else str(v)

    w.writerow([cell(record.get(c)) for c in cols])
    return buf.getvalue()


__all__ = ["TRAFFIC_WINDOW_DAYS", "FORM_COLUMNS", "form_record_csv", "StoreScan",
           "apply_damage_state", "recorded_traffic_mgt_per_year", "scan_with_store",
           "scan_to_dir_with_store", "stored_scan_result", "plan_from_stored_scan",
           "rail_state"]
