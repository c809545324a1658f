"""``python -m bench``: the bench from a source checkout (``quad-fmu bench`` runs the same).

Builds the pythonfmu and the native FMUs under ``--fmu-dir`` where they are missing or
stale, runs :func:`bench.run.run_bench`, writes ``bench.json``, ``bench.md`` and the
plots to ``--out`` and prints ``bench.md``. A full run (not ``--quick``) also writes
its report to ``--report`` (``docs/bench.md`` of the checkout unless given), so the
report in the docs is always the one the last full bench wrote.
"""
from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

#: The report a full run writes into the checkout's docs.
DOCS_REPORT = Path(__file__).resolve().parent.parent / "docs" / "bench.md"


def make_parser(prog: str = "python -m bench") -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=prog, description="The quad-fmu bench: tracking "
                                     "against baselines, the vehicle matrix, speed, memory.")
    parser.add_argument("--quick", action="store_true", help="fewer repeats, shorter runs")
    parser.add_argument("--out", default="out/bench", help="output folder (default out/bench)")
    parser.add_argument("--fmu-dir", default="build",
                        help="build folder of the FMUs (default build)")
    parser.add_argument("--report", default=None,
                        help="where a full run also writes bench.md (default docs/bench.md "
                             "of the checkout; a quick run writes none unless given)")
    return parser


def main(argv: list[str] | None = None, prog: str = "python -m bench") -> int:
    from quad_fmu.fmi.build import ensure

    from .run import run_bench

    args = make_parser(prog).parse_args(argv)

    def log(msg: str) -> None:
        print(msg, file=sys.stderr)

    fmu_dir = Path(args.fmu_dir)
    plant, controller = ensure(fmu_dir, "python", log)
    native = ensure(fmu_dir, "native", log)
    command = f"{prog}{' --quick' if args.quick else ''} --out {args.out}"
    run_bench(quick=args.quick, out_dir=args.out, plant_fmu=plant, controller_fmu=controller,
              native_fmus=native, command=command)
    written = Path(args.out) / "bench.md"
    report = args.report if args.report is not None else (None if args.quick else DOCS_REPORT)
    if report is not None and Path(report).resolve() != written.resolve():
        Path(report).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(written, report)
        log(f"report written to {report}")
    print(written.read_text())
    return 0


if __name__ == "__main__":
    from quad_fmu.errors import QuadFmuError
    try:
        sys.exit(main())
    except QuadFmuError as exc:             # a missing extra, a failed build: one line
        sys.exit(f"python -m bench: error: {exc}")
