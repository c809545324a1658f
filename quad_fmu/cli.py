"""The ``quad-fmu`` command: build the FMUs, co-simulate scenarios, inspect FMUs, bench.

``list`` needs only the library; ``build``, ``simulate`` and ``info`` need the
``fmi`` extra (and ``simulate`` matplotlib, the ``plot`` extra, unless
``--no-plots``); ``bench`` runs from a source checkout (``bench/`` is not
installed with the package). A missing extra is one line naming it.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from .errors import QuadFmuError
from .fmi.errors import require
from .metrics import run_summary


class _Parser(argparse.ArgumentParser):
    """argparse that reports a bad command line as one line, without the usage dump."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n")


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be positive and finite, got {text!r}")
    return value


def _count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text!r}")
    return value


def _ensure_fmus(fmu_dir: Path, kind: str = "native") -> tuple[Path, Path]:
    """The FMUs of a kind under the build folder fmu_dir, built if missing or stale
    (the build's progress on stderr)."""
    from .fmi.build import ensure
    return ensure(fmu_dir, kind, lambda msg: print(msg, file=sys.stderr))


def cmd_build(args) -> int:
    require("pythonfmu", "fmi", "quad-fmu build")
    require("fmpy", "fmi", "quad-fmu build")
    require("ziglang", "fmi", "quad-fmu build (the native FMUs)")
    from .fmi.build import FMU_KINDS, build, fmu_folder
    from .fmi.ssp import SSP_FILE, write_quadrotor_ssp
    for kind in FMU_KINDS:
        paths = build(Path(args.out), kind)
        for path in paths.values():
            print(path)
        print(write_quadrotor_ssp(paths, fmu_folder(args.out, kind) / SSP_FILE))
    return 0


def _controller_options(sc, args):
    """The scenario with the --variant, --vehicle and --reference-derivatives of the
    command line."""
    from .scenarios import on_vehicle, with_variant
    if args.variant:
        sc = with_variant(sc, args.variant)
    if args.vehicle:
        sc = on_vehicle(sc, args.vehicle)
    if args.reference_derivatives:
        if not sc.feedforward:
            raise QuadFmuError("--reference-derivatives feeds the controller's reference "
                               "feedforward, which is off: add a --variant (tuned, ...)")
        sc = sc.with_overrides(reference_derivatives=True)
    return sc


def cmd_export_ssp(args) -> int:
    require("fmpy", "fmi", "quad-fmu export-ssp")
    from .scenarios import scenario
    from .fmi.ssp import write_quadrotor_ssp
    sc = _controller_options(scenario(args.scenario), args)
    from .fmi.build import fmu_folder
    plant_fmu, ctrl_fmu = _ensure_fmus(Path(args.fmu_dir), args.fmus)
    out = Path(args.out) if args.out else \
        fmu_folder(args.fmu_dir, args.fmus) / f"QuadrotorRHC-{sc.name}.ssp"
    print(write_quadrotor_ssp({"plant": plant_fmu, "controller": ctrl_fmu}, out, sc,
                              algorithm=args.algorithm))
    return 0


def _replacements(items: list[str]) -> dict:
    out = {}
    for item in items:
        key, sep, path = item.partition("=")
        if not sep or not key or not path:
            raise QuadFmuError(f"--replace takes NAME=FILE.fmu (a component name or a role: "
                               f"plant, controller), got {item!r}")
        out[key] = Path(path)
    return out


def _run_failed(exc, csv_path) -> int:
    """Report an interrupted or failed run (its rows are kept in csv_path); the exit code."""
    from .fmi.errors import CosimInterrupted
    if isinstance(exc, CosimInterrupted):
        print(f"quad-fmu: {exc}", file=sys.stderr)
        return 130
    kept = 0 if exc.result is None else len(exc.result)
    print(f"quad-fmu: error: {exc} ({kept} rows kept in {csv_path})", file=sys.stderr)
    return 1


