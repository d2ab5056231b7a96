"""Command line: ``python -m master <command> ...``.

Commands
--------
run         one passage, monolithic or co-simulated, to CSV
bench       benchmarks that print a table (``bench monolithic``, ``bench cosim``,
            ``bench sweep``, ``bench support``, ``bench hslm``, ``bench axles``)
accuracy    co-simulation versus monolithic reference over algorithms and steps
reproduce   the main job: the reference study through the FMUs, figures and report
sweep       speed sweeps on dask.distributed: resonance diagrams and design checks
fmus        build the FMUs and SSP packages if missing or stale, and list them
synth       write a synthetic measurement campaign with a hidden effect
diagnose    sim-to-real gap diagnosis of a measurement campaign
blind       blind test of the diagnosis on drawn hidden truths

Every vertical quantity written is positive downward.
"""
from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from .errors import SimulationError, VbiError

log = logging.getLogger(__name__)


def _couplings(implicit_only: bool = False) -> tuple[str, ...]:
    """The registered coupling names (:data:`master.cosim.coupling.ALGORITHMS`)."""
    from .cosim.coupling import ALGORITHMS, ImplicitCoupling
    return tuple(name for name, cls in ALGORITHMS.items()
                 if not implicit_only or issubclass(cls, ImplicitCoupling))


def _load_models() -> tuple[str, ...]:
    """The load models, poorest to richest (:data:`vehicle_fmu.LOAD_MODELS`)."""
    from vehicle_fmu import LOAD_MODELS
    return tuple(LOAD_MODELS)


def _add_scenario_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", type=Path, help="TOML scenario file (replaces the preset flags)")
    p.add_argument("--bridge", help="span preset: KO30 or Radunia")
    p.add_argument("--train", help="composition of R and S cars, first letter leading, e.g. "
                                   "RSSR; or HSLM-A1 ... HSLM-A10, or a TOML train file "
                                   "(axle lists: --model mf; co-simulated through "
                                   "AxleLoads.fmu)")
    p.add_argument("--speed-kmh", type=float, help="train speed [km/h]")
    p.add_argument("--model", choices=_load_models(), help="load model")
    p.add_argument("--time-step", type=float, dest="time_step_s",
                   help="Newmark / communication step [s] (default: the preset's)")
    p.add_argument("--contact", choices=("linear", "hertz"),
                   help="wheel-rail contact law: linear spring (default) or Hertz with loss of "
                        "contact (mm, tmo)")


def scenario_from_args(args):
    """The scenario named by ``--scenario FILE`` or by the preset flags."""
    from .scenario import load_scenario, scenario_from_presets
    if args.scenario is not None:
        return load_scenario(args.scenario, speed_kmh=args.speed_kmh, model=args.model,
                             time_step_s=args.time_step_s, contact=getattr(args, "contact", None))
    missing = [f"--{n.replace('_', '-')}" for n in ("bridge", "train", "speed_kmh", "model")
               if getattr(args, n) is None]
    if missing:
        raise VbiError(f"give --scenario FILE or all of the preset flags; missing: {', '.join(missing)}")
    extra = {} if getattr(args, "contact", None) is None else {"contact": args.contact}
    return scenario_from_presets(args.bridge, args.train, args.speed_kmh, args.model,
                                 args.time_step_s, **extra)


def _cmd_run(args) -> int:
    if args.ssp is not None:
        return _cmd_run_ssp(args)
    scenario = scenario_from_args(args)
    if args.solver == "monolithic":
        from .reference.monolithic import run_monolithic
        runner = lambda: run_monolithic(scenario)
    else:
        from .cosim.run import run_cosim
        runner = lambda: run_cosim(scenario, coupling=args.coupling,
                                   rel_tol=args.rel_tol, abs_tol=args.abs_tol,
                                   max_iterations=args.max_iterations,
                                   extrapolation=args.extrapolation, fmu_dir=args.fmu_dir,
                                   record_vehicles=True, **_pass_options(args))
    return _run_to_csv(runner, args.output, scenario.describe())


