"""The ``railtwin`` command: one entry point, a sub-command per job.

Library code never prints; this edge turns progress callbacks into tqdm bars, an
:class:`~physics.errors.InputError` (bad input) into one line on stderr with exit status 2
and a :class:`~physics.errors.SolverError` (the computation failed: no steady state, a
diverged time step) into one line with exit status 1.
"""

from __future__ import annotations

import argparse
import logging
import sys
from contextlib import contextmanager
from pathlib import Path

from physics.errors import InputError, SolverError


@contextmanager
def progress_bar(desc: str, enabled: bool = True):
    """Yield a callback ``(done, total)`` that drives a tqdm bar (or nothing when disabled)."""
    if not enabled:
        yield None
        return
    from tqdm import tqdm

    bar = tqdm(desc=desc, total=1.0, unit="", bar_format="{l_bar}{bar}| {elapsed}<{remaining}",
               file=sys.stderr, leave=False)

    def update(done, total):
        total = float(total) if total else 1.0
        bar.total = total
        bar.n = min(float(done), total)
        bar.refresh()

    try:
        yield update
    finally:
        bar.close()


def _cmd_simulate(args) -> int:
    out = Path(args.out)
    with progress_bar(f"simulate {args.mode}", not args.quiet) as cb:
        if args.mode == "lts":
            from physics.longitudinal import simulate_scenario_to_dir

            summary = simulate_scenario_to_dir(args.scenario, out, on_progress=cb)
        else:
            from physics.cosim import simulate_scenario_to_dir

            extra = {} if args.feedback is None else {"feedback": args.feedback}
            summary = simulate_scenario_to_dir(args.scenario, args.mode, out,
                                               exchange_interval_s=args.exchange_interval,
                                               on_progress=cb, **extra)
    print(f"{args.mode}: wrote {out} (wall time {summary.get('wall_time_s', float('nan')):.1f} s)")
    return 0


def _cmd_generate(args) -> int:
    from surrogate.generate import generate

    with progress_bar("generate", not args.quiet) as cb:
        report = generate(plan=args.plan, out_dir=args.out, chunk_size=args.chunk_size,
                          n_jobs=args.jobs, scheduler=args.scheduler, n_conditions=args.n,
                          seed=args.seed, on_progress=cb, replace=args.replace,
                          vehicle=args.vehicle)
    rate = report["conditions_per_s"]
    print(f"generate: {report['n_ok']} conditions ok, {report['n_failed']} failed, "
          f"vehicle {report['vehicle']}, in {args.out}"
          + (" (replaced the set it held)" if report["replaced"] else "")
          + (f"; {report['n_computed']} computed at {rate:.1f} conditions/s" if rate else ""))
    return 0


def _cmd_train(args) -> int:
    from surrogate.train import train

    hidden = _layer_widths(args.hidden)
    with progress_bar("train", not args.quiet) as cb:
        report = train(data=args.data, out=args.out, n_members=args.members, seed=args.seed,
                       max_epochs=args.epochs, on_progress=cb, baseline=not args.no_baseline,
                       hidden=hidden)
    print(f"train: {report['vehicle']} model written to {report['path']} in "
          f"{report['training_time_s']:.0f} s; worst test R2 {report['worst_r2']:.4f}, worst "
          f"MAE {report['worst_mae_n']:.2f} N, premium regime agreement "
          f"{100 * report['regime_agreement']:.1f} %")
    return 0


def _layer_widths(text: str) -> tuple:
    """``"128,128,128"`` -> (128, 128, 128); bad text is an InputError on ``--hidden``."""
    try:
        widths = tuple(int(w) for w in str(text).split(","))
    except ValueError:
        widths = ()
    if not widths or any(w < 1 for w in widths):
        raise InputError(f"must be comma-separated positive layer widths, got {text!r}",
                         field="hidden")
    return widths


