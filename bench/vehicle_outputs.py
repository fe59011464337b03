"""Before/after check of the multibody vehicle's outputs (a refactor must not change a number).

``dump DIR`` writes, with the code on ``sys.path``:

* ``steady.parquet``: :func:`physics.vehicle.steady_state` (every detail column) on a fixed
  set of 54 conditions spanning speed, notch, curvature (both hands, tangent to 300 m), cant,
  friction and coupler force (seeded, plus hand-picked corners and a row without a steady
  state, run with ``on_failure="nan"``);
* ``simulate.parquet``: :func:`physics.vehicle.simulate` over the case-study curve entry
  (5,650 m onwards, 4 s, notch 8, 250 kN, FRA class 4 irregularities);
* ``dt/``: ``railtwin simulate --scenario data/scenarios/ahmad2023.toml --mode dt`` outputs
  (``summary.json``, ``wheels.parquet``, ``vehicles.parquet``, ``exchange.parquet``,
  ``rcf_40m.csv``) unless ``--no-dt``.

``compare A B`` prints, per output, how many values are bitwise equal and the largest
relative difference ``|a - b| / max(|a|, |b|)`` (NaN where both are NaN counts as equal;
wall-time fields are skipped).

Run: ``python bench/vehicle_outputs.py dump /tmp/before`` (on the old code), the same on the
new code, then ``python bench/vehicle_outputs.py compare /tmp/before /tmp/after``.
"""

import argparse
import json
import sys
import time
from pathlib import Path

# bench/surrogate.py would shadow the surrogate package when run as a script from bench/
sys.path = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402


def conditions() -> pd.DataFrame:
    """The fixed comparison set (54 rows)."""
    rng = np.random.default_rng(20260101)
    n = 40
    radius = rng.choice([300.0, 400.0, 600.0, 800.0, 1200.0, 2500.0, np.inf], n)
    hand = rng.choice([1.0, -1.0], n)
    rows = pd.DataFrame({
        "speed_m_s": rng.uniform(2.0, 22.0, n),
        "notch": rng.integers(-8, 9, n),
        "curvature_1_m": hand / radius,
        "cant_m": np.where(np.isfinite(radius), rng.uniform(0.0, 0.12, n), 0.0),
        "friction_coefficient": rng.uniform(0.15, 0.6, n),
        "coupler_force_n": rng.uniform(-150e3, 400e3, n),
    })
    corners = pd.DataFrame([
        # speed, notch, curvature, cant, friction, coupler force
        (50 / 3.6, 0, 0.0, 0.0, 0.44, 0.0),
        (50 / 3.6, 8, 0.0, 0.0, 0.44, 230e3),
        (50 / 3.6, 8, 1 / 1200, 0.065, 0.44, 200e3),
        (50 / 3.6, 0, 1 / 300, 0.0, 0.44, 0.0),
        (50 / 3.6, 6, -1 / 800, 0.05, 0.44, 100e3),
        (5.0, 8, 0.0, 0.0, 0.3, 500e3),
        (20.0, -8, 1 / 600, 0.08, 0.44, -300e3),
        (0.5, 3, 0.0, 0.0, 0.44, 50e3),
        (22.0, 8, 1 / 400, 0.12, 0.2, 350e3),
        (10.0, -4, -1 / 300, 0.1, 0.5, -100e3),
        (15.0, 0, 1 / 2500, 0.02, 0.44, 0.0),
        (12.0, 2, 0.0, 0.0, 0.15, 20e3),
        (18.0, 5, -1 / 1200, 0.065, 0.35, 150e3),
        (40.0, 0, 1 / 100, 0.0, 0.44, 0.0),          # no steady state (flange climb)
    ], columns=rows.columns)
    return pd.concat([rows, corners], ignore_index=True)