def _simulate_ssp(args) -> int:
    from .scenarios import scenario
    from .fmi.errors import CosimError
    from .fmi.system import SystemSimulation
    if args.model or args.fault or args.variant or args.reference_derivatives:
        raise QuadFmuError("--model, --fault, --variant and --reference-derivatives change "
                           "the FMUs' parameters or the master; with --ssp the parameters "
                           "are the SSP's (export another SSP)")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    csv_path = out / "results.csv"
    with SystemSimulation(Path(args.ssp), replace=_replacements(args.replace),
                          validate=True) as sim:
        for warning in sim.warnings:
            print(f"quad-fmu: warning: {warning}", file=sys.stderr)
        name = args.scenario or sim.spec.scenario
        sc = None if name is None else scenario(name)
        try:
            run = sim.run(stop=args.stop, step_size=args.delta, algorithm=args.algorithm,
                          scenario=sc, record_every=args.record_every, csv_path=csv_path)
        except CosimError as exc:            # CosimInterrupted too
            return _run_failed(exc, csv_path)
    print(f"{args.ssp}: {len(sim.order)} components ({', '.join(sim.order)}), "
          f"{run.algorithm}, step {run.step_size:g} s, {run.steps} steps, "
          f"wall time {run.wall_time:.3f} s, real-time factor {run.real_time_factor:.1f}")
    files = ["results.csv"]
    if run.quadrotor and sc is not None:
        sc = sc.with_overrides(delta=run.step_size,
                               stop=args.stop or sim.spec.stop_time, algorithm=run.algorithm)
        summary = run_summary(run.result, sc, run)
        (out / "metrics.json").write_text(json.dumps(summary, indent=2) + "\n")
        files.append("metrics.json")
        if not args.no_plots:
            from .plots import plot_inputs, plot_outputs, plot_path
            title = f"{Path(args.ssp).name}: {sc.name}, {run.algorithm}"
            plot_outputs(run.result, out / "outputs.png", title)
            plot_inputs(run.result, out / "inputs.png", title)
            plot_path(run.result, out / "path3d.png", title)
            files += ["outputs.png", "inputs.png", "path3d.png"]
        _print_summary(summary)
    print(f"results in {out}/: {', '.join(files)}")
    return 0


def cmd_list(args) -> int:
    from .params import VEHICLES
    from .scenarios import FAULTS, SCENARIOS, VARIANT_DESCRIPTIONS
    width = max(len(n) for n in (*SCENARIOS, *FAULTS, *VARIANT_DESCRIPTIONS,
                                 "variant (--variant)", "vehicle (--vehicle)"))
    print(f"{'scenario':<{width}}  model  delta   stop  description")
    for s in SCENARIOS.values():
        print(f"{s.name:<{width}}  {s.model:<5}  {s.delta:<5g}  {s.stop:>4g}  {s.description}")
    print(f"\n{'fault (--fault)':<{width}}  description")
    for name, fault in FAULTS.items():
        print(f"{name:<{width}}  {fault.description}")
    print(f"\n{'variant (--variant)':<{width}}  description")
    for name, text in VARIANT_DESCRIPTIONS.items():
        print(f"{name:<{width}}  {text}")
    print(f"\n{'vehicle (--vehicle)':<{width}}  m [kg]  w_max [rad/s]  tau_motor [s]  frame  "
          f"flown")
    for name, v in VEHICLES.items():
        print(f"{name:<{width}}  {v.params.m:<6g}  {v.params.max_rotor_speed:<13.0f}  "
              f"{v.tau_motor:<13g}  {v.frame:<5}  "
              + ("with rotor limits and motor lag" if v.real else "as the scenario says"))
    print("(sources: docs/model-and-algorithm.md, vehicle presets; quad_fmu.params.VEHICLES)")
    return 0


def cmd_info(args) -> int:
    read_model_description = require("fmpy", "fmi", "quad-fmu info").read_model_description
    path = Path(args.fmu)
    if not path.is_file():
        raise QuadFmuError(f"{path}: no such FMU file")
    try:
        md = read_model_description(str(path))
    except Exception as exc:
        raise QuadFmuError(f"{path}: not a readable FMU: {exc}") from None
    print(f"{md.modelName} (FMI {md.fmiVersion}, "
          f"{'co-simulation' if md.coSimulation else 'model exchange'}): {md.description}")
    if md.defaultExperiment is not None:
        de = md.defaultExperiment
        print(f"default experiment: start {de.startTime}, stop {de.stopTime}, "
              f"step {de.stepSize}")
    rows = [("name", "causality", "type", "unit", "start", "description")]
    for v in md.modelVariables:
        unit = v.unit or (v.declaredType.unit if v.declaredType is not None else "") or ""
        rows.append((v.name, v.causality, v.type, unit,
                     "" if v.start is None else str(v.start), v.description or ""))
    widths = [max(len(r[i]) for r in rows) for i in range(5)]
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r[:5], widths)) + "  " + r[5])
    return 0