def _run_to_csv(runner, output: Path | None, label: str) -> int:
    """``runner()``'s record to ``output`` (a failed run's partial record to
    ``<name>.partial.csv``, then the error goes on); prints the coupling summary."""
    try:
        result = runner()
    except SimulationError as exc:
        if exc.partial is not None and output is not None:
            print(f"partial record written to {exc.partial.write_csv(output)}", file=sys.stderr)
        raise
    if output is not None:
        path = result.write_csv(output)
        print(f"wrote {path} ({len(result.time_s)} rows, {label}, "
              f"{result.metadata.get('wall_time_s', float('nan')):.2f} s)")
    summary = result.metadata.get("coupling_summary")
    if summary:
        print(summary)
    return 0


def _pass_options(args) -> dict:
    """Algorithm options of the ``run`` flags; --repeat-unchanged needs an implicit coupling."""
    if not args.repeat_unchanged:
        return {}
    from .cosim.coupling import ALGORITHMS, ImplicitCoupling
    if not issubclass(ALGORITHMS[args.coupling], ImplicitCoupling):
        raise ValueError(f"--repeat-unchanged applies to implicit couplings, not to "
                         f"--coupling {args.coupling}")
    return {"skip_unchanged": False}


def _cmd_run_ssp(args) -> int:
    """``run --ssp FILE``: co-simulate an SSP package or SSD as it stands."""
    from .cosim.run import run_ssp
    options = _pass_options(args)
    return _run_to_csv(lambda: run_ssp(args.ssp, coupling=args.coupling, step_s=args.time_step_s,
                                       rel_tol=args.rel_tol, abs_tol=args.abs_tol,
                                       max_iterations=args.max_iterations,
                                       extrapolation=args.extrapolation, **options),
                       args.output, str(args.ssp))


def _cmd_bench(args) -> int:
    if args.what == "monolithic":
        from .studies.bench_monolithic import bench_monolithic
        print(bench_monolithic(opensees=not args.no_opensees))
    elif args.what == "sweep":
        from .studies.bench_sweep import bench_sweep
        print(bench_sweep())
    elif args.what == "hslm":
        from .studies.bench_sweep import bench_hslm
        print(bench_hslm(args.span, args.line_speed_kmh, args.speed_step_kmh, args.workers,
                         solver=args.solver, coupling=args.coupling, fmu_dir=args.fmu_dir))
    elif args.what == "axles":
        from .studies.bench_axles import bench_axles
        print(bench_axles(args.fmu_dir, repeat=args.repeat))
    elif args.what == "support":
        from .studies.bench_support import bench_support
        print(bench_support(args.fmu_dir))
    else:
        from .studies.bench_cosim import bench_cosim
        print(bench_cosim(repeat=args.repeat))
    return 0


def _cmd_accuracy(args) -> int:
    from .studies.accuracy import accuracy_main
    return accuracy_main(args)


def _cmd_reproduce(args) -> int:
    from .studies.reproduce import reproduce
    report = reproduce(args.output, fmu_dir=args.fmu_dir, workers=args.workers,
                       scheduler=args.scheduler, quick=args.quick, coupling=args.coupling)
    print(f"wrote {report}")
    return 0