def dump(out: Path, with_dt: bool) -> None:
    from physics.track import load_route, track_irregularities
    from physics.vehicle import simulate, steady_state

    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    steady_state(conditions(), on_failure="nan").to_parquet(out / "steady.parquet")
    print(f"steady: {time.perf_counter() - t0:.1f} s")
    route = load_route("data/routes/ahmad2023_case_study.csv")
    irr = track_irregularities(200.0, track_class=4, seed=3)
    v = 50 / 3.6
    t0 = time.perf_counter()
    simulate(route, start_m=5650.0, end_m=5650.0 + 4.0 * v + 1.0, speed_m_s=v, notch=8,
             coupler_force_n=250e3, irregularities=irr, output_interval_s=0.1,
             max_time_s=4.0).to_parquet(out / "simulate.parquet")
    print(f"simulate: {time.perf_counter() - t0:.1f} s")
    if with_dt:
        from surrogate.cli import main

        t0 = time.perf_counter()
        rc = main(["simulate", "--scenario", "data/scenarios/ahmad2023.toml", "--mode", "dt",
                   "--out", str(out / "dt"), "--quiet"])
        print(f"dt: exit {rc}, {time.perf_counter() - t0:.1f} s")


def _flat(obj, prefix=""):
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _flat(v, f"{prefix}{k}.")
    elif isinstance(obj, list | tuple):
        for i, v in enumerate(obj):
            yield from _flat(v, f"{prefix}{i}.")
    else:
        yield prefix[:-1], obj


def _diff(a: np.ndarray, b: np.ndarray):
    a, b = np.asarray(a, dtype=float).ravel(), np.asarray(b, dtype=float).ravel()
    both_nan = np.isnan(a) & np.isnan(b)
    equal = (a == b) | both_nan
    scale = np.maximum(np.abs(a), np.abs(b))
    rel = np.where(equal, 0.0, np.abs(a - b) / np.where(scale > 0, scale, 1.0))
    rel = np.where(np.isnan(rel), np.inf, rel)   # NaN on one side only
    return int(equal.sum()), a.size, float(rel.max()) if rel.size else 0.0


def _compare_frames(name, fa, fb):
    if list(fa.columns) != list(fb.columns) or len(fa) != len(fb):
        print(f"{name}: columns or rows differ ({fa.shape} vs {fb.shape})")
        return
    num = [c for c in fa.columns if pd.api.types.is_numeric_dtype(fa[c])
           or pd.api.types.is_bool_dtype(fa[c])]
    other = [c for c in fa.columns if c not in num]
    eq, n, worst = _diff(fa[num].to_numpy(float), fb[num].to_numpy(float))
    same_other = all(fa[c].equals(fb[c]) for c in other)
    col = max(num, key=lambda c: _diff(fa[c].to_numpy(float), fb[c].to_numpy(float))[2])
    print(f"{name}: {eq}/{n} numeric values bitwise equal, largest relative difference "
          f"{worst:.3g} (column {col}); non-numeric columns equal: {same_other}")


def compare(a: Path, b: Path) -> None:
    for fname in ("steady.parquet", "simulate.parquet", "dt/wheels.parquet",
                  "dt/vehicles.parquet", "dt/exchange.parquet", "dt/rcf_40m.csv"):
        if (a / fname).is_file() and (b / fname).is_file():
            read = pd.read_csv if fname.endswith(".csv") else pd.read_parquet
            _compare_frames(fname, read(a / fname), read(b / fname))
    sa, sb = a / "dt" / "summary.json", b / "dt" / "summary.json"
    if sa.is_file() and sb.is_file():
        da = {k: v for k, v in _flat(json.loads(sa.read_text())) if "wall" not in k}
        db = {k: v for k, v in _flat(json.loads(sb.read_text())) if "wall" not in k}
        if set(da) != set(db):
            print(f"summary.json: keys differ: {sorted(set(da) ^ set(db))}")
        keys = sorted(set(da) & set(db))
        nums = [k for k in keys if isinstance(da[k], int | float) and not isinstance(da[k], bool)]
        rest = [k for k in keys if k not in nums and da[k] != db[k]]
        eq, n, worst = _diff([da[k] for k in nums], [db[k] for k in nums])
        print(f"dt/summary.json: {eq}/{n} numbers bitwise equal, largest relative difference "
              f"{worst:.3g}; other fields differing: {rest}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("dump")
    d.add_argument("out")
    d.add_argument("--no-dt", action="store_true")
    c = sub.add_parser("compare")
    c.add_argument("a")
    c.add_argument("b")
    args = ap.parse_args()
    if args.cmd == "dump":
        dump(Path(args.out), not args.no_dt)
    else:
        compare(Path(args.a), Path(args.b))


if __name__ == "__main__":
    main()