def cmd_variables(args) -> int:
    from .fmi.slaves.variables import VARIABLES, markdown_table
    for role in ([args.role] if args.role else list(VARIABLES)):
        print(markdown_table(VARIABLES[role]), end="")
    return 0


def _print_summary(s: dict) -> None:
    print(f"scenario {s['scenario']}  model {s['model']}  algorithm {s['algorithm']}  "
          f"delta {s['delta']:g} s  {s['steps']} steps")
    print(f"{'output':<7}{'RMSE':>10}{'max error':>12}")
    for name, value in s["rmse"].items():
        print(f"{name:<7}{value:>10.4g}{s['max_error'][name]:>12.4g}")
    for step, ts in s["settling_time"].items():
        print(f"settling {step}: {'not settled' if ts is None else f'{ts:.2f} s'}")
    print(f"held steps {s['held_steps']}, saturated steps {s['saturated_steps']}, "
          f"diverged {'yes' if s['diverged'] else 'no'}")
    print(f"wall time {s['wall_time_s']:.3f} s (FMU loading {s['load_time_s']:.3f} s), "
          f"real-time factor {s['real_time_factor']:.1f}")


def cmd_simulate(args) -> int:
    from .scenarios import scenario, with_fault
    if not args.no_plots:
        require("matplotlib", "plot", "quad-fmu simulate's figures (or pass --no-plots)")
    require("fmpy", "fmi", "quad-fmu simulate")
    from .plots import plot_inputs, plot_outputs, plot_path
    from .fmi.errors import CosimError
    from .fmi.master import cosimulate
    if args.ssp is not None:
        return _simulate_ssp(args)
    if args.replace:
        raise QuadFmuError("--replace needs --ssp")
    sc = scenario(args.scenario or "vcca2015-fig3").with_overrides(model=args.model, delta=args.delta,
                                                stop=args.stop, algorithm=args.algorithm)
    sc = _controller_options(sc, args)
    for fault in args.fault:
        sc = with_fault(sc, fault)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    plant_fmu, ctrl_fmu = _ensure_fmus(Path(args.fmu_dir), args.fmus)
    csv_path = out / "results.csv"
    try:
        run = cosimulate(sc, plant_fmu, ctrl_fmu, csv_path=csv_path,
                         record_every=args.record_every)
    except CosimError as exc:            # CosimInterrupted too
        return _run_failed(exc, csv_path)
    summary = run_summary(run.result, sc, run, args.fmus, args.variant)
    (out / "metrics.json").write_text(json.dumps(summary, indent=2) + "\n")
    title = (f"{sc.name}{'' if args.variant is None else ' (' + args.variant + ')'}: "
             f"{sc.model}, delta = {sc.delta:g} s, {run.algorithm}")
    if not args.no_plots:
        plot_outputs(run.result, out / "outputs.png", title)
        plot_inputs(run.result, out / "inputs.png", title)
        plot_path(run.result, out / "path3d.png", title)
    _print_summary(summary)
    print(f"results in {out}/: results.csv, metrics.json"
          + ("" if args.no_plots else ", outputs.png, inputs.png, path3d.png"))
    return 0


