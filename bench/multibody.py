"""Benchmark of the multibody vehicles (physics/vehicle/).

Prints
* steady-state conditions per second over a Sobol' plan of the surrogate's design space
  (surrogate/doe.py), with 1 and 2 worker processes, and the share of conditions without a
  steady state (a wagon: the plan at notch 0 with the wagon's own coupler balance plus a
  seeded in-train force of -50 to 50 kN);
* the time-domain speed (simulated seconds per wall second) on the paper's case-study curve
  entry (1200 m, 65 mm, ~50 km/h, notch 8 for the locomotive, FRA class 4 irregularities),
  and the projected wall time of the case study's ~120 s of simulated running.

Run: ``python bench/multibody.py [n_conditions] [simulated_seconds] [--vehicle NAME]``
(default the locomotive; ``--vehicle wagon_ore_92t`` the ore wagon).
"""

import os
import sys
import time
from pathlib import Path

# bench/surrogate.py would shadow the surrogate package when run as a script from bench/
sys.path = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import numpy as np  # noqa: E402

from physics.track import load_route, track_irregularities  # noqa: E402
from physics.vehicle import simulate, steady_state, vehicle_model  # noqa: E402
from surrogate.doe import sobol_plan  # noqa: E402


def plan_for(n, vehicle):
    plan = sobol_plan(n, seed=1)
    if vehicle is None or vehicle_model(vehicle).traction is not None:
        return plan
    model = vehicle_model(vehicle)
    rng = np.random.default_rng(1)
    plan = plan.assign(notch=0)
    plan["coupler_force_n"] = (model.default_coupler_force_n(plan["speed_m_s"].to_numpy(),
                                                             plan["curvature_1_m"].to_numpy())
                               + rng.uniform(-50e3, 50e3, len(plan)))
    return plan


def steady(n, n_jobs, vehicle):
    plan = plan_for(n, vehicle)
    t0 = time.perf_counter()
    c0 = time.process_time()
    out = steady_state(plan, vehicle=vehicle, n_jobs=n_jobs, on_failure="nan",
                       batch_size=128)
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    return n / wall, 1.0 - out["converged"].mean(), wall, cpu


def main():
    args = [a for a in sys.argv[1:] if not a.startswith("--vehicle")]
    vehicle = None
    for i, a in enumerate(sys.argv):
        if a == "--vehicle":
            vehicle = sys.argv[i + 1]
            args.remove(vehicle)
        elif a.startswith("--vehicle="):
            vehicle = a.split("=", 1)[1]
    n = int(args[0]) if len(args) > 0 else 256
    sim_s = float(args[1]) if len(args) > 1 else 10.0
    model = vehicle_model(vehicle)  # contact table and model built once (not timed)
    print(f"vehicle: {model.name}; load average before: {os.getloadavg()[0]:.1f} on "
          f"{os.cpu_count()} cores")
    for n_jobs in (1, 2):
        rate, fail, wall, cpu = steady(n, n_jobs, vehicle)
        extra = f" ({n / cpu:.1f} per CPU-second of this process)" if n_jobs == 1 else ""
        print(f"steady state, n_jobs={n_jobs}: {n} conditions in {wall:.1f} s wall = "
              f"{rate:.1f} conditions/s{extra}, {100 * fail:.1f} % without a steady state")
    route = load_route("data/routes/ahmad2023_case_study.csv")
    irr = track_irregularities(1000.0, track_class=4, seed=3)
    v = 50.0 / 3.6
    t0 = time.perf_counter()
    c0 = time.process_time()
    loco = model.traction is not None
    df = simulate(route, start_m=5650.0, end_m=5650.0 + v * sim_s + 1.0, speed_m_s=v,
                  notch=8 if loco else 0, coupler_force_n=250e3 if loco else -2e3,
                  irregularities=irr, output_interval_s=0.1, max_time_s=sim_s, model=model)
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    simulated = float(df["time_s"].iloc[-1])
    ratio = simulated / wall
    print(f"time domain: {simulated:.1f} s simulated in {wall:.1f} s wall ({cpu:.1f} s CPU) = "
          f"{ratio:.2f} simulated s per wall s; the case study (~120 s over 1.7 km) -> "
          f"~{120 / ratio:.0f} s of multibody wall time")
    print(f"load average after: {os.getloadavg()[0]:.1f}")
    tg = df.filter(like="tgamma_n_").to_numpy()
    print(f"  Tγ over the run: mean {np.mean(tg):.1f} N, max {np.max(tg):.1f} N; realised "
          f"tractive effort {df['tractive_effort_n'].mean() / 1e3:.1f} kN")


if __name__ == "__main__":
    main()
