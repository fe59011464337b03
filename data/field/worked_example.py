"""The worked example end to end on the SYNTHETIC field history: ingest, scan with the store,
retrain, scan again with the damage calibration.

    python data/field/worked_example.py --db /tmp/railtwin-demo.db --out out/worked_example

Each step is what a user runs (data/field/README.md, "Retraining"): ``railtwin ingest`` for the
four record kinds, a scan of the demo route whose damage rates go into the store, ``railtwin
retrain`` (the damage calibration and the surrogate, each gated), and a second scan from the
store's damage state as of the end of the history, by the model the registry now serves, with
the served calibration applied: both scans are ``railtwin scan --db`` (the served model
verified by hash, the damage state as of the end of the history, the served calibration, the
scan saved), called through the same library function. Prints the figures (rows, wall
times, the gates' decisions and metrics) and writes them to ``OUT/worked_example.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

FIELD = ROOT / "data" / "field"
ROUTE = ROOT / "data" / "routes" / "demo_heavy_haul_120km.csv"
#: The damage state of the second scan: the last day of the SYNTHETIC history.
AS_OF = "2025-12-31"


def scan_with_store(store, out_dir, *, as_of=AS_OF) -> dict:
    """``railtwin scan --db`` of the demo route
    (:func:`surrogate.maintenance.scan_to_dir_with_store`): the served model (verified by
    hash), the store's damage state as of ``as_of``, the served calibration
    when there is one; the scan saved into the store."""
    from surrogate.maintenance import scan_to_dir_with_store
    from surrogate.scan import ScanSettings

    t0 = time.perf_counter()
    run = scan_to_dir_with_store(ROUTE, out_dir, store, settings=ScanSettings(as_of=as_of))
    summary = run.result.summary
    cal = summary.get("calibration")
    out = {"scan_id": run.scan_id, "model": st_model_version(store, run.scan_id),
           "wall_time_s": time.perf_counter() - t0,
           "calibration": None if cal is None else cal["version"]}
    if cal is not None:
        out["calibrated_severity_counts"] = cal["severity_counts"]
    return out


def st_model_version(store, scan_id) -> str | None:
    """The model version a stored scan names."""
    from surrogate import store as st

    scans = st.list_scans(store)
    hit = scans[scans["scan_id"] == scan_id]
    return None if hit.empty else hit["model_version"].iloc[0]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--db", required=True, help="store (a new SQLite file, or a URL)")
    parser.add_argument("--out", required=True, help="folder of the scans and the figures")
    parser.add_argument("--jobs", type=int, default=2, help="labelling processes")
    args = parser.parse_args(argv)

    from surrogate import store as st
    from surrogate.cli import main as railtwin
    from surrogate.retrain import RetrainSettings, retrain

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    figures = {}
    t0 = time.perf_counter()
    steps = [["traffic", FIELD / "traffic_trains.csv", FIELD / "traffic_other_mgt.csv",
              "--route", ROUTE], ["grinding", FIELD / "grinding.csv"],
             ["inspections", FIELD / "inspections.csv"],
             ["runs", *sorted((FIELD / "runs").glob("run_*.csv"))]]
    for step in steps:
        if railtwin(["ingest", *map(str, step), "--db", args.db]) != 0:
            return 2
    figures["ingest_s"] = time.perf_counter() - t0
    with st.open_store(args.db) as store:
        figures["scan_before"] = scan_with_store(store, out / "scan")
        t1 = time.perf_counter()
        report = retrain(store, settings=RetrainSettings(), n_jobs=args.jobs)
        figures["retrain_wall_time_s"] = time.perf_counter() - t1
        figures["retrain"] = report
        figures["scan_after"] = scan_with_store(store, out / "scan-calibrated")
        figures["registry"] = st.list_models(store)[
            ["version", "status", "promoted_reason"]].to_dict("records")
    sur = report["parts"]["surrogate"]
    cal = report["parts"]["calibration"]
    after = figures["scan_after"]
    print(f"worked example: ingest {figures['ingest_s']:.1f} s; scan "
          f"{figures['scan_before']['wall_time_s']:.1f} s; retrain "
          f"{figures['retrain_wall_time_s']:.1f} s; scan from the damage state "
          f"{after['wall_time_s']:.1f} s by {after['model']} (calibration: "
          f"{after['calibration'] or 'none served'})")
    if cal["status"] == "done":
        c, b = cal["cv"]["calibrated"], cal["cv"]["uncalibrated"]
        print(f"  calibration {cal['version']}: {cal['decision']}; held-out class MAE "
              f"{c['class_mae']:.3f} vs {b['class_mae']:.3f} without; depth MAE "
              f"{c['depth_mae_mm']:.3f} vs {b['depth_mae_mm']:.3f} mm")
    if sur["status"] == "done":
        print(f"  surrogate: {sur['n_labelled']} new points labelled, gate {sur['decision']}: "
              f"{sur['reason']}")
    (out / "worked_example.json").write_text(json.dumps(st.jsonable(figures), indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