def cmd_sweep(args) -> int:
    from .sweep import load_spec, plot_sweep, run_sweep
    from .sweep.results import read_results
    spec = load_spec(args.spec, in_process=True if args.in_process else None, fmus=args.fmus)
    if not args.no_plots:
        require("matplotlib", "plot", "quad-fmu sweep's figures (or pass --no-plots)")
    require("pyarrow", "sweep", "quad-fmu sweep")
    if not spec.in_process:
        require("fmpy", "fmi", "quad-fmu sweep through the FMUs (or pass --in-process)")
    out = Path(args.out) if args.out else Path("out") / "sweep" / spec.name
    runs = spec.runs()
    where = (f"the cluster at {args.scheduler}" if args.scheduler else "this process"
             if args.workers == 0 else f"{args.workers or 'one worker a core'} local workers")
    print(f"sweep {spec.name}: {len(runs)} runs of {spec.scenario} ({spec.runner}) on {where}"
          f" -> {out}/", file=sys.stderr)
    outcome = run_sweep(spec, out, workers=args.workers, scheduler=args.scheduler,
                        resume=args.resume, fmu_dir=args.fmu_dir, limit=args.limit)
    figures = [] if args.no_plots else plot_sweep(read_results(out), spec, out)
    print(f"{outcome.ran} runs in {outcome.elapsed_s:.1f} s ({outcome.runs_per_s:.2f} runs/s, "
          f"{outcome.workers} workers, {outcome.tasks} tasks of {outcome.batch_size}); "
          f"{outcome.skipped} already done; {outcome.errors} failed, {outcome.lost} lost"
          + (f"; scheduling overhead {100 * outcome.overhead_fraction:.1f} %"
             if outcome.ran else ""))
    print(f"results in {out}/: results.parquet, results.csv, sweep.json"
          + "".join(f", {p.name}" for p in figures))
    if outcome.interrupted:
        print(f"quad-fmu: sweep not finished: {outcome.skipped + outcome.ran} of "
              f"{outcome.planned} runs done; finish it with --resume", file=sys.stderr)
        return 130
    return 0


def cmd_bench(args) -> int:
    """``python -m bench`` of the source checkout this package runs from (the bench is
    not installed with the package)."""
    import importlib
    checkout = Path(__file__).resolve().parents[1]
    if not (checkout / "bench" / "__main__.py").is_file():
        raise QuadFmuError(f"quad-fmu bench runs from a source checkout: no bench/ beside "
                           f"the package in {checkout} (the bench is not installed)")
    if str(checkout) not in sys.path:
        sys.path.insert(0, str(checkout))
    argv = ["--out", args.out, "--fmu-dir", args.fmu_dir] + (["--quick"] if args.quick else [])
    if args.report is not None:
        argv += ["--report", args.report]
    return importlib.import_module("bench.__main__").main(argv, prog="quad-fmu bench")


def _add_controller_options(p) -> None:
    from .params import VEHICLES
    from .scenarios import VARIANTS
    p.add_argument("--variant", choices=list(VARIANTS), help="the controller's additions "
                   "beyond the paper: tuned = every addition with the tuned weights (the "
                   "bench's RHC tuned); see `quad-fmu list`")
    p.add_argument("--vehicle", choices=list(VEHICLES), help="fly the scenario with this "
                   "vehicle preset (a real one with rotor limits at its w_max and its motor "
                   "lag); see `quad-fmu list`")
    p.add_argument("--reference-derivatives", action="store_true", help="with a variant's "
                   "feedforward: pass the reference's velocity and acceleration in closed "
                   "form to the controller FMU's inputs x_ref_dot .. psi_ref_ddot instead "
                   "of differencing the samples")


def make_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="quad-fmu", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("build", help="build QuadrotorPlant.fmu and RHCController.fmu")
    p.add_argument("--out", default="build", help="folder for the FMUs (default: build)")
    p.set_defaults(func=cmd_build)

    _add_simulate(sub)
    _add_export_ssp(sub)
    _add_sweep(sub)

    p = sub.add_parser("list", help="list the scenarios")
    p.set_defaults(func=cmd_list)

    p = sub.add_parser("info", help="variables, units and defaults of an FMU")
    p.add_argument("fmu")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("variables", help="the FMU variables as Markdown tables (from the "
                       "variable table the FMUs are built from)")
    p.add_argument("role", nargs="?", choices=["plant", "controller"],
                   help="one FMU (default: both)")
    p.set_defaults(func=cmd_variables)

    p = sub.add_parser("bench", help="tracking and speed bench")
    p.add_argument("--quick", action="store_true", help="fewer repeats, about a minute")
    p.add_argument("--out", default="out/bench")
    p.add_argument("--fmu-dir", default="build")
    p.add_argument("--report", default=None,
                   help="where a full run also writes bench.md (default docs/bench.md of the "
                        "checkout)")
    p.set_defaults(func=cmd_bench)
    return parser


