"""Benchmark: the route scan of a long synthetic route, time per stage and peak memory.

Run: ``python bench/scan.py`` (1,000 km, the shipped 164-vehicle train and surrogates, 40 m
segments, both rails; prints figures, asserts nothing). ``--wagon-model auto`` (default, as
``railtwin scan``: the wagons' shipped surrogate ``models/tgamma_wagon_ore_92t`` when present)
or ``fraction`` (the paper's 90 % rule). Target (DESIGN.md): under 60 s wall
and 4 GiB on 2 cores. The route is made here (``--km``, ``--seed``) by the recipe of the
120 km demonstration route (``data/routes/README.md``): tangents of 0.6 to 3.5 km, curves of
radius log-uniform in 400 to 3000 m with 40 to 140 m spirals, cant 70 % of the equilibrium
cant at 60 km/h, curve speed limits from 75 mm cant deficiency, grades of -0.8 to +0.8 %
joined by 300 m vertical curves, and a 40 km/h restriction every 50 km.

Stages: ``lts`` (the whole-train run), ``conditions`` (the LTS records on the segment grid),
``surrogate`` (the locomotives' and the wagons' Tγ: ``wagons`` the latter, 160 wagons x 25,000
segments = 4 million conditions per 1,000 km), ``damage`` (the paper's wagon rule,
accounting, grinding plan), ``output`` (the files). CPU: the process's CPU time over the
scan and output (on a shared machine the wall time follows the load). Peak memory: the
process's maximum resident set size.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from physics.longitudinal import load_train  # noqa: E402
from physics.params import DATA_DIR  # noqa: E402
from physics.track import route_from_arrays  # noqa: E402


def synthetic_route(length_km: float, seed: int = 0):
    """A heavy-haul route of ``length_km`` by the demo route's recipe (module docstring)."""
    rng = np.random.default_rng(seed)
    total = length_km * 1e3
    s, rad, cant, lim = [0.0, 2500.0], [0.0, 0.0], [0.0, 0.0], [80.0, 80.0]
    x = 2500.0
    while x < total - 6000.0:
        x += rng.uniform(600.0, 3500.0)
        r = float(np.exp(rng.uniform(np.log(400.0), np.log(3000.0))))
        r = r if rng.random() < 0.7 else -r
        e = min(130.0, 5.0 * round(0.7 * 11.82 * 60.0**2 / abs(r) / 5.0))
        v = min(80.0, 5.0 * np.floor(np.sqrt((e + 75.0) * abs(r) / 11.82) / 5.0))
        spiral = rng.uniform(40.0, 140.0)
        body = rng.uniform(300.0, 1500.0)
        for ds, rr, ee in ((0.0, 0.0, 0.0), (spiral, r, e), (spiral + body, r, e),
                           (2 * spiral + body, 0.0, 0.0)):
            s.append(x + ds)
            rad.append(rr)
            cant.append(ee)
            lim.append(v if ds < 2 * spiral + body else 80.0)
        lim[-4] = v                       # the curve's limit from its approach spiral
        x += 2 * spiral + body
    s.append(total)
    rad.append(0.0)
    cant.append(0.0)
    lim.append(80.0)
    s, rad, cant, lim = map(np.asarray, (s, rad, cant, lim))
    # 40 km/h temporary restrictions of 1 km every 50 km
    for start in np.arange(50e3, total - 5e3, 50e3):
        lim = np.where((s >= start) & (s < start + 1e3), np.minimum(lim, 40.0), lim)
    # grade profile: segments of 1.5 to 5 km joined by 300 m linear transitions
    gs, gv = [0.0], [0.0]
    y = 0.0
    while y < total:
        y += rng.uniform(1500.0, 5000.0)
        g = 0.05 * round(rng.uniform(-0.8, 0.8) / 0.05)
        gs += [y, y + 300.0]
        gv += [gv[-1], g]
        y += 300.0
    gs, gv = np.asarray(gs), np.asarray(gv)
    keep = gs < total
    gs, gv = gs[keep], gv[keep]
    rows = np.union1d(s, gs)
    curv = np.interp(rows, s, np.where(rad == 0, 0.0, 1.0 / np.where(rad == 0, 1.0, rad)))
    radius = np.where(np.abs(curv) < 1e-12, 0.0, 1.0 / np.where(curv == 0, 1.0, curv))
    i = np.clip(np.searchsorted(s, rows, side="right") - 1, 0, s.size - 1)
    return route_from_arrays(rows, radius, np.interp(rows, s, cant), np.interp(rows, gs, gv),
                             lim[i], name=f"synthetic_{length_km:g}km_seed{seed}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--km", type=float, default=1000.0, help="route length [km]")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--samples-per-segment", type=int, default=1)
    ap.add_argument("--out", default=None, help="keep the outputs in this folder")
    ap.add_argument("--wagon-model", choices=["auto", "fraction"], default="auto")
    args = ap.parse_args()

    import surrogate
    from surrogate.model import default_model_path
    from surrogate.scan import ScanSettings, scan_route, write_outputs

    print(f"python {platform.python_version()}, numpy {np.__version__}, {os.cpu_count()} CPUs "
          f"visible, load average {' '.join(open('/proc/loadavg').read().split()[:3])}")
    t0 = time.perf_counter()
    route = synthetic_route(args.km, args.seed)
    train = load_train(DATA_DIR / "trains" / "ahmad2023_4l160w.toml")
    model = surrogate.load_model()
    wagons = {}
    for name in {v.name for v in train.vehicles if v.kind == "wagon"}:
        path = default_model_path(name)
        if args.wagon_model == "auto" and path.with_suffix(".pt").is_file():
            wagons[name] = surrogate.load_model(path)
    t_setup = time.perf_counter() - t0
    print(f"route {route.name}: {route.end_m / 1e3:.0f} km, {len(route.chainage_m)} rows; "
          f"train {train.n_vehicles} vehicles; setup (route, train, model) {t_setup:.1f} s")
    settings = ScanSettings(samples_per_segment=args.samples_per_segment,
                            vehicle_models={"locomotive": "surrogate",
                                            "wagon": "auto" if args.wagon_model == "auto"
                                            else "locomotive_fraction"})
    t0 = time.perf_counter()
    cpu0 = time.process_time()
    result = scan_route(route, train, model, settings, vehicle_surrogates=wagons)
    t_engine = time.perf_counter() - t0
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="bench_scan_"))
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    write_outputs(result, out)
    t_out = time.perf_counter() - t0
    cpu = time.process_time() - cpu0
    tm = result.summary["timings_s"]
    peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    n_seg = result.summary["segments"]
    sim_s = result.summary["lts"]["simulated_time_s"]
    n_wagons = sum(v.kind == "wagon" for v in train.vehicles)
    print(f"{n_seg} segments x 2 rails, {n_seg * train.n_vehicles / 1e6:.1f} M vehicle-segment "
          f"passes, {len(train.locomotive_index) * n_seg * args.samples_per_segment:,} "
          "locomotive surrogate rows, "
          + (f"{n_wagons * n_seg * args.samples_per_segment:,} wagon surrogate rows "
             f"({', '.join(wagons)})" if wagons else "wagons by the paper's 90 % rule"))
    print(f"  LTS         {tm['lts_s']:7.1f} s  ({sim_s:.0f} s simulated, "
          f"{sim_s / tm['lts_s']:.0f}x real time)")
    print(f"  conditions  {tm['conditions_s']:7.1f} s")
    print(f"  surrogate   {tm['surrogate_s']:7.1f} s  (wagons {tm['surrogate_wagons_s']:.1f} s)")
    print(f"  damage      {tm['damage_s']:7.1f} s")
    print(f"  output      {t_out:7.1f} s")
    print(f"  total       {t_engine + t_out:7.1f} s wall (target 60 s), {cpu:.1f} s CPU "
          f"(this process; on a busy machine the wall time is longer); peak memory "
          f"{peak_mib:.0f} MiB (target 4096 MiB)")
    print(f"  load average after {' '.join(open('/proc/loadavg').read().split()[:3])}; "
          f"outputs in {out}")


if __name__ == "__main__":
    main()