def _scan_settings(args):
    from surrogate.scan import GrindingSettings, ScanSettings

    grinding = GrindingSettings(horizon_mgt=args.horizon_mgt, horizon_years=args.horizon_years,
                                min_site_m=args.min_site_m, bridge_gap_m=args.bridge_gap_m)
    return ScanSettings(rail_grade=args.rail_grade, segment_m=args.segment_m,
                        samples_per_segment=args.samples_per_segment, start_m=args.start_m,
                        end_m=args.end_m, direction=args.direction,
                        friction_coefficient=args.friction, driver=args.driver,
                        traffic_mgt_per_year=args.traffic_mgt_per_year, as_of=args.as_of,
                        wagon_fraction=args.wagon_fraction, grinding=grinding,
                        vehicle_models={"locomotive": "surrogate",
                                        "wagon": _WAGON_MODELS[args.wagon_model]})


#: ``--wagon-model`` choices -> ScanSettings.vehicle_models names.
_WAGON_MODELS = {"auto": "auto", "surrogate": "surrogate", "fraction": "locomotive_fraction"}


def _print_scan(summary, out) -> None:
    tot = summary["totals"]
    heavy = [v["min_mgt_to_heavy"] for v in tot.values() if v["min_mgt_to_heavy"] is not None]
    ood = summary["out_of_domain"]
    g = summary["grinding"]
    wm = summary.get("wagon_model") or {}
    print(f"scan: {summary['route']['length_km']:.1f} km, {summary['segments']} segments x 2 "
          f"rails -> {out}")
    if wm.get("name") == "surrogate":
        print(f"  wagons: their own surrogate ({wm.get('vehicle')}, {wm.get('path')}"
              + (", STALE: trained on another physics" if wm.get("stale") else "") + ")")
    elif wm.get("name") == "locomotive_fraction":
        print(f"  wagons: {wm['fraction']:g} x vehicle {wm['reference_vehicle']}'s damage per "
              "axle pass (the paper's rule)")
    for rail, v in tot.items():
        c = v["severity_counts"]
        print(f"  {rail:5s} rail: peak {v['peak_rcf_per_100mgt'] * 1e6:.2f}e-6 per 100 MGT at "
              f"{v['peak_start_m']:.0f} m; segments heavy {c['heavy']}, severe {c['severe']}"
              + (f"; locomotives' share of the RCF {100 * v['locomotive_share_of_rcf']:.0f} %"
                 if v.get("locomotive_share_of_rcf") is not None else ""))
    print(f"  first heavy RCF after {min(heavy):.1f} MGT" if heavy
          else "  no segment reaches heavy RCF")
    print(f"  grinding plan: {g['sites']} site(s), {g['length_m'] / 1e3:.2f} km within "
          f"{g['horizon_mgt']:g} MGT")
    if ood["segments"]:
        print(f"  outside the surrogate's domain: {ood['segments']} segment(s), "
              f"{100 * ood['share']:.1f} % of the samples (see summary.json)")


def _cmd_scan(args) -> int:
    from surrogate.scan import scan_network, scan_to_dir

    settings = _scan_settings(args)
    out = Path(args.out)
    if len(args.routes) == 1 and args.scheduler is None:
        with progress_bar("scan", not args.quiet) as cb:
            summary = scan_to_dir(args.routes[0], out, train_path=args.train,
                                  model_path=args.model, settings=settings,
                                  initial_damage_path=args.initial_damage, on_progress=cb,
                                  vehicle_model_paths=args.wagon_surrogate)
        _print_scan(summary, out)
        return 0
    for name in ("start_m", "end_m", "initial_damage"):
        if getattr(args, name) is not None:
            raise InputError("applies to a single route only", field=name.replace("_", "-"))
    with progress_bar("scan routes", not args.quiet) as cb:
        net = scan_network(args.routes, out, train_path=args.train, model_path=args.model,
                           settings=settings, n_jobs=args.jobs, scheduler=args.scheduler,
                           on_progress=cb, vehicle_model_paths=args.wagon_surrogate)
    print(f"scan: {len(net['routes'])} routes -> {out} (one folder each)")
    for r in net["routes"]:
        print(f"  {r['folder']}: {r['length_km']:.1f} km, {r['grinding_sites']} grinding "
              "site(s)")
    return 0