def _add_fmu_options(p) -> None:
    """--fmu-dir and --fmus: which built FMUs a command flies."""
    p.add_argument("--fmu-dir", default="build", help="the build folder of the FMUs (built "
                   "if missing or older than their sources)")
    p.add_argument("--fmus", choices=["native", "python"], default="native",
                   help="which FMUs: native (C, the default; in FMU_DIR/native) or python "
                   "(pythonfmu; in FMU_DIR)")


def _add_simulate(sub) -> None:
    from .closed_loop import ALGORITHMS
    from .linear_models import MODELS
    p = sub.add_parser("simulate", help="co-simulate a scenario through the two FMUs")
    p.add_argument("--scenario", help="see `quad-fmu list` (default vcca2015-fig3; with "
                   "--ssp: the SSP's annotated scenario, whose reference and force signals "
                   "drive the system inputs of the same names)")
    p.add_argument("--ssp", metavar="FILE", help="co-simulate the system of this SSP "
                   "(any FMI 2.0 co-simulation FMUs) instead of the two built FMUs")
    p.add_argument("--replace", action="append", default=[], metavar="NAME=FMU",
                   help="with --ssp: use another FMU for a component (its name, or the "
                        "role plant or controller); repeatable")
    p.add_argument("--model", choices=list(MODELS), help="linear model of the controller")
    p.add_argument("--delta", type=_positive, help="communication period [s]")
    p.add_argument("--algorithm", choices=list(ALGORITHMS), help="master algorithm")
    p.add_argument("--stop", type=_positive, help="duration [s]")
    p.add_argument("--fault", action="append", default=[], metavar="NAME",
                   help="switch a fault on (repeatable; see `quad-fmu list`)")
    _add_controller_options(p)
    p.add_argument("--record-every", type=_count, default=1, metavar="N",
                   help="record every N-th communication point")
    p.add_argument("--out", default="out", help="folder for results (default: out)")
    _add_fmu_options(p)
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.set_defaults(func=cmd_simulate)


def _add_export_ssp(sub) -> None:
    from .closed_loop import ALGORITHMS
    p = sub.add_parser("export-ssp", help="the closed loop with a scenario's parameters as "
                       "an SSP package")
    p.add_argument("--scenario", default="vcca2015-fig3", help="see `quad-fmu list`")
    p.add_argument("--algorithm", choices=list(ALGORITHMS), help="master algorithm of the "
                   "annotation (default: the scenario's)")
    _add_controller_options(p)
    p.add_argument("--out", help="the .ssp to write (default: QuadrotorRHC-NAME.ssp beside "
                   "the FMUs)")
    _add_fmu_options(p)
    p.set_defaults(func=cmd_export_ssp)


def _add_sweep(sub) -> None:
    p = sub.add_parser("sweep", help="parameter sweep / Monte Carlo study on dask "
                       "(a TOML spec, docs/sweeps.md)")
    p.add_argument("spec", help="the sweep spec (TOML)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, metavar="N", help="local dask worker processes "
                       "(default: one a core; 0: serially in this process, no dask)")
    where.add_argument("--scheduler", metavar="ADDRESS", help="an existing dask scheduler, "
                       "tcp://host:port")
    p.add_argument("--out", help="results folder (default: out/sweep/NAME)")
    p.add_argument("--in-process", action="store_true", help="run Scenario.simulate, no FMUs")
    p.add_argument("--fmus", choices=["native", "python"], help="FMU kind (default: the "
                   "spec's, else native)")
    p.add_argument("--fmu-dir", help="the build folder of the FMUs (default build; the "
                   "native ones in its native/)")
    p.add_argument("--resume", action="store_true", help="run only the runs missing in --out")
    p.add_argument("--limit", type=_count, metavar="N", help="run at most N of the missing "
                   "runs (finish later with --resume)")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.set_defaults(func=cmd_sweep)


def main(argv: list[str] | None = None) -> int:
    parser = make_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except QuadFmuError as exc:
        print(f"quad-fmu: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:          # an output folder that cannot be made, a folder as a file
        where = f": {exc.filename}" if exc.filename else ""
        print(f"quad-fmu: error: {exc.strerror or exc}{where}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("quad-fmu: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
