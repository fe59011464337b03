"""Benchmark of the surrogate: inference and generation rates (conditions per second).

Run by hand: ``python bench/surrogate.py [--vehicle NAME] [--model PATH] [--n 1000000]
[--n-generate 200] [--busy K] [--threads N]``.
Prints the inference rate of the shipped (or given) model of the vehicle (default the
locomotive; ``--vehicle wagon_ore_92t`` the wagon's), end to end (validation, features,
all ensemble members, domain flags, the output table), with the torch threads of railtwin's
policy (:func:`surrogate.model.torch_threads`; ``--threads`` sets ``RAILTWIN_TORCH_THREADS``),
and the generation rate of ``physics.tgamma`` (of the vehicle) through
:func:`surrogate.generate.generate` with 2 local processes and in a single process.
``--busy K`` runs K busy-loop processes (``python -c 'while True: pass'``) during the
measurement: a machine whose other cores are busy, as on a shared server.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# This file is named like the package: keep its folder off the import path.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import numpy as np  # noqa: E402

from physics.conditions import COLUMNS  # noqa: E402
from surrogate.doe import sobol_plan  # noqa: E402
from surrogate.generate import generate  # noqa: E402
from surrogate.model import load_model  # noqa: E402


def inference_rate(model, n: int, repeats: int = 3) -> float:
    plan = sobol_plan(min(n, 65536), seed=123, vehicle=model.vehicle_)[list(COLUMNS)]
    reps = int(np.ceil(n / len(plan)))
    conditions = plan.loc[np.tile(plan.index.to_numpy(), reps)[:n]].reset_index(drop=True)
    model.predict(conditions.iloc[:10000])  # warm-up
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        model.predict(conditions)
        best = min(best, time.perf_counter() - t0)
    return n / best


def generation_rate(n: int, n_jobs: int, chunk_size: int,
                    vehicle=None) -> tuple[float, int]:
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        report = generate(plan=sobol_plan(n, seed=321, vehicle=vehicle), out_dir=tmp,
                          chunk_size=chunk_size, n_jobs=n_jobs, vehicle=vehicle)
        return n / (time.perf_counter() - t0), report["n_failed"]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vehicle", default=None,
                        help="vehicle (default the locomotive; e.g. wagon_ore_92t)")
    parser.add_argument("--model", default=None,
                        help="model path (default: the vehicle's shipped model)")
    parser.add_argument("--n", type=int, default=1_000_000, help="inference conditions")
    parser.add_argument("--n-generate", type=int, default=200, help="generated conditions")
    parser.add_argument("--chunk-size", type=int, default=25)
    parser.add_argument("--skip-generation", action="store_true")
    parser.add_argument("--busy", type=int, default=0,
                        help="busy-loop processes running during the measurement")
    parser.add_argument("--threads", type=int, default=None,
                        help="torch threads (sets RAILTWIN_TORCH_THREADS; default: the policy)")
    args = parser.parse_args()
    if args.threads is not None:
        os.environ["RAILTWIN_TORCH_THREADS"] = str(args.threads)
    import torch

    model = load_model(args.model, vehicle=args.vehicle)
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
            for _ in range(args.busy)]
    try:
        time.sleep(0.5 if busy else 0.0)
        rate = inference_rate(model, args.n)
    finally:
        for p in busy:
            p.kill()
            p.wait()
    print(f"inference: {rate:,.0f} conditions/s ({model.vehicle_.name}, {args.n:,} conditions, "
          f"{model.n_members} members, hidden {tuple(model.hidden)}, "
          f"{torch.get_num_threads()} torch thread(s), OMP_WAIT_POLICY="
          f"{os.environ.get('OMP_WAIT_POLICY', 'unset')}, {args.busy} busy process(es), "
          f"load average {os.getloadavg()[0]:.2f})")
    if args.skip_generation:
        return
    for jobs in (2, 1):
        gen, failed = generation_rate(args.n_generate, jobs, args.chunk_size,
                                      model.vehicle_)
        print(f"generation: {gen:,.1f} conditions/s ({model.vehicle_.name}, "
              f"{args.n_generate} conditions, "
              f"n_jobs={jobs}, chunk {args.chunk_size}, {failed} failed; includes "
              f"process start-up)")


if __name__ == "__main__":
    main()