def add_db_option(parser: argparse.ArgumentParser) -> None:
    """The shared ``--db URL`` option of the commands that use the store."""
    parser.add_argument("--db", default=None, metavar="URL",
                        help="store: SQLAlchemy URL (sqlite:///FILE, "
                             "postgresql+psycopg://user@host:port/db) or a SQLite file "
                             "(default: $RAILTWIN_DB, else ~/.local/share/railtwin/railtwin.db)")


def _cmd_ingest(args) -> int:
    from surrogate.ingest import ingest
    from surrogate.store import display_url, open_store

    with open_store(args.db) as store:
        print(f"ingest: store {display_url(store.url)}")
        for path in args.files:
            r = ingest(args.kind, path, store=store, route_file=args.route)
            print(f"ingest {r.kind}: {r.file}: {r.n_records} records, {r.n_new} new, "
                  f"{r.n_existing} already stored ({r.wall_s:.2f} s)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="railtwin", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress details")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("simulate", help="run the physics stack on a scenario (LTS, AS, DS, DT)")
    p.add_argument("--scenario", required=True, help="scenario TOML (data/scenarios/...)")
    p.add_argument("--mode", required=True, choices=["lts", "as", "ds", "dt"],
                   help="lts: train only; as/ds/dt: with the locomotive multibody model")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--exchange-interval", type=float, default=None,
                   help="co-simulation macro step [s] (default from the scenario)")
    p.add_argument("--feedback", choices=["locomotives", "lead"], default=None,
                   help="DT: realised/demanded effort ratio to all locomotives, or the realised "
                        "effort to the lead only (default from the scenario)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser("generate", help="run physics.tgamma over a design of experiments")
    p.add_argument("--plan", default=None, help="plan CSV/Parquet (default: a new Sobol plan)")
    p.add_argument("--n", type=int, default=5000, help="conditions in a new plan")
    p.add_argument("--seed", type=int, default=0, help="seed of a new plan")
    p.add_argument("--vehicle", default=None, metavar="NAME",
                   help="vehicle of physics.tgamma (data/vehicles/NAME_multibody.toml, e.g. "
                        "wagon_ore_92t; default the locomotive): its outputs, its design "
                        "space for a new plan (data/doe/design_space.toml), notch 0 for a "
                        "wagon")
    p.add_argument("--out", required=True, help="output folder of Parquet chunks")
    p.add_argument("--chunk-size", type=int, default=100, help="conditions per chunk")
    p.add_argument("--jobs", type=int, default=-1, help="local processes (-1 = all cores)")
    p.add_argument("--scheduler", default=None, help="Dask scheduler address (tcp://host:port)")
    p.add_argument("--replace", action="store_true",
                   help="replace a folder holding another training set (other plan, chunk size "
                        "or physics): the new set is built beside it and swapped in when "
                        "complete; without it such a folder is refused")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_generate)

    p = sub.add_parser("train", help="train the surrogate ensemble on generated data")
    p.add_argument("--data", required=True, help="folder of generated Parquet chunks (its "
                                                 "vehicle, recorded by generate, is the "
                                                 "model's)")
    p.add_argument("--out", required=True, help="model path (writes .pt and .json)")
    p.add_argument("--members", type=int, default=5, help="ensemble members")
    p.add_argument("--epochs", type=int, default=400, help="maximum epochs per member")
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument("--hidden", default="128,128,128", metavar="W,W,...",
                   help="widths of the hidden layers (default 128,128,128)")
    p.add_argument("--no-baseline", action="store_true",
                   help="skip the scikit-learn baseline (faster; the sidecar then has none)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_train)

    p = sub.add_parser("scan", help="route scan: RCF per 40 m and rail for the whole train, "
                                    "MGT to heavy RCF, grinding plan",
                       description="Scan one or more routes: the whole train runs each route "
                                   "(LTS), every locomotive gets Tγ per wheel from the "
                                   "surrogate, every wagon from its own surrogate when one is "
                                   "shipped (else the paper's 90 % rule; --wagon-model); "
                                   "writes "
                                   "segments.csv/.parquet, grinding_plan.csv, summary.json and "
                                   "rcf_along_route.png.")
    p.add_argument("routes", nargs="+", metavar="ROUTE.csv", help="route file(s)")
    p.add_argument("--out", required=True, help="output folder (one sub-folder per route "
                                                "when several are given)")
    p.add_argument("--train", default=None, help="train TOML (default: the paper's "
                                                 "164-vehicle train)")
    p.add_argument("--model", default=None, help="surrogate model path (default: the "
                                                 "shipped model)")
    p.add_argument("--rail-grade", default="premium", choices=["premium", "normal"],
                   help="rail grade of the damage function and Table 1 (default premium)")
    p.add_argument("--friction", type=float, default=None, metavar="MU",
                   help="peak wheel-rail friction along the route (default: the route's "
                        "friction_coefficient column, else 0.44)")
    p.add_argument("--traffic-mgt-per-year", type=float, default=None, metavar="X",
                   help="traffic [MGT/year]: gives dates to light/medium/heavy RCF")
    p.add_argument("--as-of", default=None, metavar="YYYY-MM-DD",
                   help="date of the initial damage state (default today)")
    p.add_argument("--initial-damage", default=None, metavar="CSV",
                   help="Miner damage already on the rails: start_m,end_m,rail,damage")
    p.add_argument("--segment-m", type=float, default=40.0, help="segment length [m]")
    p.add_argument("--samples-per-segment", type=int, default=1,
                   help="condition samples per segment and vehicle (default 1)")
    p.add_argument("--start-m", type=float, default=None, help="first chainage scanned [m]")
    p.add_argument("--end-m", type=float, default=None, help="last chainage scanned [m]")
    p.add_argument("--direction", choices=["forward", "reverse"], default="forward",
                   help="reverse: the train runs from the far end (outputs keep the route "
                        "file's chainage and rails)")
    p.add_argument("--driver", choices=["speed_limit", "train"], default="speed_limit",
                   help="speed_limit: follow the route's limits (default); train: the train "
                        "file's driver")
    p.add_argument("--wagon-model", choices=list(_WAGON_MODELS), default="auto",
                   help="wagons' damage: surrogate = the wagon type's own surrogate "
                        "(models/tgamma_<type>, or --wagon-surrogate); fraction = the paper's "
                        "rule, --wagon-fraction x the lead locomotive's; auto (default) = the "
                        "surrogate when there is one, else the rule")
    p.add_argument("--wagon-surrogate", action="append", default=None, metavar="PATH",
                   help="a wagon type's surrogate model (its sidecar names the vehicle; "
                        "repeatable; default the shipped models/tgamma_<type>)")
    p.add_argument("--wagon-fraction", type=float, default=0.9,
                   help="with the paper's rule: wagon damage as a fraction of the lead "
                        "locomotive's per axle pass (0.9)")
    p.add_argument("--horizon-mgt", type=float, default=None,
                   help="grinding plan: sites reaching heavy RCF within this traffic [MGT] "
                        "(default 50)")
    p.add_argument("--horizon-years", type=float, default=None,
                   help="grinding plan horizon in years (needs --traffic-mgt-per-year)")
    p.add_argument("--min-site-m", type=float, default=200.0, help="shortest grinding site [m]")
    p.add_argument("--bridge-gap-m", type=float, default=120.0,
                   help="merge grinding sites closer than this [m]")
    p.add_argument("--jobs", type=int, default=-1,
                   help="local processes for several routes (-1 = all cores)")
    p.add_argument("--scheduler", default=None, help="Dask scheduler address (tcp://host:port)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_scan)

    p = sub.add_parser("ingest", help="store field records: grinding, inspections, traffic, "
                                      "runs (formats: data/field/README.md)")
    p.add_argument("kind", choices=["grinding", "inspections", "traffic", "runs"],
                   help="what the files hold")
    p.add_argument("files", nargs="+", metavar="FILE",
                   help="CSV file(s); each is validated whole and stored in one transaction")
    p.add_argument("--route", default=None, metavar="ROUTE.csv",
                   help="route file to store and use for records naming its stem")
    add_db_option(p)
    p.set_defaults(func=_cmd_ingest)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        return int(args.func(args) or 0)
    except InputError as exc:
        print(f"railtwin: {exc}", file=sys.stderr)
        return 2
    except SolverError as exc:
        print(f"railtwin: computation failed: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