def create_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m master", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("-v", "--verbose", action="store_true", help="log at INFO level")
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="simulate one passage")
    _add_scenario_arguments(run)
    run.add_argument("--solver", choices=("monolithic", "cosim"), default="monolithic")
    run.add_argument("--coupling", choices=_couplings(), default="iqn-ils",
                     help="co-simulation coupling algorithm (with --solver cosim)")
    run.add_argument("--rel-tol", type=float, default=1e-10, help="relative interface residual")
    run.add_argument("--abs-tol", type=float, default=1e-12, help="absolute interface residual")
    run.add_argument("--max-iterations", type=int, default=50, help="per communication step")
    run.add_argument("--extrapolation", choices=("zoh", "linear", "quadratic"), default=None,
                     help="input predictor (default: zoh for explicit, linear for implicit "
                          "couplings)")
    run.add_argument("--repeat-unchanged", action="store_true",
                     help="implicit couplings: step every component in every pass, also when "
                          "its inputs did not change (for FMUs whose doStep is not a function "
                          "of their state and inputs)")
    run.add_argument("--fmu-dir", type=Path, default=None,
                     help="folder of the built FMUs for --solver cosim (default: see fmus --help)")
    run.add_argument("--ssp", type=Path, default=None,
                     help="co-simulate this .ssp/.ssd as it stands (instead of a scenario)")
    run.add_argument("-o", "--output", type=Path, help="CSV file to write")
    run.set_defaults(execute=_cmd_run)

    bench = sub.add_parser("bench", help="benchmarks that print a table")
    bench.add_argument("what", choices=("monolithic", "cosim", "sweep", "support", "hslm",
                                        "axles"))
    bench.add_argument("--span", default="KO30",
                       help="span preset or scenario TOML (bench hslm)")
    bench.add_argument("--line-speed-kmh", type=float, default=250.0,
                       help="line speed [km/h]: speeds 144 km/h to 1.2 x it (bench hslm)")
    bench.add_argument("--speed-step-kmh", type=float, default=5.0,
                       help="speed step [km/h] (bench hslm)")
    bench.add_argument("--workers", type=int, default=2,
                       help="local dask worker processes (bench hslm)")
    bench.add_argument("--solver", choices=("monolithic", "cosim"), default="monolithic",
                       help="bench hslm: monolithic, or co-simulated through Bridge.fmu + "
                            "AxleLoads.fmu (then timed beside the monolithic sweep, with the max "
                            "relative difference)")
    bench.add_argument("--coupling", choices=_couplings(), default="iqn-ils",
                       help="co-simulation coupling (bench hslm --solver cosim)")
    bench.add_argument("--fmu-dir", default=None,
                       help="FMU folder (bench support, bench axles, bench hslm --solver cosim; "
                            "default: see fmus --help)")
    bench.add_argument("--no-opensees", action="store_true",
                       help="skip the OpenSees comparison (bench monolithic)")
    bench.add_argument("--repeat", type=int, default=3,
                       help="runs per entry; the best wall time is reported (bench cosim, "
                            "bench axles)")
    bench.set_defaults(execute=_cmd_bench)

    acc = sub.add_parser("accuracy", help="co-simulation versus monolithic accuracy table")
    acc.add_argument("-o", "--output", type=Path, default=Path("results/accuracy"))
    acc.add_argument("--quick", action="store_true",
                     help="one car, short free vibration, three step sizes (smoke run)")
    acc.add_argument("--fmu-dir", type=Path, default=None,
                     help="folder of the built FMUs (default: see fmus --help)")
    acc.add_argument("--models", default=None,
                     help="comma list of load models to run (default: all; e.g. mb)")
    acc.add_argument("--workers", type=int, default=None,
                     help="worker processes (default: up to 2)")
    acc.add_argument("--scheduler", default=None,
                     help="address of an existing dask scheduler (vbi-cosim installed on every "
                          "node); 'serial' runs in this process")
    acc.set_defaults(execute=_cmd_accuracy)

    rep = sub.add_parser("reproduce", help="the reference study through the FMUs, with report")
    rep.add_argument("-o", "--output", type=Path, default=Path("results"))
    rep.add_argument("--fmu-dir", type=Path, default=None,
                     help="where the built FMUs are (built if missing or stale; default: see fmus --help)")
    rep.add_argument("--workers", type=int, default=2, help="local dask worker processes")
    rep.add_argument("--scheduler", default=None,
                     help="address of an existing dask scheduler (vbi-cosim installed on every "
                          "node); 'serial' runs in this process")
    rep.add_argument("--coupling", choices=_couplings(implicit_only=True), default="iqn-ils",
                     help="implicit coupling of the co-simulation runs")
    rep.add_argument("--quick", action="store_true",
                     help="shortened variant (two models, short free vibration): a smoke run")
    rep.set_defaults(execute=_cmd_reproduce)

    from .studies.sweep import add_sweep_parser
    add_sweep_parser(sub)

    from .cosim.fmus import add_fmus_parser
    add_fmus_parser(sub)

    from .diagnosis.commands import add_diagnosis_parsers
    add_diagnosis_parsers(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = create_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        return args.execute(args)
    except VbiError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except (ValueError, ArithmeticError) as exc:  # model errors name the parameter and value
        print(f"error: {exc}", file=sys.stderr)
        return 2
